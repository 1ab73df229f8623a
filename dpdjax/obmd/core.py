"""Open boundaries along x: open-boundary molecular dynamics (OBMD; SI S4.5, Table S2).

The system is open along x and periodic in y and z. Beads leave through the two x ends
and enter by insertion into two buffers of length ``x_B`` at the ends of the open
region ``[0, L)``; forces on the buffer beads impose the normal pressure ``p_xx`` (with
an optional sinusoidal wave on the left buffer) and the shear stress ``P_yx`` of S4.5
(Delgado-Buscalioni et al., EPJ ST 224, 2331 (2015); the algorithm as in the public
LAMMPS ``fix obmd``, chocolatesoup/OBMD-LAMMPS-extension, written anew here).

Fixed shapes. JAX arrays keep their shapes, so an open system is a fixed number of bead
*slots*: a slot of the inserted species (water) is active while its bead is inside
``[0, L)``, and parked otherwise. The simulation box is ``L + gap`` long in x: the gap
``[L, L + gap)`` (``gap >= 2 r_c``) stays empty of active beads, so that no pair acts
across the periodic x wrap, and parked slots sit in its middle, ``x = L + gap / 2``, at
least ``r_c`` from every active bead, with zero velocity and force. "Active" is thus a
function of the position (``x < L``); the cell list (`dpdjax.dpd.cell_list`,
``open_x``) keeps parked slots out of every pair, and a stale pair of a bead deleted
since the last rebuild is longer than ``r_c`` and carries no force.

One step (`step`), the modified velocity-Verlet S81-S84 around the boundary's work:

1. S81, S82 (drift, predicted velocities);
2. deletion: an active bead that crossed ``x = 0`` or ``x = L`` is parked; its momentum
   ``m v(t + dt/2)`` is added to the load of the buffer it left (LAMMPS: momentum that
   leaves is given back to the buffer);
3. every ``control_every`` steps, buffer mass control and insertion: per buffer
   ``n = -int((N_B - alpha_B N_B^0) K dt / tau_B)`` new beads (Table S2: alpha_B = 0.6,
   tau_B = 10 dt; K = ``control_every``; ``N_B^0 = rho x_B A``), each placed by USHER
   (Delgado-Buscalioni & Coveney, JCP 119, 978 (2003)): from a uniform random point in
   the buffer, steps along the force ``F`` of ``min((U - E_t) / |F|, ds_0)`` until its
   energy ``U`` falls below the target ``E_t``; a failure (too many iterations, a step
   out of the buffer) is counted, the deficit stays for the next control step. New
   beads have zero velocity (as LAMMPS), so they carry no momentum. Insertion randomness
   is keyed on (seed, step, buffer, insertion index): a replay is bit-identical;
4. the neighbor list is refreshed (an inserted bead has moved from its slot's reference
   position, which triggers the rebuild);
5. S83 with the buffer loads added: on each buffer the total force
   ``F_L = A (p_xx + dp sin(2 pi f t + phi)) e_x - A P_yx e_y + P_L / dt`` and
   ``F_R = -A p_xx e_x + A P_yx e_y + P_R / dt`` (``P_L``, ``P_R`` the deleted momenta),
   spread over the buffer's beads as ``F m_i g_i / sum_j m_j g_j`` with
   ``g = sin^2(pi s / (2 g_f))`` rising from 0 at the buffer's inner face to 1 at
   ``s = g_f`` of its length (``s`` the depth into the buffer over ``x_B``; ``g_f`` =
   ``blend`` = 0.25, LAMMPS's default);
6. S84; parked slots get zero velocity and force.

With multiple time stepping (``sim.impulse``, `dpdjax.impulse`) steps 1 and 5-6 are the
impulse scheme's: the slow half kick (loads included), the shell's inner steps and the
drift, then the forces at t + dt with the loads added to the slow force and the closing
kicks. The boundary acts on water beads of the outer step only (a shell may not reach
into a buffer, `dpdjax.config.boundary`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import geometry
from dpdjax._pytree import Replace, dataclass_pytree
from dpdjax.dpd import neighbors as _neighbors

if TYPE_CHECKING:
    from dpdjax.simulate import Params, Simulator, State

__all__ = ["OpenBoundary", "BoundaryParams", "OpenState", "init_state", "active",
           "buffer_weights", "buffer_forces", "buffer_totals", "step", "slot_mask",
           "open_slots", "initial_forces", "with_slots", "with_slots_positions",
           "usher_target_energy", "park_outside", "USHER_STREAM"]

# jax.random stream of the insertions (folded with seed, step, buffer, index): fixed
# forever (changing it changes every open run). ASCII "OBMD".
USHER_STREAM = 0x4F424D44
# |F| below which a USHER move has no direction (LAMMPS: 1e-6); the attempt fails.
_USHER_MIN_FORCE = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class OpenBoundary:
    """The static description of an open boundary along x.

    Attributes:
      length: ``L``, the open region is ``0 <= x < L``.
      buffer: ``x_B``, each buffer's length (Table S2: 7.5 r_c).
      gap: the empty slab ``[L, L + gap)`` of the periodic box (``>= 2 r_c``).
      species: id of the species inserted and deleted (water); beads of other species
        (a shell, its gas) never leave.
      cutoff: ``r_c``.
      blend: ``g_f``, the fraction of the buffer over which its load weight rises.
      control_every: ``K``, steps between mass-control/insertion steps.
      max_inserts: the most beads inserted into one buffer per control step (a larger
        deficit is inserted over the following control steps; counted as ``clipped``).
      candidate_capacity: beads per cell of USHER's neighbour grid (cells of side >=
        r_c over each buffer and r_c beyond it; a fuller cell sets
        `OpenState.candidate_overflow`: grow and replay).
      usher_iterations: the most USHER moves per insertion (LAMMPS: 40).
      bins: x bins of the sampled profiles over ``[0, L)``.
    """

    length: float
    buffer: float
    gap: float
    species: int
    cutoff: float = 1.0
    blend: float = 0.25
    control_every: int = 10
    max_inserts: int = 32
    candidate_capacity: int = 16
    usher_iterations: int = 40
    bins: int = 1

    def __post_init__(self):
        if not self.length > 2 * self.buffer > 0:
            raise ValueError(f"boundary.buffer: {self.buffer}; allowed: 0 < x_B < L / 2 = "
                             f"{self.length / 2:g} (two buffers and a region of interest)")
        if not self.gap >= 2 * self.cutoff:
            raise ValueError(f"boundary.gap: {self.gap}; allowed: >= 2 r_c = "
                             f"{2 * self.cutoff:g}")
        if not 0 < self.blend <= 1:
            raise ValueError(f"boundary.blend: {self.blend}; allowed: 0 < blend <= 1")
        for name in ("control_every", "max_inserts", "candidate_capacity",
                     "usher_iterations", "bins"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"boundary.{name}: {getattr(self, name)}; allowed: >= 1")

    @property
    def box_x(self) -> float:
        """The periodic box's x side, ``L + gap``."""
        return self.length + self.gap

    @property
    def park_x(self) -> float:
        """x of the parked slots (the middle of the gap)."""
        return self.length + 0.5 * self.gap


@dataclass_pytree
@dataclasses.dataclass(frozen=True)
class BoundaryParams(Replace):
    """The boundary's numbers (a pytree: a new value reuses the compiled chunk).

    Attributes:
      p_xx: ``[]`` normal pressure imposed on both buffers.
      p_yx: ``[]`` shear stress ``P_yx`` of S4.5 (``+e_y`` on the right buffer).
      wave_amplitude, wave_frequency, wave_phase: ``[]`` the left buffer's
        ``dp sin(2 pi f t + phi)``.
      alpha: ``[]`` buffer mass control parameter alpha_B (Table S2: 0.6).
      tau: ``[]`` buffer relaxation time tau_B (Table S2: 10 dt).
      n0: ``[]`` N_B^0, the bead count of a buffer at the bulk density.
      usher_energy: ``[]`` USHER's target energy E_t.
      usher_step: ``[]`` USHER's largest move ds_0.
    """

    p_xx: jax.Array
    p_yx: jax.Array
    wave_amplitude: jax.Array
    wave_frequency: jax.Array
    wave_phase: jax.Array
    alpha: jax.Array
    tau: jax.Array
    n0: jax.Array
    usher_energy: jax.Array
    usher_step: jax.Array


@dataclass_pytree
@dataclasses.dataclass(frozen=True)
class OpenState(Replace):
    """The boundary's part of the state (a pytree). Index 0 is the left buffer, 1 the
    right; the counters are cumulative since the start of the run.

    Attributes:
      momentum: ``[2, 3]`` momentum of the beads deleted in the last step, per buffer.
      inserted, deleted, failed: ``[2]`` int32 insertions, deletions, USHER failures.
      clipped: ``[2]`` int32 insertions deferred by ``max_inserts``.
      slot_overflow: ``[]`` bool, an insertion found no free slot (grow and replay).
      candidate_overflow: ``[]`` bool, more beads near a buffer than
        ``candidate_capacity`` in a cell of USHER's grid (grow and replay).
      escaped: ``[]`` bool, a bead of a species that is never deleted left [0, L).
    """

    momentum: jax.Array
    inserted: jax.Array
    deleted: jax.Array
    failed: jax.Array
    clipped: jax.Array
    slot_overflow: jax.Array
    candidate_overflow: jax.Array
    escaped: jax.Array


def init_state(dtype=jnp.float64) -> OpenState:
    """An `OpenState` with zero counters and no deleted momentum."""
    zeros = jnp.zeros(2, jnp.int32)
    false = jnp.zeros((), bool)
    return OpenState(jnp.zeros((2, 3), dtype), zeros, zeros, zeros, zeros, false, false,
                     false)


def usher_target_energy(density: float, a: float, cutoff: float = 1.0) -> float:
    """The mean conservative energy of a bead in an ideal-gas-structured DPD fluid,
    ``E_t = rho int (a r_c / 2)(1 - r / r_c)^2 4 pi r^2 dr = pi a rho r_c^4 / 15``: a
    USHER target a random insertion point reaches in a few moves (the pair correlation
    of DPD water at rho = 3, a = 25 is close to 1 at the soft overlaps that matter)."""
    return math.pi * a * density * cutoff ** 4 / 15.0


def active(boundary: OpenBoundary, positions: jax.Array) -> jax.Array:
    """``[N]`` bool: the beads inside the open region ``0 <= x < L``."""
    return positions[:, 0] < boundary.length


def buffer_weights(boundary: OpenBoundary, positions: jax.Array) -> jax.Array:
    """``[2, N]`` load weights ``g`` of the left and right buffers (0 outside them)."""
    x = positions[:, 0]
    xb = boundary.buffer
    depth = jnp.stack([(xb - x) / xb, (x - (boundary.length - xb)) / xb])   # [2, N]
    inside = (depth > 0) & (x < boundary.length)[None, :]
    ramp = jnp.sin(0.5 * jnp.pi * jnp.clip(depth / boundary.blend, 0.0, 1.0)) ** 2
    return jnp.where(inside, ramp, jnp.zeros((), positions.dtype))


def buffer_totals(bp: BoundaryParams, momentum, area, time, dt):
    """``[2, 3]`` total loads of the left and right buffers (module docstring, 5)."""
    dtype = momentum.dtype
    wave = bp.wave_amplitude * jnp.sin(2.0 * jnp.pi * bp.wave_frequency * time
                                       + bp.wave_phase)
    zero = jnp.zeros((), dtype)
    normal = area * jnp.stack([jnp.stack([bp.p_xx + wave, -bp.p_yx, zero]),
                               jnp.stack([-bp.p_xx, bp.p_yx, zero])]).astype(dtype)
    return normal + momentum / dt


def buffer_forces(boundary: OpenBoundary, bp: BoundaryParams, positions, masses,
                  momentum, area, time, dt) -> jax.Array:
    """``[N, 3]`` the buffer loads spread over the buffer beads (weights ``m g``)."""
    weights = buffer_weights(boundary, positions) * masses[None, :]            # [2, N]
    norm = jnp.sum(weights, axis=1)
    share = weights / jnp.where(norm > 0, norm, 1.0)[:, None]
    totals = buffer_totals(bp, momentum, area, time, dt)                        # [2, 3]
    return jnp.einsum("bn,bk->nk", share, totals)


# ---------------------------------------------------------------------- insertion
def _usher_energy_force(r, candidates, a, cutoff, box):
    """USHER's ``(U, F)`` of a trial bead at ``r`` against ``candidates`` (``[C, 3]``,
    padding far away) with pair amplitudes ``a`` (``[C]``): the conservative part of
    Eq. 1, ``U = sum a r_c (1 - r/r_c)^2 / 2`` and ``F = -grad U``."""
    d = geometry.minimum_image(r[None, :] - candidates, box)
    r2 = jnp.sum(d * d, axis=1)
    near = (r2 < cutoff * cutoff) & (r2 > 1e-24)
    dist = jnp.sqrt(jnp.where(near, r2, 1.0))
    w = jnp.where(near, 1.0 - dist / cutoff, 0.0)
    energy = jnp.sum(0.5 * a * cutoff * w * w)
    force = jnp.sum((a * w / dist)[:, None] * d, axis=0)
    return energy, force


class _UsherGrid:
    """Static cells of side >= r_c over each buffer and r_c beyond it (x), the whole
    periodic y, z: USHER's energy of a trial point sums over the 27 cells around it
    (and the beads inserted before it in the same step) instead of every bead near the
    buffers."""

    def __init__(self, boundary: OpenBoundary, box):
        rc = boundary.cutoff
        span = boundary.buffer + rc
        self.shape = (max(1, int(span // rc)), max(1, int(box[1] // rc)),
                      max(1, int(box[2] // rc)))
        self.size = (span / self.shape[0], float(box[1]) / self.shape[1],
                     float(box[2]) / self.shape[2])
        self.origin = (0.0, boundary.length - span)         # x of each side's grid
        self.cells = int(np.prod(self.shape))
        self.capacity = int(boundary.candidate_capacity)

    def index(self, r, side):
        """``(cx, cy, cz)`` int32 of points ``r`` (``[..., 3]``) in grid ``side``."""
        nx, ny, nz = self.shape
        x0 = jnp.where(side == 0, self.origin[0], self.origin[1])
        cx = jnp.floor((r[..., 0] - x0) / self.size[0]).astype(jnp.int32)
        cy = jnp.floor(r[..., 1] / self.size[1]).astype(jnp.int32) % ny
        cz = jnp.floor(r[..., 2] / self.size[2]).astype(jnp.int32) % nz
        return cx, cy, cz

    def flat(self, side, cx, cy, cz):
        """Row of the table (the empty row ``2 cells`` outside the x range)."""
        nx, ny, nz = self.shape
        inside = (cx >= 0) & (cx < nx)
        row = side * self.cells + (cx * ny + cy % ny) * nz + cz % nz
        return jnp.where(inside, row, 2 * self.cells)

    def table(self, x, near_side, a_of_bead, far):
        """``(positions [rows, C, 3], a [rows, C], overflow)`` of the candidates."""
        n = x.shape[0]
        rows = 2 * self.cells + 1
        side = jnp.where(near_side >= 0, near_side, 0)
        row = jnp.where(near_side >= 0, self.flat(side, *self.index(x, side)), rows - 1)
        order = jnp.argsort(row, stable=True).astype(jnp.int32)
        sorted_row = row[order]
        starts = jnp.searchsorted(sorted_row, jnp.arange(rows, dtype=row.dtype))
        occupancy = jnp.diff(jnp.concatenate([starts, jnp.asarray([n], starts.dtype)]))
        slot = jnp.arange(self.capacity)
        filled = slot[None, :] < occupancy[:, None]
        filled = filled.at[rows - 1].set(False)
        member = order[jnp.minimum(starts[:, None] + slot[None, :], n - 1)]
        positions = jnp.where(filled[..., None], x[member], far)
        a = jnp.where(filled, a_of_bead[member], 0.0)
        overflow = jnp.max(occupancy[: rows - 1]) > self.capacity
        return positions, a, overflow

    def neighbours(self, r, side):
        """``[27]`` table rows around point ``r`` of grid ``side``."""
        cx, cy, cz = self.index(r, side)
        cx = jnp.clip(cx, 0, self.shape[0] - 1)
        offsets = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1)
                            for k in (-1, 0, 1)])
        return self.flat(side, cx + offsets[:, 0], cy + offsets[:, 1], cz + offsets[:, 2])


def _usher(boundary, bp, start, lo, gather, box, wanted):
    """USHER from ``start`` inside the buffer ``[lo, lo + x_B)``: ``(position, ok)``;
    no move at all unless ``wanted``. ``gather(r) -> (positions, a)`` gives the
    neighbours whose energy is summed at ``r``."""
    dtype = start.dtype
    cutoff = boundary.cutoff
    hi = lo + boundary.buffer

    def cond(carry):
        _, it, done, _ = carry
        return (~done) & (it < boundary.usher_iterations)

    def body(carry):
        r, it, _, _ = carry
        near, near_a = gather(r)
        energy, force = _usher_energy_force(r, near, near_a, cutoff, box)
        accept = energy < bp.usher_energy
        norm = jnp.sqrt(jnp.sum(force * force))
        stuck = norm < _USHER_MIN_FORCE
        ds = jnp.minimum((energy - bp.usher_energy) / jnp.where(stuck, 1.0, norm),
                         bp.usher_step)
        moved = r + force / jnp.where(stuck, 1.0, norm) * ds
        moved = moved.at[1:].set(jnp.mod(moved[1:], box[1:]))
        left = (moved[0] < lo) | (moved[0] >= hi)
        done = accept | stuck | left
        return jnp.where(done, r, moved), it + 1, done, accept

    r, _, _, ok = jax.lax.while_loop(cond, body, (start, jnp.zeros((), jnp.int32),
                                                  ~wanted, jnp.zeros((), bool)))
    return r.astype(dtype), ok


def _insert(boundary: OpenBoundary, bp: BoundaryParams, a_row, slots, species, x, seed,
            step, box, dt, ostate: OpenState, box_host):
    """Mass control and USHER insertions into both buffers: ``(x, ostate)``;
    ``box_host`` the static box (USHER's grid)."""
    n = x.shape[0]
    dtype = x.dtype
    L, xb, rc = boundary.length, boundary.buffer, boundary.cutoff
    m_max = boundary.max_inserts
    is_active = active(boundary, x)
    fluid = is_active & slots
    counts = jnp.stack([jnp.sum(fluid & (x[:, 0] < xb)),
                        jnp.sum(fluid & (x[:, 0] >= L - xb))]).astype(dtype)
    excess = (counts - bp.alpha * bp.n0) * (boundary.control_every * dt / bp.tau)
    wanted = jnp.maximum(-jnp.trunc(excess), 0.0).astype(jnp.int32)            # [2]
    todo = jnp.minimum(wanted, m_max)

    # the beads whose energy USHER sums: active ones within r_c of a buffer, in the
    # cells of _UsherGrid; the step's new beads in a short list of their own
    grid = _UsherGrid(boundary, box_host)
    near_side = jnp.where(is_active & (x[:, 0] < xb + rc), 0,
                          jnp.where(is_active & (x[:, 0] >= L - xb - rc), 1, -1))
    far = jnp.asarray([boundary.park_x, 0.0, 0.0], dtype)
    cells_x, cells_a, candidate_overflow = grid.table(
        x, near_side, a_row[species].astype(dtype), far)
    new_x = jnp.broadcast_to(far, (2 * m_max, 3))
    new_a = jnp.full(2 * m_max, a_row[boundary.species], dtype)

    free = slots & ~is_active
    (free_ids,) = jnp.nonzero(free, size=2 * m_max, fill_value=n)
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(USHER_STREAM),
                                                seed.astype(jnp.uint32)),
                             step.astype(jnp.uint32))

    def one(k, carry):
        x, new_x, used, inserted, failed, overflow = carry
        side = k // m_max
        index = k % m_max
        want = index < todo[side]
        slot = free_ids[jnp.minimum(used, 2 * m_max - 1)]
        lo = jnp.where(side == 0, 0.0, L - xb).astype(dtype)
        u = jax.random.uniform(jax.random.fold_in(key, k), (3,), dtype)
        start = jnp.stack([lo + xb * u[0], box[1] * u[1], box[2] * u[2]])
        def gather(r):
            rows = grid.neighbours(r, side)
            return (jnp.concatenate([cells_x[rows].reshape(-1, 3), new_x]),
                    jnp.concatenate([cells_a[rows].reshape(-1), new_a]))

        r, ok = _usher(boundary, bp, start, lo, gather, box, want)
        has_slot = slot < n
        place = want & ok & has_slot
        row = jnp.minimum(slot, n - 1)
        x = x.at[row].set(jnp.where(place, r, x[row]))
        new_x = new_x.at[k].set(jnp.where(place, r, new_x[k]))
        add = jnp.zeros(2, jnp.int32).at[side].set(1)
        inserted = inserted + jnp.where(place, add, 0)
        failed = failed + jnp.where(want & ~ok, add, 0)
        overflow = overflow | (want & ok & ~has_slot)
        used = used + place.astype(jnp.int32)
        return x, new_x, used, inserted, failed, overflow

    zero2 = jnp.zeros(2, jnp.int32)
    x_new, _, _, inserted, failed, overflow = jax.lax.fori_loop(
        0, 2 * m_max, one, (x, new_x, jnp.zeros((), jnp.int32), zero2, zero2,
                            jnp.zeros((), bool)))
    ostate = ostate.replace(inserted=ostate.inserted + inserted,
                            failed=ostate.failed + failed,
                            clipped=ostate.clipped + (wanted - todo),
                            slot_overflow=ostate.slot_overflow | overflow,
                            candidate_overflow=ostate.candidate_overflow | candidate_overflow)
    return x_new, ostate


def with_slots_positions(positions, extra: int, boundary: OpenBoundary):
    """``positions`` with ``extra`` parked rows appended."""
    positions = jnp.asarray(positions)
    park = jnp.zeros((extra, 3), positions.dtype).at[:, 0].set(boundary.park_x)
    return jnp.concatenate([positions, park])


def with_slots(state: State, extra: int, boundary: OpenBoundary) -> State:
    """``state`` with ``extra`` parked slots appended (at rest, no force; the neighbor
    list is the caller's to re-allocate) and its overflow flags cleared."""
    md = state.md
    zeros = jnp.zeros((extra, 3), md.positions.dtype)
    md = dataclasses.replace(
        md, positions=with_slots_positions(md.positions, extra, boundary),
        velocities=jnp.concatenate([md.velocities, zeros]),
        forces=jnp.concatenate([md.forces, zeros]),
        displacement=jnp.concatenate([md.displacement, zeros]),
        fast_forces=(None if md.fast_forces is None
                     else jnp.concatenate([md.fast_forces, zeros])))
    false = jnp.zeros((), bool)
    return dataclasses.replace(state, md=md, open=state.open.replace(
        slot_overflow=false, candidate_overflow=false))


# ---------------------------------------------------------------------- the step
def slot_mask(boundary: OpenBoundary, species, n: int) -> np.ndarray:
    """``[n]`` bool host mask of the beads that may be deleted and inserted."""
    if species is None:
        return np.ones(n, bool)
    return np.asarray(species) == boundary.species


def open_slots(sim: Simulator, n: int) -> jax.Array:
    """``[n]`` bool mask of the slots of the inserted species."""
    return jnp.asarray(slot_mask(sim.boundary, sim.species_host, n))


def park_outside(boundary: OpenBoundary, positions, velocities, species=None):
    """Host ``(positions, velocities)`` with every bead of the inserted species outside
    ``[0, L)`` parked (``x = park_x``, at rest): e.g. after a periodic relaxation that
    let beads drift into the gap."""
    x = np.array(positions, copy=True)
    v = np.array(velocities, copy=True)
    out = slot_mask(boundary, species, len(x)) & ~((x[:, 0] >= 0) & (x[:, 0] < boundary.length))
    x[out, 0] = boundary.park_x
    v[out] = 0.0
    return x, v


def initial_forces(sim: Simulator, params: Params, positions, forces, step) -> jax.Array:
    """``f(t_0)`` at ``step``: ``forces`` (pairs, shell) plus the buffer loads, zero on
    parked slots."""
    boundary = sim.boundary
    dtype = positions.dtype
    dt = jnp.asarray(params.dt, dtype)
    masses = sim.masses(sim.dpd_at(params, step), positions.shape[0]).astype(dtype)
    box = jnp.asarray(sim.box, dtype)
    load = buffer_forces(boundary, params.boundary, positions, masses,
                         jnp.zeros((2, 3), dtype), box[1] * box[2], step * dt, dt)
    return jnp.where(active(boundary, positions)[:, None], forces + load, 0.0)


def step(sim: Simulator, params: Params, state: State, axis_name=None) -> State:
    """One step of an open system (module docstring): S81-S84, or with ``sim.impulse``
    the impulse scheme of `dpdjax.impulse` around the same deletion, insertion and loads
    (the loads are part of the slow force)."""
    from dpdjax import impulse
    from dpdjax.integrate import MDState
    from dpdjax.simulate import State

    boundary = sim.boundary
    bp = params.boundary
    md, ostate = state.md, state.open
    x0, v0 = md.positions, md.velocities
    n, dtype = x0.shape[0], x0.dtype
    dt = jnp.asarray(params.dt, dtype)
    box = jnp.asarray(sim.box, dtype)
    step_new = md.step + 1
    dpd = sim.dpd_at(params, step_new)
    masses = sim.masses(dpd, n).astype(dtype)
    inv_mass = (1.0 / masses)[:, None]
    slots = open_slots(sim, n)
    was = active(boundary, x0)

    if sim.impulse:
        # slow half kick, inner steps of the shell's rows, drift; v is v(t + dt/2) off
        # the shell's rows (with one substep it is S81's transport velocity)
        x, predicted, displacement = impulse.drift(sim, params, md, state.pairs)
        momentum = masses[:, None] * predicted
    else:
        acceleration = md.forces * inv_mass
        delta = dt * v0 + (0.5 * dt * dt) * acceleration                          # S81
        x = jnp.mod(x0 + delta, box)
        predicted = v0 + (jnp.asarray(sim.lam, dtype) * dt) * acceleration          # S82
        momentum = masses[:, None] * (v0 + (0.5 * dt) * acceleration)
        displacement = md.displacement + delta

    # deletion: a bead past x = L (right) or wrapped from x < 0 (left, beyond park_x)
    out = was & ~active(boundary, x)
    gone = out & slots
    left = x[:, 0] >= boundary.park_x
    zero = jnp.zeros((), dtype)
    lost = jnp.stack([jnp.sum(jnp.where((gone & left)[:, None], momentum, zero), axis=0),
                      jnp.sum(jnp.where((gone & ~left)[:, None], momentum, zero), axis=0)])
    deleted = jnp.stack([jnp.sum(gone & left), jnp.sum(gone & ~left)]).astype(jnp.int32)
    parked = jnp.concatenate([jnp.full((n, 1), boundary.park_x, dtype), x[:, 1:]], axis=1)
    x = jnp.where(gone[:, None], parked, x)
    ostate = ostate.replace(momentum=lost, deleted=ostate.deleted + deleted,
                            escaped=ostate.escaped | jnp.any(out & ~slots))

    kept = active(boundary, x)          # the beads of the step (not deleted, not new)

    # mass control and insertion on control steps (a slot freed by a deletion in this
    # step may be filled again: the new bead is a new bead)
    a_row = dpd.conservative[boundary.species].astype(dtype)
    species = (jnp.zeros(n, jnp.int32) if sim.species is None else sim.species)

    def insert(args):
        x, ostate = args
        x, ostate = _insert(boundary, bp, a_row, slots, species, x, md.seed, step_new,
                               box, dt, ostate, np.asarray(sim.box, float))
        return x, ostate

    x, ostate = jax.lax.cond(step_new % boundary.control_every == 0, insert,
                             lambda args: args, (x, ostate))
    now = active(boundary, x)
    predicted = jnp.where(kept[:, None], predicted, zero)      # new beads enter at rest
    displacement = jnp.where(kept[:, None], displacement, md.displacement)

    pairs = _neighbors.update(state.pairs, x, axis_name)
    load = buffer_forces(boundary, bp, x, masses, lost, box[1] * box[2], step_new * dt, dt)
    if sim.impulse:
        md = impulse.close(sim, params, md, x, predicted, displacement, pairs,
                           extra_slow=load)
        keep = now[:, None]
        md = dataclasses.replace(md, velocities=jnp.where(keep, md.velocities, zero),
                                 forces=jnp.where(keep, md.forces, zero),
                                 fast_forces=jnp.where(keep, md.fast_forces, zero))
        return State(md, pairs, ostate)
    v_old = jnp.where(kept[:, None], v0, zero)
    f_old = jnp.where(kept[:, None], md.forces, zero)
    forces = sim.force(params, x, predicted, step_new, pairs, md.seed) + load        # S83
    forces = jnp.where(now[:, None], forces, zero)
    velocities = v_old + (0.5 * dt) * (f_old + forces) * inv_mass                    # S84
    velocities = jnp.where(now[:, None], velocities, zero)
    md = MDState(x, velocities, forces, displacement, step_new, md.seed)
    return State(md, pairs, ostate)
