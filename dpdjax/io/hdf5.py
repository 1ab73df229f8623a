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
list's ``reference_position``, extra capacity and buffer sizes (``list_capacity``: the
restart rebuilds the list in the same buffers, so it runs the chunk already compiled),
the step, the seed, the gas count and the config: everything
`dpdjax.runner.Job.restore` needs for a bit-identical continuation.
It is written to a temporary name and renamed over the old one, so a crash or a
blow-up while writing never loses the last good checkpoint.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pathlib
import re

import h5py
import numpy as np

from dpdjax.dpd.cell_list import is_cell_list
from dpdjax.dpd.neighbors import capacity_of

__all__ = ["OutputError", "TrajectoryWriter", "read_trajectory", "write_checkpoint", "read_checkpoint",
           "check_writable", "summarize", "FORMAT"]

FORMAT = "dpdjax-trajectory-1"
CHECKPOINT_FORMAT = "dpdjax-checkpoint-1"


class OutputError(ValueError):
    """An output or input file problem, one line (existing output, missing checkpoint)."""


def check_writable(path, force: bool) -> pathlib.Path:
    """The path, after refusing what could not be written (one-line error, nothing made).

    Refused: an existing file unless ``force``; a folder at ``path``; and a path whose
    nearest existing parent is not a folder (a regular file) or is not writable, which
    would otherwise fail only when the file is first written, after the work is done.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        raise OutputError(f"output: {path} is a folder; allowed: a file path")
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # missing folders are made when writing
    if not parent.is_dir():
        raise OutputError(f"output: {path}: {parent} is a file, not a folder; allowed: a "
                          "path whose existing parents are folders")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"output: {path}: folder {parent} is not writable; allowed: a "
                          "path in a writable folder")
    if path.exists() and not force:
        raise OutputError(f"output: {path} exists; allowed: a new path, or --force to "
                              "overwrite")
    return path


# Corruption detection. Every dataset carries HDF5's Fletcher-32 checksum (per chunk,
# checked by HDF5 on every read); the files use the HDF5 1.8 object headers, which carry
# a checksum too (dataset shapes, types, filters and the numeric attributes); the text
# attributes (variable-length strings, kept in HDF5's unchecked global heap) are covered
# by a SHA-256 in the attribute ``text_sha256``. Files written before this have none of
# it and stay readable ("no checksums" in `summarize`).
_LIBVER = ("v108", "latest")
_CHECKPOINT_TEXT = ("config", "config_json")
_TRAJECTORY_TEXT = ("config", "config_json", "shell", "gas_calibration")
_CHECKPOINT_ALLOWED = "a checkpoint (.ckpt.h5) written by dpdjax run"
_INFO_ALLOWED = "a trajectory (.h5) or checkpoint (.ckpt.h5) written by dpdjax run"


def _checked_dataset(group, name, data):
    """``group[name] = data`` with a Fletcher-32 checksum (chunked; one chunk up to 4 MiB)."""
    data = np.asarray(data)
    if data.ndim == 0 or data.size == 0:           # a filter needs chunks, chunks need data
        return group.create_dataset(name, data=data)
    rows = max(1, min(data.shape[0], (4 << 20) // max(1, data[:1].nbytes)))
    return group.create_dataset(name, data=data, chunks=(rows,) + data.shape[1:],
                                fletcher32=True)


def _text_digest(attrs, names) -> str:
    h = hashlib.sha256()
    for name in names:
        value = attrs[name]
        value = value.encode() if isinstance(value, str) else bytes(value)
        h.update(name.encode() + b"\0" + value + b"\0")
    return h.hexdigest()


def _sign_text(attrs, names):
    attrs["text_sha256"] = np.bytes_(_text_digest(attrs, names))   # fixed length: in the
    #                                                                 checksummed header


def _reason(err) -> str:
    """An h5py error as a short single line (the part in its last parentheses)."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    text = " ".join(text.split())
    m = re.search(r"\(([^()]*)\)\s*$", text)
    return m.group(1) if m else text


def _open_for_reading(path, what: str, allowed: str) -> h5py.File:
    """``path`` opened read-only, or an `OutputError` naming it and what was expected."""
    path = pathlib.Path(path)
    if not path.exists():
        raise OutputError(f"{what}: {path} does not exist; allowed: {allowed}")
    if path.is_dir():
        raise OutputError(f"{what}: {path} is a directory; allowed: {allowed}")
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
        hdf5 = h5py.is_hdf5(path)
    except OSError as err:
        raise OutputError(f"{what}: {path} cannot be read ({_reason(err)}); allowed: "
                          f"{allowed}") from None
    if not hdf5:
        if path.suffix.lower() in (".xdmf", ".xmf"):
            kind = "an XDMF index (text for ParaView; the data is in the .h5 file it names)"
        elif head.startswith(b"\x00") or not head:
            kind = "not an HDF5 file (no HDF5 signature: empty, or its header is damaged)"
        else:
            kind = "not an HDF5 file (no HDF5 signature: text, another format, or a damaged header)"
        raise OutputError(f"{what}: {path} is {kind}; allowed: {allowed}")
    try:
        return h5py.File(path, "r")
    except (OSError, KeyError, RuntimeError) as err:
        raise OutputError(f"{what}: {path} is damaged or truncated ({_reason(err)}); "
                          f"allowed: {allowed}") from None


@contextlib.contextmanager
def _reading(path, what: str, allowed: str):
    """`_open_for_reading` as a context; HDF5 errors inside become one `OutputError`."""
    f = _open_for_reading(path, what, allowed)
    try:
        with f:
            yield f
    except (OSError, KeyError, RuntimeError, TypeError) as err:
        raise OutputError(f"{what}: {path} is damaged ({_reason(err)}); allowed: "
                          f"{allowed}") from None


def _attr(f, name, path, what, allowed):
    if name not in f.attrs:
        raise OutputError(f"{what}: {path} has no attribute '{name}' (incomplete file); "
                          f"allowed: {allowed}")
    return f.attrs[name]


def _dataset(f, name, path, what, allowed, read=True):
    """``f[name]`` read in full (``read=False``: verified chunk by chunk, returning the
    dataset), or an `OutputError` naming the file and the dataset."""
    try:
        if name not in f:
            raise OutputError(f"{what}: {path} has no dataset /{name} (incomplete file); "
                              f"allowed: {allowed}")
        ds = f[name]
        if not isinstance(ds, h5py.Dataset):
            raise OutputError(f"{what}: {path}: /{name} is not a dataset; allowed: {allowed}")
        if read:
            return ds[()]
        if ds.chunks is not None:
            if ds.size:             # h5py cannot iterate the chunks of an empty dataset
                for block in ds.iter_chunks():
                    ds[block]
        elif ds.ndim and ds.shape[0]:
            step = max(1, (16 << 20) // max(1, ds.dtype.itemsize * int(np.prod(ds.shape[1:]))))
            for i in range(0, ds.shape[0], step):
                ds[i:i + step]
        else:
            ds[()]
        return ds
    except (OSError, KeyError, RuntimeError) as err:
        reason = _reason(err)
        if "filter returned failure" in reason:      # Fletcher-32 mismatch (or bad chunk)
            reason = f"checksum mismatch: {reason}"
        raise OutputError(f"{what}: {path}: dataset /{name} is damaged ({reason}); "
                          f"allowed: {allowed}") from None


def _check_text(f, names, path, what, allowed) -> bool:
    """Whether the text attributes carry a digest (False: older file); refuses a mismatch."""
    if "text_sha256" not in f.attrs:
        return False
    for name in names:
        _attr(f, name, path, what, allowed)
    saved = f.attrs["text_sha256"]
    saved = saved.decode() if isinstance(saved, bytes) else str(saved)
    if saved != _text_digest(f.attrs, names):
        raise OutputError(f"{what}: {path}: attributes {', '.join(names)} are damaged "
                          f"(checksum mismatch); allowed: {allowed}")
    return True


def _appendable(group, name, shape, dtype):
    return group.create_dataset(name, shape=(0,) + tuple(shape), maxshape=(None,) + tuple(
        shape), dtype=dtype, chunks=(max(1, min(1024, 2**20 // max(1, int(np.prod(shape)) *
                                                                   8))),) + tuple(shape),
        fletcher32=True)


def _append(dataset, values):
    values = np.asarray(values)
    n = dataset.shape[0]
    dataset.resize(n + len(values), axis=0)
    dataset[n:] = values


class TrajectoryWriter:
    """Writes a run's HDF5 file (layout in the module docstring).

    Args:
      path: output file (refused if it exists and not ``force``).
      run: the `dpdjax.runner.Job` (for the system and its config).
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
        self.file = h5py.File(self.path, "w", libver=_LIBVER)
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
        f.attrs["shell"] = cfg.system.shell
        # what the builder's gas-count calibration measured (dpdjax.system), as JSON
        f.attrs["gas_calibration"] = json.dumps(system.gas_calibration)
        _sign_text(f.attrs, _TRAJECTORY_TEXT)
        p = f.create_group("particles")
        _checked_dataset(p, "species", system.species)
        _checked_dataset(p, "mass", system.masses)
        if system.shell is not None:
            m = f.create_group("mesh")
            _checked_dataset(m, "triangles", system.shell.mesh.triangles)
            _checked_dataset(m, "reference", system.shell.mesh.vertices)
            g = m.create_group("groups")
            for name, index in system.shell.mesh.groups.items():
                _checked_dataset(g, name, index)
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
        self.path = path
        summarize(path)         # refuses a damaged or foreign file (checksums) in one line
        self.file = h5py.File(path, "r+")
        f = self.file
        saved = f.attrs.get("config_json", "{}")
        if f.attrs.get("format") != FORMAT or not run.config.same_system(saved):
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
                    np.asarray(run.sim.shell_vertices(state.positions))[None])
        self.file.flush()

    def append_observables(self, observables: dict):
        group = self.file["observables"]
        for name, values in observables.items():
            values = np.asarray(values)
            # series, and an open run's profiles ([samples, bins], dpdjax.obmd)
            if values.ndim != 1 and not (values.ndim == 2 and name.startswith("profile_")):
                continue
            if name not in group:
                _appendable(group, name, values.shape[1:], values.dtype
                            if values.dtype.kind in "iu" else np.float64)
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
    with _reading(path, "trajectory", "a trajectory written by dpdjax run") as f:
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v)
                        for k, v in f.attrs.items()}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]

        f.visititems(visit)
    return out


_STATE_FIELDS = ("positions", "velocities", "forces", "displacement")
# the cumulative counters of an open system's state (dpdjax.obmd.OpenState), in order
OPEN_COUNTERS = ("inserted", "deleted", "failed", "clipped")


def write_checkpoint(path, run, state) -> pathlib.Path:
    """Write a restart file atomically (temporary name, then rename).

    ``run`` is the `dpdjax.runner.Job`, ``state`` its `dpdjax.simulate.State`.

    Refuses a state with non-finite positions or velocities, so a blow-up never
    replaces the last good checkpoint.
    """
    path = pathlib.Path(path)
    arrays = {k: np.asarray(getattr(state.md, k)) for k in _STATE_FIELDS}
    if getattr(state.md, "fast_forces", None) is not None:   # an MTS run's inner force
        arrays["fast_forces"] = np.asarray(state.md.fast_forces)
    if not (np.isfinite(arrays["positions"]).all() and np.isfinite(arrays["velocities"]).all()):
        raise ValueError("checkpoint: refusing to write a non-finite state")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w", libver=_LIBVER) as f:
        f.attrs["format"] = CHECKPOINT_FORMAT
        f.attrs["config"] = run.config.source
        f.attrs["config_json"] = run.config.to_json()
        _sign_text(f.attrs, _CHECKPOINT_TEXT)
        f.attrs["step"] = int(state.step)
        f.attrs["seed"] = int(state.seed)
        f.attrs["extra_capacity"] = int(run.driver.stats.extra_capacity)
        f.attrs["gas_count"] = int(len(run.system.gas_index))
        for k, v in arrays.items():
            _checked_dataset(f, k, v)
        _checked_dataset(f, "reference_position", np.asarray(state.pairs.reference_position))
        if is_cell_list(state.pairs.neighbors):
            # the restart rebuilds the list in buffers of this size: the program the run
            # compiled, not a new one sized by the saved positions
            f.attrs["list_capacity"] = np.asarray(capacity_of(state.pairs), np.int64)
        if getattr(state, "open", None) is not None:        # an open system (dpdjax.obmd)
            o = state.open
            _checked_dataset(f, "open/momentum", np.asarray(o.momentum))
            _checked_dataset(f, "open/counters", np.stack([np.asarray(getattr(o, k))
                                                           for k in OPEN_COUNTERS]))
            f.attrs["open_candidate_capacity"] = int(
                run.sim.boundary.candidate_capacity)
    os.replace(tmp, path)
    return path


def read_checkpoint(path) -> dict:
    """A checkpoint as a dict of arrays and scalars (``config`` is the TOML text)."""
    path = pathlib.Path(path)
    what, allowed = "restart", _CHECKPOINT_ALLOWED
    with _reading(path, what, allowed) as f:
        out = _checkpoint_contents(f, path, what, allowed)
    out.pop("checksums")
    return out


def _checkpoint_contents(f, path, what, allowed) -> dict:
    """`read_checkpoint`'s dict from an open file (every dataset read, so verified), plus
    ``checksums``: whether the file carries them (False: written before they existed)."""
    if f.attrs.get("format") != CHECKPOINT_FORMAT:
        raise OutputError(f"{what}: {path} is not a dpdjax checkpoint (format "
                          f"{f.attrs.get('format', 'missing')!r}); allowed: {allowed}")
    text = _check_text(f, _CHECKPOINT_TEXT, path, what, allowed)
    names = _STATE_FIELDS + ("reference_position",) + (
        ("fast_forces",) if "fast_forces" in f else ())
    out = {k: _dataset(f, k, path, what, allowed) for k in names}
    out["checksums"] = text and all(f[k].fletcher32 for k in names)
    if "open" in f:
        momentum = _dataset(f, "open/momentum", path, what, allowed)
        counters = _dataset(f, "open/counters", path, what, allowed)
        if momentum.shape != (2, 3) or counters.shape != (len(OPEN_COUNTERS), 2):
            raise OutputError(f"{what}: {path}: /open has shapes {momentum.shape}, "
                              f"{counters.shape}, expected (2, 3), "
                              f"({len(OPEN_COUNTERS)}, 2); allowed: {allowed}")
        out["open"] = {"momentum": momentum,
                       **{k: counters[i] for i, k in enumerate(OPEN_COUNTERS)},
                       "candidate_capacity": int(_attr(f, "open_candidate_capacity", path,
                                                       what, allowed))}
    shape = out["positions"].shape
    for k in names:
        if out[k].ndim != 2 or out[k].shape != shape or shape[1] != 3 or not shape[0]:
            raise OutputError(f"{what}: {path}: dataset /{k} has shape {out[k].shape}, "
                              f"expected [N, 3] like /positions {shape}; allowed: {allowed}")
    for k in ("step", "seed", "extra_capacity", "gas_count"):
        if k == "gas_count" and k not in f.attrs:
            # written since the gas count is calibrated; older checkpoints hold the builder's
            out[k] = None
            continue
        value = np.asarray(_attr(f, k, path, what, allowed))
        if value.shape != () or value.dtype.kind not in "iu":
            raise OutputError(f"{what}: {path}: attribute '{k}' is {value!r}, expected an "
                              f"integer; allowed: {allowed}")
        out[k] = int(value)
    capacity = np.asarray(f.attrs.get("list_capacity", np.zeros(0, np.int64)))
    if capacity.ndim != 1 or capacity.size not in (0, 2, 4) or capacity.dtype.kind not in "iu":
        raise OutputError(f"{what}: {path}: attribute 'list_capacity' is {capacity!r}, "
                          f"expected 2 or 4 integers; allowed: {allowed}")
    # written since restarts reuse the run's list size; older checkpoints: None
    out["list_capacity"] = tuple(int(c) for c in capacity) or None
    for k in _CHECKPOINT_TEXT:
        value = _attr(f, k, path, what, allowed)
        if not isinstance(value, str):
            raise OutputError(f"{what}: {path}: attribute '{k}' is not text; allowed: "
                              f"{allowed}")
        out[k] = value
    try:
        saved = json.loads(out["config_json"])
        ok = isinstance(saved, dict) and all(isinstance(saved.get(k), (dict, list)) for k in (
            "system", "shell", "fluid", "dpd", "load", "run")) and "dtype" in saved["run"]
    except ValueError:
        ok = False
    if not ok:
        raise OutputError(f"{what}: {path}: attribute 'config_json' is not a resolved dpdjax "
                          f"config; allowed: {allowed}")
    return out


def summarize(path) -> str:
    """A few lines describing a trajectory or checkpoint file (``dpdjax info``)."""
    path = pathlib.Path(path)
    lines = [str(path)]
    what, allowed = "info", _INFO_ALLOWED
    with _reading(path, what, allowed) as f:
        fmt = f.attrs.get("format", "missing")
        if fmt == CHECKPOINT_FORMAT:
            c = _checkpoint_contents(f, path, what, allowed)      # reads (verifies) it all
            lines.append(f"  checkpoint at step {c['step']}, {c['positions'].shape[0]} "
                         f"beads, dtype {c['positions'].dtype}")
            lines.append("  checksums: all datasets and attributes verified" if c["checksums"]
                         else "  no checksums (an older file): damage would go unnoticed")
            return "\n".join(lines)
        if fmt != FORMAT:
            raise OutputError(f"info: {path} is not a dpdjax file (format {fmt!r}); "
                              f"allowed: {allowed}")
        text = _check_text(f, _TRAJECTORY_TEXT, path, what, allowed)
        datasets = []
        f.visititems(lambda name, obj: datasets.append(name)
                     if isinstance(obj, h5py.Dataset) else None)
        checked = unchecked = 0
        for name in datasets:                  # read everything once: checksums verified
            ds = _dataset(f, name, path, what, allowed, read=False)
            checked += bool(ds.fletcher32)
            unchecked += bool(ds.ndim and ds.size and not ds.fletcher32)
        for name in ("species_names", "box", "shell", "dt"):
            _attr(f, name, path, what, allowed)
        for name in ("particles/species", "frames/step", "leaks/step", "leaks/gas_outside",
                     "leaks/water_inside"):
            if name not in datasets:           # verified above; _dataset names what lacks
                _dataset(f, name, path, what, allowed, read=False)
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
        obs = f["observables"] if "observables" in f else {}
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
        if text and not unchecked:
            lines.append(f"  checksums: all {len(datasets)} datasets and the attributes "
                         "verified")
        elif not text and not checked:
            lines.append(f"  no checksums (an older file): {len(datasets)} datasets read, "
                         "damage would go unnoticed")
        else:
            lines.append(f"  checksums: {checked} datasets verified, {unchecked} without; "
                         f"attributes {'verified' if text else 'unchecked'}")
    return "\n".join(lines)
