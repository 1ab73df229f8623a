"""Chunked, jit-compiled DPD runs with overflow-safe neighbor lists (SI S4).

A run is a host loop over chunks; a chunk is ``chunk_steps`` jit-compiled steps under
``lax.scan`` (modified velocity-Verlet S81-S84, `dpdjax.integrate`; DPD forces
`dpdjax.dpd.forces`; the neighbor list refreshed inside the step, `dpdjax.dpd.neighbors`).
After every chunk the host reads ``did_buffer_overflow``: if any rebuild in the chunk
did not fit the list's capacity, the chunk's results are discarded, the list is
re-allocated larger and the chunk is replayed from its saved start state. No pair is
ever dropped, and since the list is re-allocated from its own reference positions and the
noise is keyed on bead indices, the replay is bit-identical to a run that never
overflowed (`DPDSimulation.stats` counts the re-allocations).

Positions stay wrapped in ``[0, box)``; ``MDState.displacement`` is the unwrapped
displacement since the start (for the MSD).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import integrate, observables
from dpdjax.dpd import cell_list as _cell_list
from dpdjax.dpd import forces as _forces
from dpdjax.dpd import neighbors as _neighbors
from dpdjax.dpd import noise as _noise
from dpdjax.dpd.species import DPDParameters, validate_box

__all__ = ["RunStats", "DPDSimulation", "ChunkBlowUp", "random_fluid"]

# Steps per jit-compiled chunk: long enough that the host round trip (overflow check,
# output) is negligible, short enough that a replay after an overflow is cheap.
DEFAULT_CHUNK_STEPS = 100
# Re-allocation retries before giving up (each doubles the extra capacity).
_MAX_REALLOCATIONS_PER_CHUNK = 8

SampleFn = Callable[[integrate.MDState, Any], Any]


class ChunkBlowUp(RuntimeError):
    """A chunk ended with a non-finite state, or a step of it moved a bead too far.

    Raised by `DPDSimulation.run` before any overflow handling: a blown-up state also
    overflows the neighbor list, and re-allocating for it only grows the list without
    end. The state of the run is the chunk's start (the last good state).

    Attributes:
      step: the step the chunk started at; reason: what was wrong (one phrase).
    """

    def __init__(self, message: str, step: int, reason: str):
        super().__init__(message)
        self.step = step
        self.reason = reason


@dataclasses.dataclass
class RunStats:
    """Host-side counters of a `DPDSimulation`.

    Attributes:
      steps: steps accepted so far.
      chunks: chunks accepted.
      reallocations: neighbor-list re-allocations (each followed by a replay).
      extra_capacity: current extra capacity handed to jax-md at (re-)allocation.
      rebuilds: neighbor-list rebuilds inside accepted chunks (half-skin criterion).
    """

    steps: int = 0
    chunks: int = 0
    reallocations: int = 0
    extra_capacity: int = 0
    rebuilds: int = 0


def random_fluid(key: jax.Array, n: int, box, params: DPDParameters, species=None,
                 dtype=None) -> tuple[jax.Array, jax.Array]:
    """Uniformly random positions and Maxwell-Boltzmann velocities with zero momentum.

    Args:
      key: a ``jax.random`` key.
      n: number of beads.
      box: ``[3]`` box sides.
      params: for the masses and ``k_BT``.
      species: ``[N]`` species ids (None for one species).
      dtype: float dtype of the arrays (default: JAX's default float).

    Returns:
      ``positions [N, 3]`` in ``[0, box)`` and ``velocities [N, 3]``.
    """
    dtype = dtype or jnp.zeros(()).dtype
    kpos, kvel = jax.random.split(key)
    box = jnp.asarray(box, dtype)
    positions = jax.random.uniform(kpos, (n, 3), dtype) * box
    masses = _bead_masses(params, species, n).astype(dtype)
    velocities = jax.random.normal(kvel, (n, 3), dtype) * jnp.sqrt(
        params.kT.astype(dtype) / masses)[:, None]
    momentum = jnp.sum(masses[:, None] * velocities, axis=0)
    velocities = velocities - momentum / jnp.sum(masses)
    return positions, velocities


def _bead_masses(params: DPDParameters, species, n: int) -> jax.Array:
    if species is None:
        return jnp.broadcast_to(params.mass[0], (n,))
    return params.mass[jnp.asarray(species)]


def _wall_mask(params: DPDParameters, species, wall_species) -> np.ndarray | None:
    """``[N]`` bool mask of the beads of ``wall_species`` (checked: zero mutual a, gamma)."""
    if not wall_species:
        return None
    ids = [params.index(name) for name in wall_species]
    a = np.asarray(params.conservative)
    gamma = np.asarray(params.dissipative)
    for s in ids:
        for t in ids:
            if a[s, t] != 0 or gamma[s, t] != 0:
                raise ValueError(
                    f"wall_species: {params.species[s]}-{params.species[t]} pairs have "
                    f"a = {a[s, t]:g}, gamma = {gamma[s, t]:g}; allowed: species whose "
                    "mutual a and gamma are 0")
    if species is None:
        raise ValueError("wall_species: needs per-bead species ids; allowed: an [N] int "
                         "array with wall_species")
    return np.isin(np.asarray(species), ids)


class DPDSimulation:
    """A DPD fluid (plus optional extra force terms) in a periodic box.

    Args:
      params: `DPDParameters` (a pytree; passed to the compiled chunk as an argument).
      box: scalar or ``[3]`` box sides (each >= 2 r_c).
      species: ``[N]`` int species ids; None for a one-species fluid.
      dt: time step.
      lam: ``lambda`` of S82.
      neighbor_settings: `NeighborSettings` (skin, capacity).
      chunk_steps: steps per compiled chunk.
      noise: ``"gaussian"`` or ``"uniform"`` pair noise.
      extra_force_fn: optional extra `integrate.ForceFn` summed with the DPD forces; it
        receives the neighbor list as ``aux``.
      sample_fn: optional ``(state, nbrs) -> pytree`` recorded every ``sample_every``
        steps (``chunk_steps`` must be a multiple of it); ``"fluid"`` records
        `fluid_sample`.
      sample_every: sampling interval in steps.
      params_fn: optional ``(params, step) -> params``, traced: the parameters of the
        force evaluated at ``step`` (a protocol that changes ``a_ab`` step by step, e.g.
        `dpdjax.protocols.PressureSchedule.params_fn`). It must depend on the step only,
        so that a restart or a replay reproduces the run.
      max_step_displacement: a chunk in which any bead moved more than this in one step
        is a blow-up (`ChunkBlowUp`), as is a non-finite chunk; None checks finiteness
        only.
      wall_species: names of species whose mutual pairs carry no DPD force (``a`` and
        ``gamma`` zero between any two of them, e.g. the shell vertices, held together by
        the membrane energy instead): the ``"cells"`` neighbor builder leaves those pairs
        out of the list, and the cell capacity is set by the fluid alone. Their mutual
        ``a``, ``gamma`` are then fixed at zero (not differentiable, not changed by
        ``params_fn``).

    Every chunk also returns the largest displacement any bead made in any one of its
    steps (``last_max_move`` after `run`, the maximum over the call), exact per step.
    """

    def __init__(
        self,
        params: DPDParameters,
        box,
        species=None,
        dt: float = 0.01,
        lam: float = integrate.DEFAULT_LAMBDA,
        neighbor_settings: _neighbors.NeighborSettings = _neighbors.NeighborSettings(),
        chunk_steps: int = DEFAULT_CHUNK_STEPS,
        noise: str = "gaussian",
        extra_force_fn: integrate.ForceFn | None = None,
        sample_fn: SampleFn | str | None = None,
        sample_every: int = 1,
        params_fn: Callable[[DPDParameters, jax.Array], DPDParameters] | None = None,
        wall_species: tuple[str, ...] = (),
        max_step_displacement: float | None = None,
    ):
        self.box = validate_box(box, params.cutoff)
        if params.n_species > 1 and species is None:
            raise ValueError("species: per-bead species ids are required for "
                             f"{params.n_species} species; allowed: an [N] int array")
        if species is not None:
            species = np.asarray(species, dtype=np.int32)
            if species.size and (species.min() < 0 or species.max() >= params.n_species):
                raise ValueError(f"species: ids must lie in [0, {params.n_species})")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: {dt}; allowed: dt > 0")
        if chunk_steps < 1 or chunk_steps % sample_every:
            raise ValueError(f"chunk_steps: {chunk_steps}; allowed: a positive multiple of "
                             f"sample_every = {sample_every}")
        if noise not in _noise.NOISE_KINDS:
            raise ValueError(f"noise: {noise!r}; allowed: {', '.join(_noise.NOISE_KINDS)}")
        self.params = params
        self.species = None if species is None else jnp.asarray(species)
        self.dt = float(dt)
        self.lam = float(lam)
        self.settings = neighbor_settings
        self.chunk_steps = int(chunk_steps)
        self.noise = noise
        self.extra_force_fn = extra_force_fn
        self._fluid = sample_fn == "fluid"
        self.sample_fn = self.fluid_sample if self._fluid else sample_fn
        self.sample_every = int(sample_every)
        self.params_fn = params_fn
        self.last_max_move = 0.0
        self.max_step_displacement = max_step_displacement
        self.wall_species = tuple(wall_species)
        wall = _wall_mask(params, species, self.wall_species)
        self.neighbor_fns = _neighbors.neighbor_list_fns(self.box, params.cutoff,
                                                         neighbor_settings, wall)
        self.stats = RunStats()
        self._chunk = jax.jit(self._run_chunk, static_argnames=("n_steps",))

    # -- pure pieces (traced) -------------------------------------------------------

    def force_fn(self, params: DPDParameters, species, dt, seed) -> integrate.ForceFn:
        """The step's `integrate.ForceFn`: DPD pair forces plus the extra term, if any.

        The DPD term reads the pair list from ``aux`` (the jax-md neighbor list).
        """
        box, noise, extra = self.box, self.noise, self.extra_force_fn

        def total(positions, velocities, step, nbrs):
            f = _forces.dpd_forces(positions, velocities, species, nbrs.idx, params, box,
                                   seed, step, dt, noise)
            if extra is not None:
                f = f + extra(positions, velocities, step, nbrs)
            return f

        return total

    def params_at_step(self, params: DPDParameters, step) -> DPDParameters:
        """The parameters of the force evaluated at ``step`` (``params_fn``, if any)."""
        return params if self.params_fn is None else self.params_fn(params, step)

    def _step(self, state, nbrs, params, species, dt):
        params = self.params_at_step(params, state.step + 1)
        force_fn = self.force_fn(params, species, dt, state.seed)
        masses = _bead_masses(params, species, state.positions.shape[0])
        return integrate.modified_velocity_verlet_step(
            state, nbrs, force_fn, masses, dt,
            shift_fn=integrate.periodic_shift(self.box), lam=self.lam,
            prepare_fn=lambda positions, aux: _neighbors.update(aux, positions))

    def _run_chunk(self, state, nbrs, params, species, dt, n_steps: int):
        every = self.sample_every if self.sample_fn is not None else 1

        def inner(carry, _):
            s, nb, max_move = carry
            new, new_nb = self._step(s, nb, params, species, dt)
            # the exact move of this step (the unwrapped displacement's increment); NaN
            # propagates through max, so a non-finite step also shows here
            move = _cell_list.max_squared_norm((new.displacement - s.displacement).T)
            return (new, new_nb, jnp.maximum(max_move, move)), None

        def outer(carry, _):
            carry, _ = jax.lax.scan(inner, carry, None, length=every)
            if self.sample_fn is None:
                sample = None
            elif self._fluid:       # the parameters of this run and step, not the defaults
                sample = self.fluid_sample(carry[0], carry[1], params=self.params_at_step(
                    params, carry[0].step))
            else:
                sample = self.sample_fn(carry[0], carry[1])
            return carry, sample

        (state, new_nbrs, max_move), samples = jax.lax.scan(
            outer, (state, nbrs, jnp.zeros((), state.positions.dtype)), None,
            length=n_steps // every)
        rebuilds = new_nbrs.rebuilds - nbrs.rebuilds
        nbrs = new_nbrs
        finite = jnp.all(jnp.isfinite(state.positions)) & jnp.all(
            jnp.isfinite(state.velocities))
        return state, nbrs, samples, finite, rebuilds, jnp.sqrt(max_move)

    def fluid_sample(self, state, nbrs, params: DPDParameters | None = None
                     ) -> dict[str, jax.Array]:
        """Fluid observables of a state: temperature, pressure parts, momentum, MSD.

        ``params`` are the parameters of the state's force (default: the constructor's,
        with ``params_fn`` at the state's step); inside a run, those of the run.

        Returns:
          dict with ``temperature []``, ``pressure_kinetic``, ``pressure_conservative``,
          ``pressure_dissipative``, ``pressure_random`` (``[]`` each, ``tr(P) / 3``),
          ``pressure_tensor [3, 3]`` (total), ``momentum [3]``, ``msd []``.
        """
        if params is None:
            params = self.params_at_step(self.params, state.step)
        dtype = state.positions.dtype
        masses = _bead_masses(params, self.species, state.positions.shape[0]).astype(dtype)
        tensor = observables.pressure_tensor(
            state.positions, state.velocities, masses, self.species, nbrs.idx, params,
            self.box, state.seed, state.step, jnp.asarray(self.dt, dtype), self.noise)
        out = {f"pressure_{k}": observables.scalar_pressure(v)
               for k, v in tensor._asdict().items()}
        out.update(
            temperature=observables.kinetic_temperature(state.velocities, masses),
            pressure_tensor=tensor.total,
            momentum=observables.total_momentum(state.velocities, masses),
            msd=observables.mean_squared_displacement(state.displacement),
        )
        return out

    # -- host side ------------------------------------------------------------------

    def _check_blowup(self, start, finite: bool, max_move: float, length: int):
        step = int(start.step)
        where = f"in steps {step + 1}..{step + length}"
        if not finite:
            raise ChunkBlowUp(f"non-finite positions or velocities {where}; reduce dt",
                              step, "non-finite positions or velocities")
        limit = self.max_step_displacement
        if limit is not None and not max_move <= limit:
            raise ChunkBlowUp(f"a bead moved {max_move:.3g} > {limit:g} in one step {where}; "
                              "reduce dt", step, f"a step moved a bead more than {limit:g}")

    def allocate(self, positions) -> Any:
        """A neighbor list at ``positions`` (after the capacity check)."""
        _neighbors.check_capacity(positions, self.box, self.params.cutoff, self.settings,
                                  self.stats.extra_capacity)
        return _neighbors.allocate(self.neighbor_fns, positions, self.stats.extra_capacity,
                                   self.settings.capacity_multiplier)

    def reallocate(self, nbrs, extra_capacity: int | None = None) -> Any:
        """The same list in a larger buffer (counted in ``stats.reallocations``)."""
        if extra_capacity is not None:
            self.stats.extra_capacity = int(extra_capacity)
        _neighbors.check_capacity(nbrs.reference_position, self.box, self.params.cutoff,
                                  self.settings, self.stats.extra_capacity)
        self.stats.reallocations += 1
        return _neighbors.reallocate(self.neighbor_fns, nbrs, self.stats.extra_capacity,
                                     self.settings.capacity_multiplier)

    def init(self, positions, velocities, seed: int = 0, step: int = 0):
        """``(MDState, neighbor list)`` at the given positions (wrapped into the box)."""
        positions = jnp.mod(positions, jnp.asarray(self.box, positions.dtype))
        nbrs = self.allocate(positions)
        seed_arr = jnp.asarray(seed, jnp.uint32)
        force_fn = self.force_fn(self.params_at_step(self.params, step), self.species,
                                 jnp.asarray(self.dt, positions.dtype), seed_arr)
        state = integrate.init_state(positions, velocities, force_fn, nbrs, seed_arr, step)
        return state, nbrs

    def run(self, state, nbrs, n_steps: int, params: DPDParameters | None = None):
        """Advance ``n_steps`` in chunks, re-allocating and replaying on overflow.

        Args:
          state: `integrate.MDState`.
          nbrs: its neighbor list (from `init`, a previous `run` or `reallocate`).
          n_steps: number of steps (a multiple of ``sample_every`` when sampling).
          params: parameters for this run (default: the constructor's; ``params_fn``
            applies on top, step by step).

        Returns:
          ``(state, nbrs, samples)``: samples stacked along a leading axis (numpy), or
          None without a ``sample_fn``.

        Raises:
          ChunkBlowUp: non-finite positions or velocities, or a one-step move above
            ``max_step_displacement`` (checked before the overflow: a blown-up chunk is
            never re-allocated for); ``state`` is then the last good one.
          RuntimeError: a list that still overflows after repeated re-allocation.
          ValueError: a re-allocation past the physical ceiling (`check_capacity`).
        """
        params = self.params if params is None else params
        dt = jnp.asarray(self.dt, state.positions.dtype)
        collected = []
        done = 0
        self.last_max_move = 0.0
        while done < n_steps:
            length = min(self.chunk_steps, n_steps - done)
            for _ in range(_MAX_REALLOCATIONS_PER_CHUNK + 1):
                new_state, new_nbrs, samples, finite, rebuilds, max_move = self._chunk(
                    state, nbrs, params, self.species, dt, n_steps=length)
                self._check_blowup(state, bool(finite), float(max_move), length)
                if not bool(new_nbrs.did_buffer_overflow):
                    break
                nbrs = self.reallocate(nbrs, max(1, 2 * self.stats.extra_capacity))
            else:
                raise RuntimeError(f"neighbor list still overflows after "
                                   f"{_MAX_REALLOCATIONS_PER_CHUNK} re-allocations")
            state, nbrs = new_state, new_nbrs
            self.last_max_move = max(self.last_max_move, float(max_move))
            if samples is not None:
                collected.append(jax.tree_util.tree_map(np.asarray, samples))
            done += length
            self.stats.steps += length
            self.stats.chunks += 1
            self.stats.rebuilds += int(rebuilds)
        if not collected:
            return state, nbrs, None
        return state, nbrs, jax.tree_util.tree_map(lambda *x: np.concatenate(x), *collected)
