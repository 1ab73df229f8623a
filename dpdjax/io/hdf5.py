"""HDF5 trajectories and checkpoints.

Trajectory file layout (all lengths in r_c, times in tau)::

    /                       attrs: format, config (TOML text), config_json (defaults
                            filled in), dt, box, species_names, n_beads, n_vertices,
                            gas_calibration (JSON: the builder's gas-count passes)
    /particles/species      [N] int32 species ids        (written once)
    /particles/mass         [N] float
    /mesh/triangles         [T, 3] int32 (vertex k is bead k)   (written once)
    /mesh/reference         [n_v, 3] stress-free vertices
    /mesh/groups/<name>     vertex index sets
    /frames/step, /frames/time                         [F]
    /frames/positions, /frames/velocities              [F, N, 3] (wrapped)
    /frames/shell_positions                            [F, n_v, 3] (unwrapped, ParaView)
    /observables/<name>     [S] time series (step, time, wall_time, volume, ...)
    /leaks/step, /leaks/gas_outside, /leaks/water_inside, /leaks/water_candidates  [L]

A checkpoint is a separate small HDF5 file with the `MDState` fields, the neighbor
list's ``reference_position`` and extra capacity, the step, the seed, the gas count and
the config:
everything `dpdjax.runner.CoupledRun.restore` needs for a bit-identical continuation.
It is written to a temporary name and renamed over the old one, so a crash or a
blow-up while writing never loses the last good checkpoint.
"""

from __future__ import annotations

import json
import os
import pathlib

import h5py
import numpy as np

__all__ = ["OutputError", "TrajectoryWriter", "read_trajectory", "write_checkpoint", "read_checkpoint",
           "check_writable", "summarize", "FORMAT"]

FORMAT = "dpdjax-trajectory-1"
CHECKPOINT_FORMAT = "dpdjax-checkpoint-1"


class OutputError(ValueError):
    """An output or input file problem, one line (existing output, missing checkpoint)."""


def check_writable(path, force: bool) -> pathlib.Path:
    """The path, after refusing an existing file unless ``force`` (one-line error)."""
    path = pathlib.Path(path)
    if path.exists() and not force:
        raise OutputError(f"output: {path} exists; allowed: a new path, or --force to "
                              "overwrite")
    return path


def _appendable(group, name, shape, dtype):
    return group.create_dataset(name, shape=(0,) + tuple(shape), maxshape=(None,) + tuple(
        shape), dtype=dtype, chunks=(max(1, min(1024, 2**20 // max(1, int(np.prod(shape)) *
                                                                   8))),) + tuple(shape))


def _append(dataset, values):
    values = np.asarray(values)
    n = dataset.shape[0]
    dataset.resize(n + len(values), axis=0)
    dataset[n:] = values


class TrajectoryWriter:
    """Writes a run's HDF5 file (layout in the module docstring).

    Args:
      path: output file (refused if it exists and not ``force``).
      run: the `dpdjax.runner.CoupledRun` (for the system and its config).
      force: overwrite an existing file.
      resume_step: continue an existing file of the same system instead (a restart from
        the checkpoint of this step): every time series is cut back to the rows at or
        before the step (a crashed run may have written past its last checkpoint), and
        new rows are appended. Refused if the file holds another system.
    """

    def __init__(self, path, run, force: bool = False, resume_step: int | None = None):
        if resume_step is not None and pathlib.Path(path).exists():
            self._resume(pathlib.Path(path), run, int(resume_step))
            return
        self.path = check_writable(path, force)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        system = run.system
        self.file = h5py.File(self.path, "w")
        f = self.file
        cfg = system.config
        f.attrs["format"] = FORMAT
        f.attrs["config"] = cfg.source
        f.attrs["config_json"] = cfg.to_json()
        f.attrs["dt"] = run.dt
        f.attrs["box"] = system.box
        f.attrs["species_names"] = np.array(system.params.species, dtype="S")
        f.attrs["n_beads"] = system.n_beads
        f.attrs["n_vertices"] = system.n_vertices
        f.attrs["shell"] = cfg.system["shell"]
        # what the builder's gas-count calibration measured (dpdjax.system), as JSON
        f.attrs["gas_calibration"] = json.dumps(system.gas_calibration)
        p = f.create_group("particles")
        p["species"] = system.species
        p["mass"] = system.masses
        if system.shell is not None:
            m = f.create_group("mesh")
            m["triangles"] = system.shell.mesh.triangles
            m["reference"] = system.shell.mesh.vertices
            g = m.create_group("groups")
            for name, index in system.shell.mesh.groups.items():
                g[name] = index
        frames = f.create_group("frames")
        n, nv = system.n_beads, system.n_vertices
        dtype = np.dtype(system.dtype)
        _appendable(frames, "step", (), np.int64)
        _appendable(frames, "time", (), np.float64)
        _appendable(frames, "positions", (n, 3), dtype)
        _appendable(frames, "velocities", (n, 3), dtype)
        if nv:
            _appendable(frames, "shell_positions", (nv, 3), dtype)
        f.create_group("observables")
        leaks = f.create_group("leaks")
        for name in ("step", "gas_outside", "water_inside", "water_candidates"):
            _appendable(leaks, name, (), np.int64)

    def _resume(self, path: pathlib.Path, run, step: int):
        import json

        self.path = path
        self.file = h5py.File(path, "r+")
        f = self.file
        saved = json.loads(f.attrs.get("config_json", "{}"))
        now = json.loads(run.config.to_json())
        keys = ("system", "shell", "fluid", "dpd", "load")
        if f.attrs.get("format") != FORMAT or any(saved.get(k) != now[k] for k in keys) or (
                saved.get("run", {}).get("dtype") != now["run"]["dtype"]):
            self.close()
            raise OutputError(f"output: {path} holds another system; allowed: the file the "
                              "checkpoint's run wrote, a new --out, or --force to overwrite")
        for group in ("frames", "observables", "leaks"):
            g = f[group]
            if "step" not in g:
                continue
            keep = int(np.sum(g["step"][()] <= step))
            for name in g:
                g[name].resize(keep, axis=0)
        f.flush()

    def write_frame(self, run, state):
        frames = self.file["frames"]
        step = int(state.step)
        _append(frames["step"], [step])
        _append(frames["time"], [step * run.dt])
        _append(frames["positions"], np.asarray(state.positions)[None])
        _append(frames["velocities"], np.asarray(state.velocities)[None])
        if "shell_positions" in frames:
            _append(frames["shell_positions"],
                    np.asarray(run.shell_vertices(state.positions))[None])
        self.file.flush()

    def append_observables(self, observables: dict):
        group = self.file["observables"]
        for name, values in observables.items():
            values = np.asarray(values)
            if values.ndim != 1:
                continue
            if name not in group:
                _appendable(group, name, (), values.dtype if values.dtype.kind in "iu"
                            else np.float64)
            _append(group[name], values)

    def append_leaks(self, step: int, leaks: dict):
        group = self.file["leaks"]
        _append(group["step"], [step])
        for name in ("gas_outside", "water_inside", "water_candidates"):
            _append(group[name], [leaks[name]])

    def close(self):
        if self.file:
            self.file.close()
            self.file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_trajectory(path) -> dict:
    """Everything in a trajectory file as NumPy arrays (``attrs`` as a dict)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v)
                        for k, v in f.attrs.items()}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]

        f.visititems(visit)
    return out


_STATE_FIELDS = ("positions", "velocities", "forces", "displacement")


def write_checkpoint(path, run, state, nbrs) -> pathlib.Path:
    """Write a restart file atomically (temporary name, then rename).

    Refuses a state with non-finite positions or velocities, so a blow-up never
    replaces the last good checkpoint.
    """
    path = pathlib.Path(path)
    arrays = {k: np.asarray(getattr(state, k)) for k in _STATE_FIELDS}
    if not (np.isfinite(arrays["positions"]).all() and np.isfinite(arrays["velocities"]).all()):
        raise ValueError("checkpoint: refusing to write a non-finite state")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = CHECKPOINT_FORMAT
        f.attrs["config"] = run.config.source
        f.attrs["config_json"] = run.config.to_json()
        f.attrs["step"] = int(state.step)
        f.attrs["seed"] = int(state.seed)
        f.attrs["extra_capacity"] = int(run.sim.stats.extra_capacity)
        f.attrs["gas_count"] = int(len(run.system.gas_index))
        for k, v in arrays.items():
            f[k] = v
        f["reference_position"] = np.asarray(nbrs.reference_position)
    os.replace(tmp, path)
    return path


def read_checkpoint(path) -> dict:
    """A checkpoint as a dict of arrays and scalars (``config`` is the TOML text)."""
    path = pathlib.Path(path)
    if not path.exists():
        raise OutputError(f"restart: {path} does not exist; allowed: a checkpoint "
                                "written by dpdjax run")
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != CHECKPOINT_FORMAT:
            raise OutputError(f"restart: {path} is not a dpdjax checkpoint; allowed: a "
                             f"file with format {CHECKPOINT_FORMAT}")
        out = {k: f[k][()] for k in _STATE_FIELDS + ("reference_position",)}
        for k in ("step", "seed", "extra_capacity"):
            out[k] = int(f.attrs[k])
        # written since the gas count is calibrated; older checkpoints hold the builder's
        out["gas_count"] = int(f.attrs["gas_count"]) if "gas_count" in f.attrs else None
        out["config"] = f.attrs["config"]
        out["config_json"] = f.attrs["config_json"]
    return out


def summarize(path) -> str:
    """A few lines describing a trajectory or checkpoint file (``dpdjax info``)."""
    path = pathlib.Path(path)
    lines = [str(path)]
    with h5py.File(path, "r") as f:
        fmt = f.attrs.get("format", "?")
        if fmt == CHECKPOINT_FORMAT:
            n = f["positions"].shape[0]
            lines.append(f"  checkpoint at step {f.attrs['step']}, {n} beads, dtype "
                         f"{f['positions'].dtype}")
            return "\n".join(lines)
        if fmt != FORMAT:
            raise ValueError(f"info: {path} is not a dpdjax file; allowed: a trajectory or "
                             "checkpoint written by dpdjax run")
        names = [s.decode() for s in f.attrs["species_names"]]
        species = f["particles/species"][()]
        counts = ", ".join(f"{name} {int(np.sum(species == k))}"
                           for k, name in enumerate(names))
        box = " x ".join(f"{b:g}" for b in f.attrs["box"])
        lines.append(f"  shell {f.attrs['shell']}, box {box} r_c, dt {f.attrs['dt']:g}, "
                     f"beads: {counts}")
        frames = f["frames/step"][()]
        if len(frames):
            lines.append(f"  {len(frames)} frames, steps {frames[0]}..{frames[-1]}")
        else:
            lines.append("  no frames")
        obs = f["observables"]
        if "step" in obs and obs["step"].shape[0]:
            steps = obs["step"][()]
            lines.append(f"  {len(steps)} samples, steps {steps[0]}..{steps[-1]}; "
                         "mean (first -> last):")
            for name in ("volume", "area", "temperature", "pressure_water", "pressure_inside",
                         "pressure_outside", "a_ww", "energy_elastic", "energy_bending"):
                if name in obs:
                    x = obs[name][()]
                    lines.append(f"    {name:<17} {x.mean():12.6g}   ({x[0]:.6g} -> "
                                 f"{x[-1]:.6g})")
            if "wall_time" in obs:
                wall = obs["wall_time"][()]
                lines.append(f"    wall time         {wall[-1]:12.4g} s")
        leaks = f["leaks"]
        if leaks["step"].shape[0]:
            gas, water = leaks["gas_outside"][()], leaks["water_inside"][()]
            lines.append(f"  leaks: {len(gas)} counts, max gas outside {gas.max()}, max "
                         f"water inside {water.max()} (last: {gas[-1]}, {water[-1]})")
    return "\n".join(lines)
