"""The pure simulator: ``init_fn``, ``step_fn``, ``chunk_fn`` over explicit states and
parameters (DPD fluid S79-S80, modified velocity-Verlet S81-S84, shell S9/S14 + S33).

Modelled on jax-md's ``init_fn, apply_fn = simulate.nve(...)``: a `Simulator` is built
once from the *static* description of a system (box, species of every bead, shell
topology, neighbor-list settings, what is sampled) and holds no numbers that a user may
want to change; every such number is a leaf of the `Params` pytree handed to each call:

* ``dpd``: the `dpdjax.dpd.species.DPDParameters` (``a_ab``, ``gamma_ab``, masses,
  ``k_BT``);
* ``dt``: the time step;
* ``membrane``, ``reference``: the `dpdjax.membrane.MembraneParams` (K_a, mu, kappa_b,
  ...) and the stress-free `dpdjax.membrane.Reference` geometry (l0, A0, theta0, ...);
* ``pressure``: the `dpdjax.protocols.PressureSchedule` (``a_ww(t)``, S4.4), or None;
* ``loads``: the vertex loads (`dpdjax.protocols.Tweezers`, ``Torsion``,
  ``ConstantForce``), pytrees whose magnitudes are leaves;
* ``boundary``: the `dpdjax.obmd.BoundaryParams` of an open system (p_xx, P_yx, the
  buffer mass control, USHER), or None in a periodic box.

So a new value of any of them reuses the compiled chunk (nothing is baked in as a
constant), ``jax.grad`` of an observable of a run flows to all of them, and ``jax.vmap``
sweeps any of them (or the seed) over replicas. The functions are pure; the host loop
that reads the overflow and blow-up flags and re-allocates is `dpdjax.driver.Driver`.

The state is a `State`: the integrator's `dpdjax.integrate.MDState` and the neighbor
list (`dpdjax.dpd.neighbors.PairList`), whose capacity is a static shape. A chunk
reports, besides its samples, whether any rebuild overflowed that capacity, whether the
state stayed finite and the largest one-step move of any bead (`Report`); acting on those
needs the host (a new capacity is a new shape). The multiple-time-step scheme
(``substeps`` > 1) is `dpdjax.impulse`, the chunk samples `dpdjax.sampling`.

Gradients (`rollout`): a run of ``n_chunks x chunk_steps`` steps under ``lax.scan``
with each chunk ``jax.checkpoint``-ed stores only the chunk-start states on the forward
pass and recomputes one chunk at a time on the backward pass. What is and is not
differentiable:

* the pair noise is keyed on (seed, step, i, j) (`dpdjax.dpd.noise`), so a run is a
  deterministic function of its parameters and initial state;
* the neighbor-list rebuild decisions (half-skin rule) and the pair order are integer
  functions of the positions with zero derivative; a rebuild changes which pairs beyond
  ``r_c`` are listed (all with zero force) and the order of the force sums, i.e. the
  trajectory by round-off only, so the derivative ignores them correctly;
* ``sigma = sqrt(2 k_BT gamma)`` has an infinite derivative at ``gamma = 0``; the pair
  tables of the project put ``gamma = 0`` on the shell-shell pairs, which never enter
  the list, so `dpdjax.dpd.species.DPDParameters.random_amplitude` takes the derivative
  there as 0 (a subgradient) instead of 0 x inf = NaN poisoning d/dk_BT;
* the periodic wrap and the shell unwrapping shift by whole box lengths (zero
  derivative), so d(wrapped)/d(unwrapped) is the identity.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import geometry, impulse, integrate, obmd, sampling
from dpdjax._pytree import Replace, dataclass_pytree
from dpdjax import membrane as mb
from dpdjax.checkpointed import checkpointed_scan
from dpdjax.dpd import cell_list as _cell_list
from dpdjax.dpd import forces as _forces
from dpdjax.dpd import neighbors as _neighbors
from dpdjax.dpd import noise as _noise
from dpdjax.dpd.species import DPDParameters, validate_box

__all__ = ["Params", "State", "Report", "Shell", "Simulator", "rollout", "cast_params",
           "SAMPLES"]

# What a chunk records every ``sample_every`` steps: nothing, the fluid observables
# (`Simulator.fluid_sample`), or the coupled-run observables (`Simulator.coupled_sample`).
SAMPLES = (None, "fluid", "coupled")


@dataclass_pytree
@dataclasses.dataclass(frozen=True)
class Params(Replace):
    """Every number of a run that may change without a recompilation (a pytree).

    Attributes:
      dpd: `DPDParameters`.
      dt: ``[]`` time step (tau).
      membrane: `dpdjax.membrane.MembraneParams`, or None without a shell.
      reference: `dpdjax.membrane.Reference` (stress-free geometry; its integer
        topology arrays are leaves too: differentiate with ``allow_int=True`` or with
        respect to a sub-tree, e.g. ``params.membrane``).
      pressure: `dpdjax.protocols.PressureSchedule` or None.
      loads: tuple of vertex loads (`dpdjax.protocols`).
      boundary: `dpdjax.obmd.BoundaryParams`, or None without an open boundary.
    """

    dpd: DPDParameters
    dt: jax.Array
    membrane: mb.MembraneParams | None = None
    reference: mb.Reference | None = None
    pressure: Any = None
    loads: tuple = ()
    boundary: Any = None


@dataclass_pytree
@dataclasses.dataclass(frozen=True)
class State:
    """The dynamic state of a run (a pytree): integrator state, neighbor list and, in an
    open system, the boundary's counters (`dpdjax.obmd.OpenState`)."""

    md: integrate.MDState
    pairs: _neighbors.PairList
    open: Any = None

    # the integrator state's arrays, read through
    positions = property(lambda self: self.md.positions, doc="``[N, 3]`` positions.")
    velocities = property(lambda self: self.md.velocities, doc="``[N, 3]`` velocities.")
    step = property(lambda self: self.md.step, doc="``[]`` step counter.")
    seed = property(lambda self: self.md.seed, doc="``[]`` noise seed.")


@dataclass_pytree
@dataclasses.dataclass(frozen=True)
class Report:
    """What a chunk reports besides its end state (a pytree; batched under ``vmap``).

    Attributes:
      samples: the samples stacked along a leading axis (None when nothing is sampled).
      finite: ``[]`` bool, positions and velocities finite at the end.
      overflow: ``[]`` bool, a rebuild in the chunk did not fit the list's capacity (its
        results are then invalid: re-allocate and replay, `dpdjax.driver.Driver`).
      rebuilds: ``[]`` int32 neighbor-list rebuilds in the chunk.
      max_move: ``[]`` largest displacement of any bead in any one step of the chunk.
    """

    samples: Any
    finite: jax.Array
    overflow: jax.Array
    rebuilds: jax.Array
    max_move: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class Shell:
    """The static part of a shell: which beads it is and how its energy is assembled.

    Attributes:
      n_vertices: the shell's vertices are beads ``0 .. n_vertices - 1``.
      tree: `dpdjax.geometry.SpanningTree` that unwraps it (`dpdjax.geometry.unwrap`).
      model: `dpdjax.membrane.MembraneModel` (which energy terms are on).
      axis: ``[3]`` axis of the diameters when the reference has no tip vertices.
    """

    n_vertices: int
    tree: Any
    model: mb.MembraneModel
    axis: np.ndarray


def cast_params(tree, dtype):
    """Every floating leaf of ``tree`` cast to ``dtype`` (integer leaves kept)."""
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree_util.tree_map(cast, tree)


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


ExtraForce = Callable[[Params, jax.Array, jax.Array, jax.Array, Any], jax.Array]


class Simulator:
    """The static description of a system and its pure functions.

    Args:
      dpd: the `DPDParameters` of the system: its static fields (species names,
        cutoff, kernel powers) and, for ``wall_species``, the zero mutual a and gamma are
        read here; its values are a default only (`Params` carries the run's).
      box: scalar or ``[3]`` box sides (each >= 2 r_c).
      species: ``[N]`` int species ids; None for a one-species fluid.
      shell: `Shell`, or None for a fluid alone.
      lam: ``lambda`` of S82 (static).
      neighbor_settings: `dpdjax.dpd.neighbors.NeighborSettings`.
      noise: ``"gaussian"`` or ``"uniform"`` pair noise.
      sample: one of `SAMPLES`, or a callable ``(params, state) -> pytree``.
      sample_every: steps between samples (a chunk's length must be a multiple of it).
      wall_species: names of species whose mutual pairs carry no DPD force (the shell
        vertices, held together by the membrane energy): the ``"cells"`` builder leaves
        their pairs out of the list. Their mutual a, gamma are then fixed at zero (a
        value in `Params` for them has no effect).
      extra_force: optional ``(params, positions, velocities, step, pairs) -> [N, 3]``
        added to the force (e.g. a wall's body force in an experiment).
      region: ``[N]`` int region of every bead for the coupled virial (1 outside, 0
        inside the shell, -1 not counted); default from the species.
      substeps: n of the multiple-time-step integrator (`step_fn`): the fast forces
        (the shell's own force and every DPD pair with a bead of ``fast_species``)
        integrated at ``dt / n`` inside each step of the remaining (water-water) DPD
        forces; 1 (default) is the single-step S81-S84 scheme.
      fast_species: the species whose beads are in the fast group (they must be the
        first beads, as `dpdjax.system` lays them out: shell, gas); default ``("shell",
        "gas")`` when substeps > 1. Given with substeps = 1, the impulse scheme runs
        with one inner step (equal to S81-S84 up to round-off: a check of the scheme).
      boundary: `dpdjax.obmd.OpenBoundary` for a system open along x (the box's x side
        must be its ``box_x``; single-step integrator only), or None (periodic).
    """

    def __init__(self, dpd: DPDParameters, box, species=None, shell: Shell | None = None,
                 lam: float = integrate.DEFAULT_LAMBDA,
                 neighbor_settings: _neighbors.NeighborSettings = _neighbors.NeighborSettings(),
                 noise: str = "gaussian", sample=None, sample_every: int = 1,
                 wall_species: tuple[str, ...] = (), extra_force: ExtraForce | None = None,
                 region=None, substeps: int = 1,
                 fast_species: tuple[str, ...] | None = None,
                 boundary: obmd.OpenBoundary | None = None):
        self._arguments = dict(
            dpd=dpd, box=box, species=species, shell=shell, lam=lam,
            neighbor_settings=neighbor_settings, noise=noise, sample=sample,
            sample_every=sample_every, wall_species=wall_species, extra_force=extra_force,
            region=region, substeps=substeps, fast_species=fast_species, boundary=boundary)
        self.box = validate_box(box, dpd.cutoff)
        if boundary is not None:
            if abs(float(self.box[0]) - boundary.box_x) > 1e-9 * boundary.box_x:
                raise ValueError(f"box: x side {float(self.box[0]):g} with an open "
                                 f"boundary; allowed: L + gap = {boundary.box_x:g}")
            if neighbor_settings.builder != "cells":
                raise ValueError(f"neighbor_builder: {neighbor_settings.builder!r} with "
                                 "an open boundary; allowed: 'cells'")
        if dpd.n_species > 1 and species is None:
            raise ValueError("species: per-bead species ids are required for "
                             f"{dpd.n_species} species; allowed: an [N] int array")
        if species is not None:
            species = np.asarray(species, dtype=np.int32)
            if species.size and (species.min() < 0 or species.max() >= dpd.n_species):
                raise ValueError(f"species: ids must lie in [0, {dpd.n_species})")
        if noise not in _noise.NOISE_KINDS:
            raise ValueError(f"noise: {noise!r}; allowed: {', '.join(_noise.NOISE_KINDS)}")
        if not (callable(sample) or sample in SAMPLES):
            raise ValueError(f"sample: {sample!r}; allowed: None, 'fluid', 'coupled' or a "
                             "function (params, state) -> pytree")
        if int(sample_every) < 1:
            raise ValueError(f"sample_every: {sample_every}; allowed: >= 1")
        if int(substeps) < 1:
            raise ValueError(f"substeps: {substeps}; allowed: >= 1")
        if int(substeps) > 1 and shell is None:
            raise ValueError(f"substeps: {substeps} without a shell; allowed: 1 (the "
                             "inner steps integrate the shell's own force)")
        if int(substeps) > 1 and float(lam) != integrate.DEFAULT_LAMBDA:
            raise ValueError(f"lam: {lam} with substeps = {substeps}; allowed: "
                             f"{integrate.DEFAULT_LAMBDA} (the impulse scheme evaluates "
                             "the DPD force at the half-kicked velocities, lambda = 1/2)")
        self.substeps = int(substeps)
        self.impulse = self.substeps > 1 or fast_species is not None
        if fast_species is None:
            fast_species = ("shell", "gas")
        self.n_fast = 0
        if self.impulse and species is not None:
            self.n_fast = impulse.fast_group_size(dpd.species, species, fast_species)
        self.species_names = dpd.species
        self.n_species = dpd.n_species
        self.cutoff = dpd.cutoff
        self.species_host = species
        self.species = None if species is None else jnp.asarray(species)
        self.shell = shell
        self.lam = float(lam)
        self.settings = neighbor_settings
        self.noise = noise
        self.sample = sample
        self.sample_every = int(sample_every)
        self.wall_species = tuple(wall_species)
        self.extra_force = extra_force
        self.boundary = boundary
        wall = _wall_mask(dpd, species, self.wall_species)
        self.neighbor_fns = _neighbors.neighbor_list_fns(
            self.box, dpd.cutoff, neighbor_settings, wall,
            None if boundary is None else boundary.length)
        if region is None and species is not None:
            region = np.full(len(species), 1, np.int32)
            for name, value in (("shell", -1), ("gas", 0)):
                if shell is not None and name in dpd.species:
                    region[species == dpd.species.index(name)] = value
        self.region = None if region is None else jnp.asarray(region, jnp.int32)

    def grown(self, extra_slots: int = 0, boundary: obmd.OpenBoundary | None = None
              ) -> "Simulator":
        """This open system with ``extra_slots`` more slots of the inserted species
        (appended after every bead, so that no bead's index, hence no noise, changes)
        and, if given, another `dpdjax.obmd.OpenBoundary` (e.g. more USHER candidates)."""
        if self.boundary is None:
            raise ValueError("grown: the system has no open boundary; allowed: an open "
                             "system")
        args = dict(self._arguments)
        boundary = self.boundary if boundary is None else boundary
        args["boundary"] = boundary
        if args["species"] is not None:
            args["species"] = np.concatenate([np.asarray(args["species"], np.int32),
                                              np.full(extra_slots, boundary.species,
                                                      np.int32)])
        if args["region"] is not None:
            args["region"] = np.concatenate([np.asarray(args["region"], np.int32),
                                             np.ones(extra_slots, np.int32)])
        return Simulator(**args)

    @property
    def n_vertices(self) -> int:
        return 0 if self.shell is None else self.shell.n_vertices

    def masses(self, dpd: DPDParameters, n: int) -> jax.Array:
        """``[n]`` bead masses of ``dpd`` (one-species fluid: all of species 0)."""
        if self.species is None:
            return jnp.broadcast_to(dpd.mass[0], (n,))
        return dpd.mass[self.species]

    # -------------------------------------------------------------- host: allocation
    def allocate(self, positions, extra_capacity: int = 0, capacity=None
                 ) -> _neighbors.PairList:
        """A neighbor list at ``positions`` (host: its capacity is a static shape).

        Args:
          positions: ``[N, 3]`` (wrapped or not).
          extra_capacity: extra slots (per cell, and per bead in the pair list).
          capacity: ``(cell_capacity, pair_capacity)`` to use instead of the measured
            ones (one shape for all replicas of an ensemble; ``"cells"`` builder only).
        """
        positions = jnp.mod(jnp.asarray(positions), jnp.asarray(self.box,
                                                               jnp.asarray(positions).dtype))
        _neighbors.check_capacity(positions, self.box, self.cutoff, self.settings,
                                  extra_capacity)
        return _neighbors.allocate(self.neighbor_fns, positions, extra_capacity,
                                   self.settings.capacity_multiplier, capacity,
                                   split=self.n_fast)

    # -------------------------------------------------------------- pure functions
    def dpd_at(self, params: Params, step) -> DPDParameters:
        """The DPD parameters of the force evaluated at ``step`` (pressure schedule)."""
        if params.pressure is None:
            return params.dpd
        return params.pressure.at_step(params.dpd, step, params.dt)

    def shell_vertices(self, positions: jax.Array) -> jax.Array:
        """``[n_v, 3]`` unwrapped shell vertices of wrapped bead ``positions``."""

        return geometry.unwrap(positions[: self.n_vertices], self.shell.tree,
                            jnp.asarray(self.box, positions.dtype))

    def vertex_force(self, params: Params, vertices: jax.Array, step) -> jax.Array:
        """``[n_v, 3]`` membrane force ``-grad U`` (S9/S14 + S33, autodiff) plus the
        loads at unwrapped ``vertices``."""
        shell = self.shell

        def energy(x):
            return mb.membrane_energy(x, params.reference, params.membrane, shell.model)

        f = -jax.grad(energy)(vertices)
        for load in params.loads:
            f = f + load.forces(vertices, step)
        return f

    def shell_force(self, params: Params, positions: jax.Array, step) -> jax.Array:
        """``[N, 3]`` membrane force ``-grad U`` (S9/S14 + S33, autodiff) plus the loads,
        on the vertex rows; zero on the fluid rows."""
        f = self.vertex_force(params, self.shell_vertices(positions), step)
        rest = jnp.zeros((positions.shape[0] - self.n_vertices, 3), positions.dtype)
        return jnp.concatenate([f, rest])

    def pairs_force(self, params: Params, x, v, species, idx, step, seed, dt, **options
                    ) -> jax.Array:
        """``[rows, 3]`` DPD force (Eqs. 1-3) of the pairs ``idx`` at ``step``, the random
        force scaled for the step ``dt``; ``options`` as in `dpd_forces`."""
        dtype = x.dtype
        return _forces.dpd_forces(x, v, species, idx, self.dpd_at(params, step),
                                  jnp.asarray(self.box, dtype), seed, step,
                                  jnp.asarray(dt, dtype), self.noise, **options)

    def force(self, params: Params, positions, velocities, step, pairs, seed) -> jax.Array:
        """``[N, 3]`` total force at ``step``: DPD pairs (Eqs. 1-3), shell, extra term."""
        f = self.pairs_force(params, positions, velocities, self.species, pairs.idx, step,
                             seed, params.dt)
        if self.shell is not None:
            f = f + self.shell_force(params, positions, step)
        if self.extra_force is not None:
            f = f + self.extra_force(params, positions, velocities, step, pairs)
        return f

    def init_fn(self, params: Params, positions, velocities, pairs, seed=0,
                step=0) -> State:
        """The `State` at ``positions`` (wrapped into the box), with the forces at
        ``step`` (``f(t_0)`` of S81); ``pairs`` from `allocate` at these positions. With
        substeps, the fast part is kept as ``fast_forces`` (keyed as the last inner
        evaluation of a step, substep n - 1)."""
        positions = jnp.mod(positions, jnp.asarray(self.box, positions.dtype))
        seed = jnp.asarray(seed, jnp.uint32)
        if self.boundary is not None:
            step = jnp.asarray(step, jnp.int32)
            if self.impulse:
                md = impulse.init_md(self, params, positions, velocities, pairs, seed, step)
                on = obmd.active(self.boundary, positions)[:, None]
                md = dataclasses.replace(
                    md, forces=obmd.initial_forces(self, params, positions, md.forces, step),
                    fast_forces=jnp.where(on, md.fast_forces, 0.0))
            else:
                md = integrate.MDState(positions, velocities, obmd.initial_forces(
                    self, params, positions, self.force(
                        params, positions, velocities, step, pairs, seed), step),
                    jnp.zeros_like(positions), step, seed)
            return State(md, pairs, obmd.init_state(positions.dtype))
        if self.impulse:
            md = impulse.init_md(self, params, positions, velocities, pairs, seed, step)
            return State(md, pairs)

        def force_fn(x, v, n, nbrs):
            return self.force(params, x, v, n, nbrs, seed)

        md = integrate.init_state(positions, velocities, force_fn, pairs, seed, step)
        return State(md, pairs)

    def step_fn(self, params: Params, state: State, axis_name=None) -> State:
        """One modified velocity-Verlet step S81-S84 (the list refreshed between S81 and
        S83, half-skin rule), or with ``substeps`` > 1 one step of the impulse scheme
        (`dpdjax.impulse`). ``axis_name``: the replica axis when called under
        ``jax.vmap(..., axis_name=...)`` (the list is then rebuilt only on steps where a
        replica needs it, `dpdjax.dpd.neighbors.update`)."""
        if self.boundary is not None:
            return obmd.step(self, params, state, axis_name)
        if self.impulse:
            return State(*impulse.impulse_step(self, params, state.md, state.pairs,
                                               axis_name))
        md = state.md
        dpd = self.dpd_at(params, md.step + 1)
        masses = self.masses(dpd, md.positions.shape[0])

        def force_fn(x, v, n, nbrs):
            return self.force(params, x, v, n, nbrs, md.seed)

        md, pairs = integrate.modified_velocity_verlet_step(
            md, state.pairs, force_fn, masses, params.dt,
            shift_fn=integrate.periodic_shift(self.box), lam=self.lam,
            prepare_fn=lambda x, nbrs: _neighbors.update(nbrs, x, axis_name))
        return State(md, pairs)

    def energy(self, params: Params, state: State) -> jax.Array:
        """Total energy: kinetic + DPD conservative (``a r_c w^2 / 2`` per pair, the
        potential of Eq. 1 with S79) + membrane; conserved without the thermostat (gamma =
        0) and without loads."""
        md = state.md
        dpd = self.dpd_at(params, md.step)
        x = md.positions
        m = self.masses(dpd, x.shape[0]).astype(x.dtype)
        kinetic = 0.5 * jnp.sum(m[:, None] * md.velocities ** 2)
        t = _forces.pair_terms(x, md.velocities, self.species, state.pairs.idx, dpd,
                               jnp.asarray(self.box, x.dtype), md.seed, md.step,
                               params.dt, self.noise)
        r = jnp.where(t.mask, 1.0 / t.inverse_distance, 1.0)
        w = 1.0 - r / self.cutoff
        pair = jnp.sum(jnp.where(t.mask, 0.5 * self.cutoff * t.conservative * w, 0.0))
        if self.shell is None:
            return kinetic + pair
        membrane = mb.membrane_energy(self.shell_vertices(x), params.reference,
                                      params.membrane, self.shell.model)
        return kinetic + pair + membrane

    def sample_fn(self, params: Params, state: State):
        """The chunk's sample of ``state`` (`SAMPLES`), or None."""
        if self.sample is None:
            return None
        if callable(self.sample):
            return self.sample(params, state)
        if self.boundary is not None:
            return obmd.sample(self, params, state)
        if self.sample == "fluid":
            return self.fluid_sample(params, state)
        return self.coupled_sample(params, state)

    def chunk_fn(self, params: Params, state: State, n_steps: int,
                 axis_name=None) -> tuple[State, Report]:
        """``n_steps`` steps under ``lax.scan`` (``n_steps`` static, a multiple of
        ``sample_every`` when sampling); pure: ``jit``, ``vmap`` and ``grad`` apply
        (under ``vmap`` pass its ``axis_name``, see `step_fn`)."""
        every = self.sample_every if self.sample is not None else 1
        if n_steps % every:
            raise ValueError(f"n_steps: {n_steps}; allowed: a multiple of sample_every = "
                             f"{every}")

        def inner(carry, _):
            s, max_move = carry
            new = self.step_fn(params, s, axis_name)
            # the exact move of this step (the unwrapped displacement's increment); NaN
            # propagates through max, so a non-finite step also shows here
            move = _cell_list.max_squared_norm(
                jax.lax.stop_gradient(new.md.displacement - s.md.displacement).T)
            return (new, jnp.maximum(max_move, move)), None

        def outer(carry, _):
            carry, _ = jax.lax.scan(inner, carry, None, length=every)
            return carry, self.sample_fn(params, carry[0])

        zero = jnp.zeros((), state.md.positions.dtype)
        (end, max_move), samples = jax.lax.scan(outer, (state, zero), None,
                                                length=n_steps // every)
        finite = jnp.all(jnp.isfinite(end.md.positions)) & jnp.all(
            jnp.isfinite(end.md.velocities))
        report = Report(samples, finite, end.pairs.did_buffer_overflow,
                        end.pairs.rebuilds - state.pairs.rebuilds, jnp.sqrt(max_move))
        return end, report

    # -------------------------------------------------------------- observables
    def fluid_sample(self, params: Params, state: State) -> dict[str, jax.Array]:
        """`dpdjax.sampling.fluid_sample`: temperature, pressure parts, momentum, MSD."""
        return sampling.fluid_sample(self, params, state)

    def coupled_sample(self, params: Params, state: State) -> dict[str, jax.Array]:
        """`dpdjax.sampling.coupled_sample`: the coupled run's raw observables."""
        return sampling.coupled_sample(self, params, state)


def rollout(sim: Simulator, params: Params, state: State, n_chunks: int,
            chunk_steps: int, checkpoint: bool = True,
            axis_name=None) -> tuple[State, Report]:
    """``n_chunks`` chunks of ``chunk_steps`` steps, for gradients through long runs.

    Each chunk is ``jax.checkpoint``-ed (``checkpoint=True``,
    `dpdjax.checkpointed.checkpointed_scan`): reverse mode keeps the ``n_chunks``
    chunk-start states and recomputes one chunk's steps at a time, so memory grows as
    ``n_chunks + chunk_steps`` states instead of their product.

    Returns:
      ``(end state, reports)``: the chunks' `Report` stacked along a leading axis (the
      samples ``[n_chunks, chunk_steps // sample_every, ...]``). Check
      ``reports.overflow.any()`` and ``reports.finite.all()`` on the host: a rollout
      cannot re-allocate its neighbor list (allocate it with slack, `Simulator.allocate`
      ``extra_capacity``). Under ``vmap`` (an ensemble of gradients) pass its
      ``axis_name``.
    """
    def chunk(s):
        return sim.chunk_fn(params, s, chunk_steps, axis_name)

    return checkpointed_scan(chunk, state, n_chunks, checkpoint)
