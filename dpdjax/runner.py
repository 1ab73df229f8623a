"""A coupled run on the host: a `dpdjax.system.System` turned into the pure simulator of
`dpdjax.simulate` and driven chunk by chunk with output, checkpoints and progress.

`build` makes, from a `System`, the static `dpdjax.simulate.Simulator` (box, species,
shell topology, neighbor settings, the coupled-run samples) and the `Params` pytree of
the run (DPD tables, membrane parameters and reference geometry, pressure schedule and
vertex loads of `dpdjax.protocols`, dt), cast to the run's dtype. A `Job` holds those
two and a `dpdjax.driver.Driver`, and adds what only the host does:

* the start (`Job.start`: optional fluid relaxation around the fixed shell, then the
  neighbor list and the first forces) and `Job.restore` from a checkpoint;
* `Job.advance`: the loop over chunks, with the raw samples (shell volume, area,
  diameters, energies, per-species kinetic sums, the region-resolved virial, the
  largest move the coming step will make, the loads' observables) turned into
  pressures and temperatures (`Job.observables`), frames, leak counts (every
  ``run.leak_every`` steps) and checkpoints handed to a writer (`dpdjax.io`), and a
  ``stop`` callback (Ctrl-C) honoured at chunk boundaries.

Blow-up: the driver raises `dpdjax.driver.ChunkBlowUp` on a non-finite state or a
one-step displacement above r_c (before any neighbor-list overflow handling, so that an
exploding state is never re-allocated for); the chunk is then replayed step by step from
its (good) start state, which reproduces it exactly (pair-keyed noise, step-keyed
protocol), to name the first offending step and beads (`dpdjax.driver.BlowUp`). The
samples also record ``max_step_displacement``, the largest move the *coming* step will
make.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from dpdjax import io, obmd, protocols
from dpdjax.obmd import setup as open_setup
from dpdjax import shell_observables as so
from dpdjax.config import Config, parse_config
from dpdjax.driver import BlowUp, ChunkBlowUp, Driver, broadcast, replica
from dpdjax.simulate import Params, Shell, Simulator, State, cast_params
from dpdjax.step_bounds import StepBounds, check_step, step_bounds
from dpdjax.system import System, build_system, engine_options, relax_around_fixed_shell

# build and stepping stages with their times (printed by `dpdjax run`)
log = logging.getLogger("dpdjax")

__all__ = ["BlowUp", "Job", "RunResult", "MAX_STEP_DISPLACEMENT", "build", "StageRecord",
           "run_stages", "with_load", "off_interval"]

# A bead that moves more than r_c in one step has jumped over its neighbours' whole
# interaction range: the run is no longer resolving the dynamics (issue 5).
MAX_STEP_DISPLACEMENT = 1.0
# Water beads tested by the leak count, relative to the number inside the padded
# bounding box at the start (fluctuations and moderate shape changes).
LEAK_CAPACITY_FACTOR = 2.0


@dataclasses.dataclass
class RunResult:
    """What `Job.advance` ended with."""

    state: State
    reason: str               # "done", "interrupted" or "blowup"
    message: str = ""
    steps_per_second: float = float("nan")


def build(system: System, sample_every: int | None = None, sample="coupled"
          ) -> tuple[Simulator, Params]:
    """The pure `Simulator` of a `System` and the `Params` of its config (run dtype).

    Args:
      system: the `System`.
      sample_every: steps between samples (default: ``run.sample_every``).
      sample: what the chunks sample (`dpdjax.simulate.SAMPLES`).
    """
    cfg = system.config
    pressure, loads = protocols.make_loads(cfg, system.shell)
    options = engine_options(cfg, system.params)
    shell = None
    membrane = reference = None
    if system.shell is not None:
        s = system.shell
        shell = Shell(s.n_vertices, s.tree, s.model, np.asarray(s.axis, float))
        membrane, reference = s.params, s.reference
    sim = Simulator(system.params, system.box, system.species, shell=shell,
                    sample=sample, sample_every=int(sample_every or cfg.run.sample_every),
                    substeps=int(cfg.run.substeps),
                    boundary=open_setup.open_boundary(cfg, system.params), **options)
    params = Params(dpd=system.params, dt=float(cfg.run.dt), membrane=membrane,
                    reference=reference, pressure=pressure, loads=tuple(loads),
                    boundary=open_setup.boundary_params(cfg))
    return sim, cast_params(params, system.dtype)


class Job:
    """A shell (or none) in DPD fluid, ready to run: `build` plus a `Driver`.

    Args:
      system: the `System`.
      chunk_steps, sample_every: override the config's (tests).
      replicas: None for one run; R for an ensemble of R runs from the same start with
        noise seeds ``system.seed + r`` (batched by ``vmap``, `dpdjax.driver`).
      devices: devices to shard the replicas over (default: all of them when R is a
        multiple of their number, else the first).
      batching: how replicas share a device (`dpdjax.driver.BATCHING`).

    Attributes:
      sim: the `Simulator`; params: the run's `Params` (replace leaves freely between
        calls: nothing is recompiled; with replicas every leaf has a leading replica
        axis, e.g. a K_a sweep is ``params.membrane.area_modulus`` of shape ``[R]``);
        driver: the `Driver`.
    """

    def __init__(self, system: System, chunk_steps: int | None = None,
                 sample_every: int | None = None, replicas: int | None = None,
                 devices=None, batching: str = "auto"):
        cfg = system.config
        self.system = system
        self.config = cfg
        self.dtype = system.dtype
        self.dt = float(cfg.run.dt)
        self.chunk_steps = int(chunk_steps or cfg.run.chunk_steps)
        self.sample_every = int(sample_every or cfg.run.sample_every)
        self.box = np.asarray(system.box, float)
        sim, self.params = build(system, self.sample_every)
        self.replicas = None if replicas is None else int(replicas)
        if self.replicas is not None:
            import jax

            self.params = broadcast(self.params, self.replicas)
            if devices is None:
                devices = jax.devices()
                devices = devices if self.replicas % len(devices) == 0 else devices[:1]
        self.driver = Driver(sim, self.chunk_steps, MAX_STEP_DISPLACEMENT,
                             replicas=self.replicas, devices=devices,
                             batching=batching)
        self.nv = system.n_vertices
        self.water_id = system.species_id("water")
        self._leak_fn = None
        self.leak_capacity = 0
        self.relax_stats: dict = {}

    @property
    def sim(self) -> Simulator:
        """The `Simulator` (the driver's: an open system's grows when it needs slots)."""
        return self.driver.sim

    # ----------------------------------------------------------------- start
    def start(self, positions, velocities) -> State:
        """The start `State` from initial arrays (seed from the config).

        With ``run.equilibrate_steps > 0`` the fluid positions are first relaxed around
        the fixed shell (`relax_fluid`); the velocities are kept.
        """
        open_water = self.sim.boundary is not None and self.nv == 0
        if open_water and self.config.run.equilibrate_steps > 0:
            # a periodic relaxation would let the water spread into the gap: the open
            # run relaxes the lattice start itself (its buffers hold the pressure)
            log.info("relaxation: skipped (open water; the open run relaxes the start)")
        elif self.config.run.equilibrate_steps > 0:
            t0 = time.perf_counter()
            log.info("relaxation: %d fluid steps at dt = %g around the fixed shell ...",
                     self.config.run.equilibrate_steps, self.config.run.equilibrate_dt)
            positions = self.relax_fluid(positions)
            log.info("relaxation: done (%.1f s)", time.perf_counter() - t0)
        if self.sim.boundary is not None:      # what the relaxation let out is deleted
            positions, velocities = obmd.park_outside(self.sim.boundary, positions,
                                                      velocities, self.system.species)
        t0 = time.perf_counter()
        x = jnp.asarray(positions, self.dtype)
        v = jnp.asarray(velocities, self.dtype)
        self._set_leak_capacity(np.asarray(positions))
        seed = self.config.system.seed
        if self.replicas is not None:
            x, v = (jnp.broadcast_to(a, (self.replicas,) + a.shape) for a in (x, v))
            seed = seed + np.arange(self.replicas)
        state = self.driver.init(self.params, x, v, seed=seed)
        log.info("neighbor list (%d pair slots) and initial forces (%.1f s)",
                 state.pairs.idx.shape[-1], time.perf_counter() - t0)
        self.check_step(state)
        return state

    def check_step(self, state: State) -> StepBounds:
        """The `dpdjax.step_bounds.StepBounds` at ``state`` (replica 0), logged; raises
        ``ValueError`` if ``run.dt`` exceeds them (unless ``run.stability_check`` is
        false)."""
        t0 = time.perf_counter()
        bounds = step_bounds(self.sim, self.replica(self.params, 0),
                             self.replica(state, 0))
        self.bounds = bounds
        log.info("time-step bounds (%.1f s): %s", time.perf_counter() - t0,
                 bounds.describe(self.dt))
        if self.config.run.stability_check:
            check_step(bounds, self.dt)
        return bounds

    def replica(self, tree, r: int):
        """Replica ``r`` of a state, samples or params (the tree itself without
        replicas)."""
        return tree if self.replicas is None else replica(tree, r)

    def relax_fluid(self, positions, steps: int | None = None, dt: float | None = None):
        """Fluid positions relaxed from the lattice start, the shell held fixed (host).

        The builder places the fluid on a thinned lattice, with an empty exclusion gap at
        the shell: its potential energy is not the liquid's (the conservative energy per
        fluid bead of the 12^3 quick box: 4.34 on the lattice, 4.18 relaxed), the
        difference flows between potential and kinetic energy while the start melts, and
        at dt = 1e-4 the thermostat needs ~1 tau (1e4 steps) to restore k_BT (measured on
        the 25^3 EMB started on the lattice: T = 0.97 -> 0.81 by step 1,300; with this
        relaxation 0.994-1.000 over 20,000 steps).
        The configurational equilibrium does not depend on the masses, so the relaxation
        runs DPD with unit-mass fluid beads at the fluid's own time step
        (``run.equilibrate_dt``, default 0.005) for ``run.equilibrate_steps`` steps around
        the fixed shell (`dpdjax.system.relax_around_fixed_shell`). The
        shell rows are returned exactly as given; the caller keeps its velocities, which
        are independent of the positions in equilibrium.

        Raises:
          RuntimeError: the relaxation blew up, or moved a fluid bead across the shell
            (leak count > 0): nothing would be left of the start.
        """
        run = self.config.run
        steps = int(run.equilibrate_steps if steps is None else steps)
        dt = float(run.equilibrate_dt if dt is None else dt)
        if steps < 1:
            raise ValueError(f"relax_fluid: steps = {steps}; allowed: steps >= 1")
        system = self.system
        positions = np.asarray(positions)
        chunk = min(self.chunk_steps, steps)
        # an open system's parked slots (x >= L) sit out the periodic relaxation
        moving = (np.ones(len(positions), bool) if self.sim.boundary is None
                  else positions[:, 0] < self.sim.boundary.length)
        driver, _, state = relax_around_fixed_shell(
            system.params, system.box, system.species[moving], positions[moving], steps,
            dt, engine_options(self.config, system.params), self.config.system.seed + 7919,
            float(self.config.system.kT), chunk, self.dtype)
        is_shell = (system.species == system.species_id("shell") if system.shell is not None
                    else np.zeros(system.n_beads, bool))
        relaxed = positions.copy()
        relaxed[moving] = np.asarray(state.positions)
        relaxed[is_shell] = positions[is_shell]
        self.relax_stats = {"steps": max(1, steps // chunk) * chunk, "dt": dt,
                            "max_move": float(driver.stats.last_max_move)}
        if system.shell is not None:
            self._set_leak_capacity(relaxed)
            counts = self.leak_count(jnp.asarray(relaxed, self.dtype))
            self.relax_stats.update({k: w for k, w in counts.items() if k != "leaked"})
            if counts["gas_outside"] or counts["water_inside"]:
                raise RuntimeError(f"relax_fluid: {counts['gas_outside']} gas beads outside "
                                   f"and {counts['water_inside']} water beads inside the "
                                   "shell after the relaxation; allowed: none (lower "
                                   "run.equilibrate_dt)")
        return relaxed

    def _set_leak_capacity(self, positions):
        if self.nv == 0:
            return
        vertices = np.asarray(self.sim.shell_vertices(jnp.asarray(positions)))
        size = vertices.max(0) - vertices.min(0) + 2.0
        density = self.config.fluid.water_density
        n_water = int(np.sum(self.system.species == self.water_id))
        capacity = int(min(n_water, LEAK_CAPACITY_FACTOR * density * np.prod(size) + 64))
        if capacity != self.leak_capacity or self._leak_fn is None:
            import jax

            self.leak_capacity = capacity
            self._leak_fn = jax.jit(self._leaks)

    def restore(self, checkpoint: dict) -> State:
        """The `State` exactly as saved by `dpdjax.io.write_checkpoint`."""
        if self.replicas is not None:
            raise ValueError("restart: an ensemble (replicas) restarts replica by replica "
                             "(not supported yet); allowed: a restart without replicas")
        from dpdjax.integrate import MDState

        c = checkpoint
        md = MDState(*(jnp.asarray(c[k]) for k in ("positions", "velocities", "forces",
                                                    "displacement")),
                     step=jnp.asarray(c["step"], jnp.int32),
                     seed=jnp.asarray(c["seed"], jnp.uint32),
                     fast_forces=(jnp.asarray(c["fast_forces"]) if "fast_forces" in c
                                  else None))
        if (md.fast_forces is None) == self.sim.impulse:
            raise ValueError(f"restart: the checkpoint was written with "
                             f"{'one step' if md.fast_forces is None else 'substeps'}, the "
                             f"config has run.substeps = {self.sim.substeps}; allowed: the "
                             "checkpoint's integrator")
        self.driver.stats.extra_capacity = int(c["extra_capacity"])
        open_state = None
        if (self.sim.boundary is None) != ("open" not in c):
            raise ValueError("restart: the checkpoint and the config disagree on "
                             "boundary.type; allowed: the checkpoint's boundary")
        if self.sim.boundary is not None:
            open_state = self._restore_open(c)
        # the saved buffer sizes (the compiled chunk) where this run's builder takes them
        capacity = c.get("list_capacity") if self.sim.settings.builder == "cells" else None
        pairs = self.driver.allocate(jnp.asarray(c["reference_position"]), capacity=capacity)
        self._set_leak_capacity(np.asarray(c["positions"]))
        state = State(md, pairs, open_state)
        self.check_step(state)
        return state

    def _restore_open(self, c: dict):
        """The `dpdjax.obmd.OpenState` of a checkpoint, the driver's system grown to the
        checkpoint's slots and USHER candidates first (a run that grew)."""
        o = c["open"]
        extra = c["positions"].shape[0] - self.system.n_beads
        if extra < 0:
            raise ValueError(f"restart: the checkpoint has {c['positions'].shape[0]} "
                             f"beads, the config's system {self.system.n_beads}; allowed: "
                             "at least the system's")
        boundary = dataclasses.replace(self.sim.boundary,
                              candidate_capacity=int(o["candidate_capacity"]))
        if extra or boundary.candidate_capacity != self.sim.boundary.candidate_capacity:
            self.driver.grow_to(extra, boundary)
        dtype = self.dtype
        false = jnp.zeros((), bool)
        counters = (jnp.asarray(o[k], jnp.int32) for k in io.hdf5.OPEN_COUNTERS)
        return obmd.OpenState(jnp.asarray(o["momentum"], dtype), *counters,
                              false, false, false)

    # ----------------------------------------------------------------- host observables
    def _leaks(self, positions):
        vertices = self.sim.shell_vertices(positions)
        return so.count_leaks(positions, self.sim.species, vertices,
                              jnp.asarray(self.system.shell.mesh.triangles),
                              jnp.asarray(self.box, positions.dtype),
                              jnp.asarray(self.system.gas_index), self.water_id,
                              self.leak_capacity)

    def leak_count(self, positions) -> dict:
        """Host dict of the leak counts at ``positions`` (a `State` or ``[N, 3]``; empty
        for pure water)."""
        if self.nv == 0:
            return {}
        if isinstance(positions, State):
            positions = positions.positions
        if self._leak_fn is None:
            self._set_leak_capacity(np.asarray(positions))
        out = self._leak_fn(jnp.asarray(positions))
        return {"gas_outside": int(out["gas_outside"]),
                "water_inside": int(out["water_inside"]),
                "water_candidates": int(out["water_candidates"]),
                "capacity": self.leak_capacity,
                "leaked": np.flatnonzero(np.asarray(out["leaked"]))}

    def _wall_pressures(self, samples: dict) -> dict:
        """``pressure_outside`` (water on the shell) and ``pressure_inside`` (gas) of
        the sampled ``wall_pressure [n, species]``, and their ``*_conservative`` (the
        conservative pair forces only: without the random force's noise, and without
        the friction's normal force, `shell_observables.wall_pressures`), popped from
        ``samples``."""
        gas = self.system.species_id("gas")
        out = {}
        for suffix in ("", "_conservative"):
            wall = samples.pop("wall_pressure" + suffix)
            out["pressure_outside" + suffix] = wall[:, self.water_id]
            out["pressure_inside" + suffix] = -wall[:, gas]
        return out

    def observables(self, samples: dict, step0: int, wall: float) -> dict:
        """Host time series from a chunk's raw samples (pressures, temperatures, ...);
        an open system's are `dpdjax.obmd.observables`."""
        if self.sim.boundary is not None:
            n = len(samples["bin_count"])
            steps = step0 + self.sample_every * (np.arange(n) + 1)
            out = {"step": steps, "time": steps * self.dt, "wall_time": np.full(n, wall)}
            out.update(obmd.observables(self.sim.boundary, samples,
                                        area=float(self.box[1] * self.box[2])))
            if self.nv:                 # the shell's series (`sampling.shell_sample`)
                shell = {k: np.asarray(v, float) for k, v in samples["shell"].items()}
                out.update(self._wall_pressures(shell), **shell)
            return out
        s = {k: np.asarray(v, float) for k, v in samples.items()}
        n = len(s["max_step_displacement"])
        steps = step0 + self.sample_every * (np.arange(n) + 1)
        a = s.pop("conservative")                     # [n, species, species], per sample
        names = self.system.params.species
        counts = self.system.counts()
        kT = self.config.system.kT
        box_volume = float(np.prod(self.box))
        out = {"step": steps, "time": steps * self.dt, "wall_time": np.full(n, wall)}
        dof = 3 * self.system.n_beads - 3
        out["temperature"] = s["kinetic_species"].sum(1) / dof
        for k, name in enumerate(names):
            out[f"temperature_{name}"] = s["kinetic_species"][:, k] / max(1, 3 * counts[name])
        virial = np.einsum("nrab,nab->nr", s["unit_conservative"], a)
        total = s["kinetic"] + virial + s["dissipative_random"]
        volume = s["volume"] if "volume" in s else np.zeros(n)
        out["pressure_water"] = total[:, 1] / (3.0 * (box_volume - volume))
        if self.nv:
            out["pressure_gas"] = total[:, 0] / (3.0 * volume)
            out.update(self._wall_pressures(s))
        else:
            out["pressure_outside"] = out["pressure_water"]
        w = self.system.params.index("water")
        out["a_ww"] = a[:, w, w]
        out["pressure_eos"] = protocols.eos_pressure(
            a[:, w, w], self.config.fluid.water_density, kT)
        for key in s:
            if key not in ("unit_conservative", "dissipative_random", "kinetic",
                           "kinetic_species"):
                out[key] = s[key]
        return out

    # ----------------------------------------------------------------- the loop
    def advance(self, state: State, n_steps: int, writer=None,
                progress: Callable[[dict], None] | None = None,
                stop: Callable[[], bool] = lambda: False,
                checkpoint: Callable[[State], None] | None = None) -> RunResult:
        """Run ``n_steps`` (a multiple of ``chunk_steps``) chunk by chunk.

        Args:
          state: from `start` or `restore`.
          n_steps: steps to run.
          writer: optional `dpdjax.io.TrajectoryWriter` (observables, frames, leaks);
            with replicas a sequence of one writer per replica.
          progress: called after every chunk with a dict (step, steps_per_second, eta,
            volume, temperature).
          stop: polled after every chunk; True ends the run ("interrupted").
          checkpoint: ``state -> None``, called every ``run.checkpoint_every`` steps, at
            the end and on interruption (never with a bad state); with replicas it gets
            the batched state (`replica` takes one out).

        Returns:
          `RunResult`; on a blow-up the state is the last good one (a chunk start).
        """
        run = self.config.run
        if n_steps % self.chunk_steps:
            raise ValueError(f"steps: {n_steps}; allowed: a multiple of run.chunk_steps = "
                             f"{self.chunk_steps}")
        writers = (() if writer is None else
                   (writer,) if self.replicas is None else tuple(writer))
        first = self.replica(state, 0)
        start_step = int(first.step)
        end_step = start_step + n_steps
        t0 = time.perf_counter()
        t_first = None
        step_first = start_step
        reason, message = "done", ""
        log.info("stepping: steps %d..%d, dt = %g (compiling the first chunk ...)",
                 start_step, end_step, self.dt)
        step = start_step
        while step < end_step:
            step0 = step
            bad_replica = None
            try:
                new_state, samples = self.driver.run(self.params, state, self.chunk_steps)
                # [replicas] (or one) flags: every sample of that run finite
                finite = np.logical_and.reduce([
                    np.isfinite(v).reshape(self.replicas or 1, -1).all(1)
                    for v in samples.values()])
                why = "" if finite.all() else "non-finite observables"
                if why and self.replicas is not None:
                    bad_replica = int(np.flatnonzero(~finite)[0])
            except ChunkBlowUp as err:
                why, bad_replica = err.reason, err.replica
            if why:
                error = self.driver.locate_blowup(self.params, state, self.chunk_steps, why,
                                                  bad_replica)
                return RunResult(state, "blowup", str(error))
            state = new_state
            now = time.perf_counter()
            step = step0 + self.chunk_steps
            if t_first is None:          # the first chunk includes the compilation
                t_first, step_first = now, step
                log.info("compilation and the first chunk of %d steps: %.1f s",
                         self.chunk_steps, now - t0)
            observed = [self.observables(self.replica(samples, r), step0, now - t0)
                        for r in range(self.replicas or 1)]
            obs = observed[0]
            for r, w in enumerate(writers):
                w.append_observables(observed[r])
                if step % run.leak_every == 0 and self.nv:
                    w.append_leaks(step, self.leak_count(self.replica(state, r)))
                if step % run.frame_every == 0:
                    w.write_frame(self, self.replica(state, r))
            if checkpoint is not None and step % run.checkpoint_every == 0:
                checkpoint(state)
            rate = (step - step_first) / (now - t_first) if now > t_first else float("nan")
            if progress is not None:
                progress({"step": step, "end": end_step, "steps_per_second": rate,
                          "eta": (end_step - step) / rate if rate > 0 else float("nan"),
                          "volume": float(obs.get("volume", [np.nan])[-1]),
                          "temperature": float(obs["temperature"][-1]),
                          "pressure": float(obs["pressure_water"][-1])})
            if stop():
                reason, message = "interrupted", f"interrupted at step {step}"
                break
        rate = ((step - step_first) / (time.perf_counter() - t_first)
                if t_first is not None and step > step_first else float("nan"))
        if checkpoint is not None and step % run.checkpoint_every:
            checkpoint(state)
        return RunResult(state, reason, message, rate)


# ----------------------------------------------------------------- stages
# A step count that no run reaches: `off_interval` of an output a run does not want.
_NEVER = 10**9


def off_interval(chunk_steps: int) -> int:
    """A multiple of ``chunk_steps`` that no run reaches: the ``run.*_every`` of an output
    (leaks, checkpoints, frames) that is off."""
    return chunk_steps * (_NEVER // chunk_steps)


def with_load(config: Config, load_toml: str) -> Config:
    """``config`` with ``[[load]]`` tables (TOML text) appended, parsed anew from its
    `Config.source` (which keeps values set by `Config.replace_run`; relative mesh
    paths resolved)."""
    return parse_config(config.replace_run().source + load_toml)


@dataclasses.dataclass
class StageRecord:
    """One stage of `run_stages`: its observables and frames (`dpdjax.io.MemoryWriter`).

    Attributes:
      label: the stage's name.
      start: absolute step at the start of the stage; steps: its length.
      window: absolute steps ``(first, last]`` of its averaging window.
      series: `dpdjax.io.MemoryWriter.series` of the stage.
      frames: ``(step, frame_fn(job, state))`` per chunk (empty without ``frame_fn``).
      leaks: `Job.leak_count` at the end (without the ``leaked`` indices).
      wall_s: wall time of the stage; steps_per_second: after the compilation.
    """

    label: str
    start: int
    steps: int
    window: tuple[int, int]
    series: dict
    frames: list
    leaks: dict
    wall_s: float
    steps_per_second: float


def run_stages(base: Config, stages, work, frame_fn=None, log=print
               ) -> tuple[System, list[StageRecord]]:
    """Run ``stages`` back to back on one system, chained through checkpoints.

    Each stage is its own config (``base`` with the stage's ``[[load]]`` tables,
    `with_load`), compiled anew; the state passes from one to the next by the restart
    path a user has (`dpdjax.io.write_checkpoint`, then `Job.restore`), the step count
    (and so the schedule time) continuing.

    Args:
      base: the case's `Config`.
      stages: ``(label, load_toml, steps, skip)`` tuples; the stage's averaging window
        is its last ``steps - skip`` steps.
      work: folder for the checkpoint that carries the state from stage to stage.
      frame_fn: ``(job, state) -> value`` recorded every chunk (None: no frames).
      log: ``str -> None`` for progress lines.

    Returns:
      ``(system, [StageRecord])``.
    """
    chunk = base.run.chunk_steps
    never = off_interval(chunk)
    ckpt = pathlib.Path(work) / "stage.ckpt.h5"
    system, records = None, []
    for label, load, steps, skip in stages:
        config = with_load(base, load).replace_run(
            steps=steps, leak_every=never, checkpoint_every=never,
            frame_every=chunk if frame_fn else never)
        if system is None:
            system, x, v = build_system(config)
            job = Job(system)
            state = job.start(x, v)
            leaks = job.leak_count(state)
            log(f"  built {system.counts()}; leaks at start: gas outside "
                f"{leaks['gas_outside']}, water inside {leaks['water_inside']}")
        else:
            job = Job(dataclasses.replace(system, config=config))
            state = job.restore(io.read_checkpoint(ckpt))
        start = int(state.step)
        recorder = io.MemoryWriter(frame_fn)
        t0 = time.perf_counter()
        result = job.advance(state, steps, writer=recorder)
        wall = time.perf_counter() - t0
        if result.reason != "done":
            raise RuntimeError(f"stage {label}: {result.reason}: {result.message}")
        io.write_checkpoint(ckpt, job, result.state)
        leaks = {k: v for k, v in job.leak_count(result.state).items() if k != "leaked"}
        series = recorder.series()
        records.append(StageRecord(label, start, steps, (start + skip, start + steps),
                                   series, recorder.frames, leaks, wall,
                                   result.steps_per_second))
        log(f"  stage {label}: {steps} steps in {wall:.0f} s ({result.steps_per_second:.1f}"
            f" steps/s after compile); T = {series['temperature'][-1]:.3f}; leaks: gas "
            f"outside {leaks['gas_outside']}, water inside {leaks['water_inside']}")
    ckpt.unlink(missing_ok=True)
    return system, records
