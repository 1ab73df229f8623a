"""The coupled run: DPD fluid + shell membrane + loads in one compiled step, host loop.

`CoupledRun` puts together, from a `dpdjax.system.System`:

* one jit-compiled step (the DPD engine's `DPDSimulation`, modified velocity-Verlet
  S81-S84) whose ``extra_force_fn`` unwraps the shell (`dpdjax.system.unwrap_shell`),
  adds ``-grad U`` of the membrane energy (S9/S14 + S33, autodiff) and the vertex loads
  of `dpdjax.protocols`, and whose ``params_fn`` sets ``a_ww`` of a pressure schedule at
  every step;
* the sampled observables (every ``run.sample_every`` steps, inside the compiled chunk):
  shell volume, area, diameters, elastic and bending energies, per-species kinetic sums,
  the region-resolved virial (`dpdjax.shell_observables.region_virial`), the largest
  displacement the next step will make, and the loads' own observables;
* the leak count (every ``run.leak_every`` steps, a separate compiled function);

and `CoupledRun.advance` is the host loop over chunks: observables turned into pressures
and temperatures, frames and
checkpoints handed to a writer (`dpdjax.io`), a blow-up check after every chunk, and a
``stop`` callback (Ctrl-C) honoured at chunk boundaries.

Blow-up: the DPD engine checks finiteness at the end of each chunk and carries, through
every step of the chunk, the largest displacement any bead made in one step. On a
non-finite state or a one-step displacement above r_c (`dpdjax.dpd.run.ChunkBlowUp`,
raised before any neighbor-list overflow handling, so that an exploding state is never
re-allocated for) the chunk is replayed step by step from its (good) start state, which
reproduces it exactly (pair-keyed noise, step-keyed protocol), to name the first
offending step and beads: `BlowUp`. The samples also
record ``max_step_displacement``, the largest move the *coming* step will make.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import protocols
from dpdjax import shell_observables as so
from dpdjax.dpd.run import ChunkBlowUp
from dpdjax.system import System, engine_options, relax_around_fixed_shell, unwrap_shell

# build and stepping stages with their times (printed by `dpdjax run`)
log = logging.getLogger("dpdjax")

__all__ = ["BlowUp", "CoupledRun", "RunResult", "MAX_STEP_DISPLACEMENT"]

# A bead that moves more than r_c in one step has jumped over its neighbours' whole
# interaction range: the run is no longer resolving the dynamics (issue 5).
MAX_STEP_DISPLACEMENT = 1.0
# Water beads tested by the leak count, relative to the number inside the padded
# bounding box at the start (fluctuations and moderate shape changes).
LEAK_CAPACITY_FACTOR = 2.0


class BlowUp(RuntimeError):
    """The run blew up; ``step`` and ``beads`` name where."""

    def __init__(self, message: str, step: int, beads: np.ndarray):
        super().__init__(message)
        self.step = step
        self.beads = beads


@dataclasses.dataclass
class RunResult:
    """What `CoupledRun.advance` ended with."""

    state: object
    nbrs: object
    reason: str               # "done", "interrupted" or "blowup"
    message: str = ""
    steps_per_second: float = float("nan")


def _cast(tree, dtype):
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree_util.tree_map(cast, tree)


@dataclasses.dataclass
class _Positions:
    """Stand-in state for `CoupledRun.leak_count` on bare positions."""

    positions: jax.Array


class CoupledRun:
    """A shell (or none) in DPD fluid, ready to run.

    Args:
      system: the `System`.
      chunk_steps, sample_every: override the config's (tests).
    """

    def __init__(self, system: System, chunk_steps: int | None = None,
                 sample_every: int | None = None):
        from dpdjax.dpd.run import DPDSimulation

        cfg = system.config
        self.system = system
        self.config = cfg
        self.dtype = system.dtype
        self.dt = float(cfg.run["dt"])
        self.chunk_steps = int(chunk_steps or cfg.run["chunk_steps"])
        self.sample_every = int(sample_every or cfg.run["sample_every"])
        self.box = np.asarray(system.box, float)
        self.pressure, self.loads = protocols.make_loads(cfg, system.shell)
        # a_ww of the pressure schedule, set at every step inside the compiled chunk
        self.params_fn = None if self.pressure is None else self.pressure.params_fn(self.dt)
        shell = system.shell
        if shell is not None:
            self.reference = _cast(shell.reference, self.dtype)
            self.membrane_params = _cast(shell.params, self.dtype)
        self.nv = system.n_vertices
        self.water_id = system.species_id("water")
        region = np.full(system.n_beads, 1, np.int32)          # 1: outside (water)
        if shell is not None:
            region[system.species == system.species_id("shell")] = -1
            region[system.species == system.species_id("gas")] = 0
        self.region = jnp.asarray(region)
        self.species = jnp.asarray(system.species)
        self.engine_options = engine_options(cfg, system.params)
        self.sim = DPDSimulation(
            system.params, system.box, system.species, dt=self.dt,
            chunk_steps=self.chunk_steps, **self.engine_options,
            extra_force_fn=self._extra_force if shell is not None else None,
            sample_fn=self._sample, sample_every=self.sample_every,
            params_fn=self.params_fn, max_step_displacement=MAX_STEP_DISPLACEMENT)
        self._replay_sim = None
        self._leak_fn = jax.jit(self._leaks) if shell is not None else None
        self.leak_capacity = 0

    # ----------------------------------------------------------------- traced pieces
    def shell_vertices(self, positions):
        """``[n_v, 3]`` unwrapped shell vertices of wrapped bead ``positions``."""
        return unwrap_shell(positions[: self.nv], self.system.shell.tree,
                            jnp.asarray(self.box, positions.dtype))

    def _membrane_energy(self, vertices):
        from dpdjax import membrane as mb

        return mb.membrane_energy(vertices, self.reference, self.membrane_params,
                                  self.system.shell.model)

    def _extra_force(self, positions, velocities, step, nbrs):
        vertices = self.shell_vertices(positions)
        f = -jax.grad(self._membrane_energy)(vertices)
        for load in self.loads:
            f = f + load.forces(vertices, step)
        rest = jnp.zeros((positions.shape[0] - self.nv, 3), positions.dtype)
        return jnp.concatenate([f, rest])

    def _sample(self, state, nbrs):
        from dpdjax import membrane as mb

        x, v = state.positions, state.velocities
        params = self.sim.params
        dtype = x.dtype
        dt = jnp.asarray(self.dt, dtype)
        masses = params.mass.astype(dtype)[self.species]
        from dpdjax.dpd.forces import pair_terms

        terms = pair_terms(x, v, self.species, nbrs.idx, params, jnp.asarray(self.box, dtype),
                           state.seed, state.step, dt, self.sim.noise)
        out = so.region_virial(terms, x, v, self.species, params, self.region, 2)
        # the a_ab table of this step's force (the virial is recorded without it)
        out["conservative"] = self.sim.params_at_step(params, state.step).conservative
        kinetic = masses * jnp.sum(v * v, axis=-1)
        out["kinetic_species"] = jnp.zeros(params.n_species, dtype).at[self.species].add(
            kinetic)
        step_move = dt * v + (0.5 * dt * dt) * state.forces / masses[:, None]
        out["max_step_displacement"] = jnp.max(jnp.linalg.norm(step_move, axis=-1))
        if self.nv:
            vertices = self.shell_vertices(x)
            shell = self.system.shell
            out["volume"] = mb.enclosed_volume(vertices, self.reference.triangles)
            out["wall_pressure"] = so.wall_pressures(terms, self.species, vertices,
                                                     self.reference.triangles,
                                                     params.n_species)
            out["area"] = mb.surface_area(vertices, self.reference.triangles)
            if shell.reference.axis_vertices is not None:
                bottom, top = shell.reference.axis_vertices
                axis = vertices[top] - vertices[bottom]
            else:
                axis = jnp.asarray(shell.axis, dtype)
            out["diameter_along"], out["diameter_across"] = so.diameters(vertices, axis)
            terms = mb.energy_terms(vertices, self.reference, self.membrane_params,
                                    shell.model)
            out["energy_elastic"] = terms.get("lim", 0.0) + terms.get("orthotropic", 0.0)
            out["energy_bending"] = terms.get("kantor", jnp.zeros((), dtype))
            for load in self.loads:
                out.update(load.observe(vertices))
        return out

    def _leaks(self, positions):
        vertices = self.shell_vertices(positions)
        return so.count_leaks(positions, self.species, vertices, self.reference.triangles,
                              jnp.asarray(self.box, positions.dtype),
                              jnp.asarray(self.system.gas_index), self.water_id,
                              self.leak_capacity)

    # ----------------------------------------------------------------- host side
    def start(self, positions, velocities):
        """``(state, nbrs)`` from initial arrays (seed from the config).

        With ``run.equilibrate_steps > 0`` the fluid positions are first relaxed around
        the fixed shell (`relax_fluid`); the velocities are kept.
        """
        if self.config.run["equilibrate_steps"] > 0:
            t0 = time.perf_counter()
            log.info("relaxation: %d fluid steps at dt = %g around the fixed shell ...",
                     self.config.run["equilibrate_steps"], self.config.run["equilibrate_dt"])
            positions = self.relax_fluid(positions)
            log.info("relaxation: done (%.1f s)", time.perf_counter() - t0)
        t0 = time.perf_counter()
        x = jnp.asarray(positions, self.dtype)
        v = jnp.asarray(velocities, self.dtype)
        self._set_leak_capacity(np.asarray(positions))
        state, nbrs = self.sim.init(x, v, seed=self.config.system["seed"])
        log.info("neighbor list (%d pair slots) and initial forces (%.1f s)",
                 nbrs.idx.shape[1], time.perf_counter() - t0)
        return state, nbrs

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
        steps = int(run["equilibrate_steps"] if steps is None else steps)
        dt = float(run["equilibrate_dt"] if dt is None else dt)
        if steps < 1:
            raise ValueError(f"relax_fluid: steps = {steps}; allowed: steps >= 1")
        system = self.system
        positions = np.asarray(positions)
        chunk = min(self.chunk_steps, steps)
        sim, state, _ = relax_around_fixed_shell(
            system.params, system.box, system.species, positions, steps, dt,
            self.engine_options, self.config.system["seed"] + 7919,
            float(self.config.system["kT"]), chunk, self.dtype)
        is_shell = (system.species == system.species_id("shell") if system.shell is not None
                    else np.zeros(system.n_beads, bool))
        relaxed = np.asarray(state.positions).copy()
        relaxed[is_shell] = positions[is_shell]
        self.relax_stats = {"steps": max(1, steps // chunk) * chunk, "dt": dt,
                            "max_move": float(sim.last_max_move)}
        if system.shell is not None:
            self._set_leak_capacity(relaxed)
            counts = self.leak_count(_Positions(jnp.asarray(relaxed, self.dtype)))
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
        vertices = np.asarray(self.shell_vertices(jnp.asarray(positions)))
        size = vertices.max(0) - vertices.min(0) + 2.0
        density = self.config.fluid["water_density"]
        n_water = int(np.sum(self.system.species == self.water_id))
        self.leak_capacity = int(min(n_water, LEAK_CAPACITY_FACTOR * density * np.prod(size)
                                     + 64))

    def restore(self, checkpoint: dict):
        """``(state, nbrs)`` exactly as saved by `dpdjax.io.write_checkpoint`."""
        from dpdjax.integrate import MDState

        c = checkpoint
        state = MDState(*(jnp.asarray(c[k]) for k in ("positions", "velocities", "forces",
                                                       "displacement")),
                        step=jnp.asarray(c["step"], jnp.int32),
                        seed=jnp.asarray(c["seed"], jnp.uint32))
        self.sim.stats.extra_capacity = int(c["extra_capacity"])
        nbrs = self.sim.allocate(jnp.asarray(c["reference_position"]))
        self._set_leak_capacity(np.asarray(c["positions"]))
        return state, nbrs

    def leak_count(self, state) -> dict:
        """Host dict of the leak counts at ``state`` (empty for pure water)."""
        if self._leak_fn is None:
            return {}
        out = self._leak_fn(state.positions)
        return {"gas_outside": int(out["gas_outside"]),
                "water_inside": int(out["water_inside"]),
                "water_candidates": int(out["water_candidates"]),
                "capacity": self.leak_capacity,
                "leaked": np.flatnonzero(np.asarray(out["leaked"]))}

    def observables(self, samples: dict, step0: int, wall: float) -> dict:
        """Host time series from a chunk's raw samples (pressures, temperatures, ...)."""
        s = {k: np.asarray(v, float) for k, v in samples.items()}
        n = len(s["max_step_displacement"])
        steps = step0 + self.sample_every * (np.arange(n) + 1)
        a = s.pop("conservative")                     # [n, species, species], per sample
        names = self.sim.params.species
        counts = self.system.counts()
        kT = self.config.system["kT"]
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
            wall = s.pop("wall_pressure")
            out["pressure_outside"] = wall[:, self.water_id]
            out["pressure_inside"] = -wall[:, self.system.species_id("gas")]
        else:
            out["pressure_outside"] = out["pressure_water"]
        w = self.sim.params.index("water")
        out["a_ww"] = a[:, w, w]
        out["pressure_eos"] = protocols.eos_pressure(
            a[:, w, w], self.config.fluid["water_density"], kT)
        for key in s:
            if key not in ("unit_conservative", "dissipative_random", "kinetic",
                           "kinetic_species"):
                out[key] = s[key]
        return out

    def _replay(self, state, nbrs, n_steps: int, params):
        """Find the first bad step of a chunk by replaying it one step at a time."""
        from dpdjax.dpd.run import DPDSimulation

        if self._replay_sim is None:
            sim = self.sim
            self._replay_sim = DPDSimulation(
                sim.params, sim.box, self.system.species, dt=self.dt, chunk_steps=1,
                extra_force_fn=sim.extra_force_fn, params_fn=sim.params_fn,
                **self.engine_options)
        replay = self._replay_sim
        replay.stats.extra_capacity = self.sim.stats.extra_capacity
        box = self.box
        dt = jnp.asarray(self.dt, state.positions.dtype)
        for _ in range(n_steps):
            before = np.asarray(state.positions)
            # the compiled step itself, not replay.run: run() raises on a non-finite
            # state without returning it, and that state is what names the beads
            state, nbrs = replay._chunk(state, nbrs, params, replay.species, dt,
                                        n_steps=1)[:2]
            after = np.asarray(state.positions)
            moved = after - before
            moved = np.linalg.norm(moved - box * np.round(moved / box), axis=1)
            bad = ~np.isfinite(after).all(1) | ~np.isfinite(
                np.asarray(state.velocities)).all(1) | ~(moved <= MAX_STEP_DISPLACEMENT)
            if bad.any():
                return int(state.step), np.flatnonzero(bad)
        return int(state.step), np.zeros(0, int)

    def _blowup(self, state, nbrs, params, why: str) -> BlowUp:
        step, beads = self._replay(state, nbrs, self.chunk_steps, params)
        names = np.asarray(self.sim.params.species)[self.system.species[beads]] if len(
            beads) else []
        listed = ", ".join(f"{b} ({n})" for b, n in list(zip(beads, names))[:10])
        more = f" and {len(beads) - 10} more" if len(beads) > 10 else ""
        return BlowUp(f"blow-up at step {step}: {why}; beads {listed}{more} (non-finite or "
                      f"moved more than {MAX_STEP_DISPLACEMENT:g} r_c in one step); reduce "
                      "run.dt or check the loads", step, beads)

    def advance(self, state, nbrs, n_steps: int, writer=None,
                progress: Callable[[dict], None] | None = None,
                stop: Callable[[], bool] = lambda: False,
                checkpoint: Callable[[object, object], None] | None = None) -> RunResult:
        """Run ``n_steps`` (a multiple of ``chunk_steps``) chunk by chunk.

        Args:
          state, nbrs: from `start` or `restore`.
          n_steps: steps to run.
          writer: optional `dpdjax.io.TrajectoryWriter` (observables, frames, leaks).
          progress: called after every chunk with a dict (step, steps_per_second, eta,
            volume, temperature).
          stop: polled after every chunk; True ends the run ("interrupted").
          checkpoint: ``(state, nbrs) -> None``, called every ``run.checkpoint_every``
            steps, at the end and on interruption (never with a bad state).

        Returns:
          `RunResult`; on a blow-up the state is the last good one (a chunk start).
        """
        run = self.config.run
        if n_steps % self.chunk_steps:
            raise ValueError(f"steps: {n_steps}; allowed: a multiple of run.chunk_steps = "
                             f"{self.chunk_steps}")
        start_step = int(state.step)
        end_step = start_step + n_steps
        t0 = time.perf_counter()
        t_first = None
        step_first = start_step
        reason, message = "done", ""
        log.info("stepping: steps %d..%d, dt = %g (compiling the first chunk ...)",
                 start_step, end_step, self.dt)
        while int(state.step) < end_step:
            step0 = int(state.step)
            params = self.sim.params
            try:
                new_state, new_nbrs, samples = self.sim.run(state, nbrs, self.chunk_steps,
                                                            params=params)
                bad = not all(np.isfinite(np.asarray(v)).all() for v in
                              jax.tree_util.tree_leaves(samples))
                why = "non-finite observables" if bad else ""
            except ChunkBlowUp as err:
                why = err.reason
            if why:
                error = self._blowup(state, nbrs, params, why)
                return RunResult(state, nbrs, "blowup", str(error))
            state, nbrs = new_state, new_nbrs
            now = time.perf_counter()
            if t_first is None:          # the first chunk includes the compilation
                t_first, step_first = now, int(state.step)
                log.info("compilation and the first chunk of %d steps: %.1f s",
                         self.chunk_steps, now - t0)
            step = int(state.step)
            obs = self.observables(samples, step0, now - t0)
            if writer is not None:
                writer.append_observables(obs)
                if step % run["leak_every"] == 0 and self.nv:
                    writer.append_leaks(step, self.leak_count(state))
                if step % run["frame_every"] == 0:
                    writer.write_frame(self, state)
            if checkpoint is not None and step % run["checkpoint_every"] == 0:
                checkpoint(state, nbrs)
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
        rate = ((int(state.step) - step_first) / (time.perf_counter() - t_first)
                if t_first is not None and int(state.step) > step_first else float("nan"))
        if checkpoint is not None and int(state.step) % run["checkpoint_every"]:
            checkpoint(state, nbrs)
        return RunResult(state, nbrs, reason, message, rate)
