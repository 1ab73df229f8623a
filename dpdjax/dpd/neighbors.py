"""Cell-list neighbor lists for the DPD pair forces (jax-md ``partition`` interface).

The list is a jax-md ``partition.NeighborList`` in ``OrderedSparse`` format: a ``[2, P]``
array holding each pair ``i < j`` once, padded with index ``N``. It lists every pair
closer than ``r_c + skin`` at the positions where it was last built (its
``reference_position``); it is rebuilt inside the jit-compiled step, at a fixed
capacity, as soon as any bead has moved more than ``skin / 2`` since then (the half-skin
criterion: two beads that approach each other then close at most ``skin``, so no pair
within ``r_c`` is missing). A rebuild that does not fit the capacity sets
``did_buffer_overflow``; the driver (`dpdjax.driver`) then re-allocates and replays.

Two builders sit behind the same interface (``NeighborSettings.builder``):

* ``"cells"`` (default): `dpdjax.dpd.cell_list`, a sort-based cell list that never
  materialises the candidates (~30x faster rebuilds than jax-md's at N = 24,000) and
  keeps wall beads (the shell vertices, whose mutual DPD pairs are zero) out of the
  candidates;
* ``"jax-md"``: jax-md's own ``partition.neighbor_list``.

Re-allocation keeps the trajectory bit for bit: `reallocate` rebuilds the list from its
``reference_position`` (not from the current positions), so the new list holds the same
pairs, and the rebuild schedule is unchanged. The ``"cells"`` builder's order is a
function of the reference positions alone. jax-md's slot order, however, depends on the
cell capacity (a bead's cell slot is its global sort rank modulo the capacity), and a
floating-point sum depends on its order; so every list jax-md builds is put in the
canonical order (lexicographic in ``(i, j)``, padding last) by `canonical_order` (a
two-key sort of the whole list, ~70 ms at N = 24,000), only on steps where jax-md
actually rebuilt it.

Settings and their measured effect are in `experiments/bench_dpd.py` (see README).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition, space

from dpdjax.dpd import cell_list as _cell_list

__all__ = [
    "BUILDERS",
    "DEFAULT_SKIN",
    "DEFAULT_CAPACITY_MULTIPLIER",
    "MAX_CANDIDATE_BYTES",
    "NeighborSettings",
    "neighbor_list_fns",
    "check_capacity",
    "allocate",
    "capacity_of",
    "reallocate",
    "update",
    "canonical_order",
    "dense_to_pairs",
    "split_pairs",
    "FastPairs",
    "PairList",
]

# Skin r_s: the list holds pairs up to r_c + r_s. Measured at N = 24,000, rho = 3,
# dt = 0.01, float32 (experiments/bench_dpd.py --tune, shared 2-core CPU): particle-steps/s
# 2.9e4 (no skin, rebuild every step), 8.7e4 (0.15), 1.27e5 (0.3), 9.2e4 (0.5),
# 5.6e4 (0.8): 0.3 balances rebuild frequency (0.30 per step) against list length.
DEFAULT_SKIN = 0.3
# jax-md's default slack over the allocation-time occupancy of the cells and of the pair
# list; the fluid's density fluctuations rarely exceed it (re-allocations are counted).
# 1.1 and 1.5 measured no better (within the noise of a shared CPU).
DEFAULT_CAPACITY_MULTIPLIER = 1.25
# The "cells" builder's slack over the pair count at allocation. Every slot of the pair
# list costs a gather, the pair arithmetic and two scatter updates in each force
# evaluation, padding included, so jax-md's 1.25 spends a fifth of the force on padding
# (force 6.5 -> 5.7 ms at N = 24,000, float32). The pair count is extensive: in water
# (rho = 3, a = 25) its relative standard deviation over 1,000 steps at dt = 0.01 is
# 0.19 % at N = 3,000 and 0.09 % at 24,000, largest excursion 0.4 %, and it falls by 4 %
# from a uniform random start as the fluid equilibrates; so 1.05 is > 25 sigma. A run
# whose pair count grows (compression, a collapsing bubble) overflows, re-allocates
# (a compile for the new shape) and replays the chunk, as before.
DEFAULT_PAIR_CAPACITY_MULTIPLIER = 1.05
# The cell-list rebuild materialises N x 27 x cell_capacity candidate pairs (ids, gathered
# positions, distances). Refuse configurations whose buffer would exceed this, instead of
# failing deep inside XLA; raise it in NeighborSettings on a machine with more memory.
MAX_CANDIDATE_BYTES = 16 * 2**30
# jax-md indexes the flat candidate buffer with int32.
_MAX_INT32 = 2**31 - 1
# 3^3 neighbouring cells searched per bead.
_CELLS_SEARCHED = 27


@dataclasses.dataclass(frozen=True)
class NeighborSettings:
    """Static neighbor-list settings.

    Attributes:
      skin: ``r_s``; 0 means "rebuild every step" with the bare cutoff.
      capacity_multiplier: slack over the measured occupancy at allocation (the cells
        of both builders; jax-md's pair list).
      pair_capacity_multiplier: the ``"cells"`` builder's slack over the pair count.
      max_candidate_bytes: memory limit of the rebuild's candidate buffer.
      format: the jax-md format the cell-list search runs in: ``"ordered_sparse"``
        (jax-md prunes straight to the ``i < j`` pair list) or ``"dense"`` (jax-md
        prunes per bead, ``[N, max_neighbors]``, and `dense_to_pairs` compacts that to
        the same ordered pair list). The forces always see the ordered ``[2, P]`` list.
    """

    skin: float = DEFAULT_SKIN
    capacity_multiplier: float = DEFAULT_CAPACITY_MULTIPLIER
    pair_capacity_multiplier: float = DEFAULT_PAIR_CAPACITY_MULTIPLIER
    max_candidate_bytes: int = MAX_CANDIDATE_BYTES
    format: str = "ordered_sparse"
    builder: str = "cells"

    def __post_init__(self):
        if not (np.isfinite(self.skin) and self.skin >= 0):
            raise ValueError(f"skin: {self.skin}; allowed: skin >= 0")
        for name in ("capacity_multiplier", "pair_capacity_multiplier"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 1):
                raise ValueError(f"{name}: {value}; allowed: >= 1")
        if self.format not in _FORMATS:
            raise ValueError(f"format: {self.format!r}; allowed: {', '.join(_FORMATS)}")
        if self.builder not in BUILDERS:
            raise ValueError(f"neighbor_builder: {self.builder!r}; allowed: "
                             f"{', '.join(BUILDERS)}")
        if self.builder == "cells" and self.format != "ordered_sparse":
            raise ValueError(f"format: {self.format!r} with neighbor_builder 'cells'; "
                             "allowed: 'ordered_sparse'")


# neighbor-list builders behind jax-md's NeighborListFns interface
BUILDERS = ("cells", "jax-md")

_FORMATS = {
    "ordered_sparse": partition.NeighborListFormat.OrderedSparse,
    "dense": partition.NeighborListFormat.Dense,
}


def neighbor_list_fns(box: np.ndarray, cutoff: float, settings: NeighborSettings,
                      wall=None, open_x: float | None = None):
    """jax-md ``NeighborListFns`` (cell list, half-skin rebuild) of ``settings.builder``.

    Args:
      box: ``[3]`` periodic box sides.
      cutoff: ``r_c``.
      settings: `NeighborSettings`.
      wall: optional ``[N]`` bool mask of beads never paired with each other (the
        ``"cells"`` builder leaves their pairs out; jax-md's lists them, and their
        forces are zero when their DPD parameters are).
      open_x: parked slots of an open system sit at ``x >= open_x`` (`dpdjax.obmd`;
        ``"cells"`` builder only).
    """
    box = np.asarray(box, dtype=float)
    if settings.builder == "cells":
        return _cell_list.neighbor_list_fns(box, cutoff, settings.skin,
                                            settings.capacity_multiplier, wall,
                                            settings.pair_capacity_multiplier, open_x)
    if open_x is not None:
        raise ValueError(f"neighbor_builder: {settings.builder!r} with an open boundary; "
                         "allowed: 'cells'")
    displacement, _ = space.periodic(box)
    return partition.neighbor_list(
        displacement,
        box,
        r_cutoff=cutoff,
        dr_threshold=settings.skin,
        capacity_multiplier=settings.capacity_multiplier,
        format=_FORMATS[settings.format],
    )


def _cells_per_side(box: np.ndarray, cell: float) -> np.ndarray:
    return np.floor(box / cell).astype(int)


def check_capacity(positions, box, cutoff: float, settings: NeighborSettings,
                   extra_capacity: int = 0) -> int:
    """Estimate the rebuild's candidate buffer on the host; refuse one that cannot fit.

    Mirrors jax-md's sizing: cells of side ``>= r_c + skin`` (at least 3 per side, else
    jax-md falls back to all ``N^2`` candidates), capacity ``= max occupancy x
    capacity_multiplier + extra_capacity``, and ``N x 27 x capacity`` candidates.

    Returns:
      The estimated number of candidate pairs.

    Raises:
      ValueError: "density: ..." when the buffer exceeds int32 indexing or the memory limit.
    """
    positions = np.asarray(positions)
    n = positions.shape[0]
    box = np.asarray(box, dtype=float)
    if settings.builder == "cells":
        return _check_pair_capacity(n, box, cutoff, settings, positions.dtype.itemsize,
                                    extra_capacity)
    cell = cutoff + settings.skin
    per_side = _cells_per_side(box, cell)
    if np.all(per_side >= 3):
        size = box / per_side
        index = np.floor(np.mod(positions, box) / size).astype(np.int64) % per_side
        flat = (index[:, 0] * per_side[1] + index[:, 1]) * per_side[2] + index[:, 2]
        occupancy = int(np.bincount(flat, minlength=int(np.prod(per_side))).max())
        capacity = int(occupancy * settings.capacity_multiplier) + extra_capacity
        candidates = n * _CELLS_SEARCHED * capacity
    else:
        capacity = n
        candidates = n * n
    itemsize = positions.dtype.itemsize
    # per candidate: int32 id, gathered position and broadcast own position (2 x 3
    # floats), squared distance, and the int32 cumsum/index/output arrays of the prune.
    candidate_bytes = candidates * (4 + 7 * itemsize + 12)
    volume = float(np.prod(box))
    if candidates > _MAX_INT32 or candidate_bytes > settings.max_candidate_bytes:
        raise ValueError(
            f"density: {n / volume:.3g} beads per r_c^3 ({n} beads, up to {capacity} per "
            f"cell of side {cell:.3g}) needs {candidates:.3g} neighbor candidates "
            f"({candidate_bytes / 2**30:.3g} GiB); allowed: at most "
            f"{min(_MAX_INT32, settings.max_candidate_bytes // (4 + 7 * itemsize + 12)):.3g}"
        )
    return candidates


# bytes per pair slot of a force evaluation with the "cells" builder: the [2, P] int32
# list, the gathered [6, P] differences, the per-pair scalars (~8 of them) and the noise
_BYTES_PER_PAIR_INTS = 8
_FLOATS_PER_PAIR = 16


# A re-allocation may grow the list to this many times the pairs expected at the mean
# density, 0.5 N rho (4/3) pi (r_c + skin)^3, and no further. DPD beads are soft, but a
# liquid's local density never approaches this many times its mean; a list that needs
# more belongs to a collapsed or exploded state, which a re-allocation would only chase
# (issue 15: memory grew for minutes while the run re-allocated).
MAX_PAIRS_PER_MEAN = 8.0


def _check_pair_capacity(n, box, cutoff, settings, itemsize, extra_capacity=0) -> int:
    """The ``"cells"`` builder needs no candidate buffer; its ``[2, P]`` list and the
    per-pair arrays of a force evaluation must fit int32 indexing and the memory limit,
    and a re-allocation (``extra_capacity`` slots per bead) the physical ceiling
    `MAX_PAIRS_PER_MEAN`."""
    volume = float(np.prod(box))
    shell = 4.0 / 3.0 * np.pi * (cutoff + settings.skin) ** 3
    mean_pairs = 0.5 * n * (n / volume) * shell
    grown = mean_pairs * settings.pair_capacity_multiplier + n * extra_capacity
    if extra_capacity and grown > MAX_PAIRS_PER_MEAN * mean_pairs:
        raise ValueError(
            f"neighbor list: re-allocation to {extra_capacity} extra pair slots per bead "
            f"(~{grown:.3g} pairs) exceeds {MAX_PAIRS_PER_MEAN:g}x the {mean_pairs:.3g} pairs of "
            f"{n} beads at the mean density {n / volume:.3g} per r_c^3; allowed: at most "
            f"{int((MAX_PAIRS_PER_MEAN - settings.pair_capacity_multiplier) * mean_pairs / n)}"
            " extra slots per bead (the state has collapsed or blown up: reduce dt)")
    pairs = int(mean_pairs * settings.capacity_multiplier)
    pair_bytes = pairs * (_BYTES_PER_PAIR_INTS + _FLOATS_PER_PAIR * itemsize)
    if pairs > _MAX_INT32 or pair_bytes > settings.max_candidate_bytes:
        allowed = min(_MAX_INT32, settings.max_candidate_bytes // (
            _BYTES_PER_PAIR_INTS + _FLOATS_PER_PAIR * itemsize))
        raise ValueError(
            f"density: {n / volume:.3g} beads per r_c^3 ({n} beads) needs ~{pairs:.3g} "
            f"neighbor pairs within r_c + skin = {cutoff + settings.skin:.3g} "
            f"({pair_bytes / 2**30:.3g} GiB); allowed: at most {allowed:.3g} pairs")
    return pairs


def canonical_order(idx: jax.Array) -> jax.Array:
    """``[2, P]`` pair list sorted lexicographically by ``(idx[0], idx[1])``.

    Padding slots (``N, N``) sort last. The order then depends only on the set of pairs.
    """
    first, second = jax.lax.sort((idx[0], idx[1]), num_keys=2)
    return jnp.stack([first, second])


@dataclasses.dataclass(frozen=True)
class PairList:
    """The ordered pair list the forces use, with the jax-md list it comes from.

    Attributes:
      neighbors: the jax-md ``NeighborList`` (format of ``NeighborSettings.format``).
      pair_overflow: ``[]`` bool, set when a dense list held more pairs than ``P``.
      rebuilds: ``[]`` int32, rebuilds by `update` since the list was allocated.
      canonical: ``[2, P]`` pairs of ``neighbors`` put in canonical order (jax-md's
        builder), or None when ``neighbors.idx`` is already the pair list (``"cells"``:
        then the scan carry holds the pairs once, not twice, measured 0.26 ms per step
        of array copies at N = 24,000).
      fast: `FastPairs` of the pairs with a bead below ``split`` (e.g. the shell and
        gas of a multiple-time-step run), refreshed on every rebuild; None when
        ``split`` is 0.
      split: (static) the bead count that defines ``fast``; 0 for none.
      idx: (property) ``[2, P]`` int32 pairs ``i < j`` within ``r_c + skin`` at the
        reference positions, padded with ``N``.
    """

    neighbors: partition.NeighborList
    pair_overflow: jax.Array
    rebuilds: jax.Array
    canonical: jax.Array | None = None
    fast: "FastPairs | None" = None
    split: int = 0

    @property
    def idx(self) -> jax.Array:
        return self.neighbors.idx if self.canonical is None else self.canonical

    @property
    def reference_position(self) -> jax.Array:
        return self.neighbors.reference_position

    @property
    def did_buffer_overflow(self) -> jax.Array:
        return self.neighbors.did_buffer_overflow | self.pair_overflow

    @property
    def cell_list_capacity(self):
        return self.neighbors.cell_list_capacity


jax.tree_util.register_dataclass(
    PairList, data_fields=["neighbors", "pair_overflow", "rebuilds", "canonical", "fast"],
    meta_fields=["split"])


@dataclasses.dataclass(frozen=True)
class FastPairs:
    """The pairs of a list with a bead ``i < split``, and the beads they touch.

    Attributes:
      pairs: ``[2, P_f]`` those pairs in list order (global ids, ``i < j``), padded with
        ``N``.
      active: ``[M]`` the beads they touch: ``0 .. split - 1``, then the other partners in
        increasing order, padded with ``N`` (``M = split + partner capacity``).
      local: ``[2, P_f]`` ``pairs`` as positions in ``active``, padded with ``M``: the
        inner loop of a multiple-time-step step runs on the ``M`` active rows only.
    """

    pairs: jax.Array
    active: jax.Array
    local: jax.Array


jax.tree_util.register_dataclass(FastPairs, data_fields=["pairs", "active", "local"],
                                 meta_fields=[])


def split_pairs(idx: jax.Array, n: int, split: int, capacity: int,
                partner_capacity: int) -> tuple[FastPairs, jax.Array]:
    """The `FastPairs` of ``idx`` (``[2, P]``, ``i < j``, padded with ``n``): the pairs
    with ``i < split`` compacted in list order into ``capacity`` slots, their partners
    ``j >= split`` into ``partner_capacity``; and whether either overflowed. Cumulative
    sums and scatters over ``P`` and ``N``."""
    keep = idx[0] < split
    slot = jnp.where(keep, jnp.cumsum(keep, dtype=jnp.int32) - 1, capacity)
    pairs = jnp.full((2, capacity), n, idx.dtype).at[:, slot].set(
        idx, mode="drop")
    touched = jnp.zeros(n + 1, bool).at[pairs[1]].set(True)[:n]
    touched = touched & (jnp.arange(n) >= split)
    rank = jnp.cumsum(touched, dtype=jnp.int32) - 1
    partners = jnp.full(partner_capacity, n, idx.dtype).at[
        jnp.where(touched, rank, partner_capacity)].set(
        jnp.arange(n, dtype=idx.dtype), mode="drop")
    m = split + partner_capacity
    active = jnp.concatenate([jnp.arange(split, dtype=idx.dtype), partners])
    position = jnp.full(n + 1, m, idx.dtype).at[active].set(
        jnp.arange(m, dtype=idx.dtype), mode="drop")
    position = position.at[n].set(m)
    overflow = (jnp.sum(keep, dtype=jnp.int32) > capacity) | (
        jnp.sum(touched, dtype=jnp.int32) > partner_capacity)
    return FastPairs(pairs, active, position[pairs]), overflow


def dense_to_pairs(dense: jax.Array, capacity: int) -> tuple[jax.Array, jax.Array]:
    """``[2, capacity]`` canonical ``i < j`` pairs from a jax-md dense ``[N, M]`` list.

    Returns:
      ``(pairs, overflow)``; overflow is True if more than ``capacity`` pairs exist.
    """
    n = dense.shape[0]
    row = jnp.broadcast_to(jnp.arange(n, dtype=dense.dtype)[:, None], dense.shape)
    keep = (dense < n) & (dense > row)
    first = jnp.where(keep, row, n).ravel()
    second = jnp.where(keep, dense, n).ravel()
    first, second = jax.lax.sort((first, second), num_keys=2)
    pad = max(0, capacity - first.shape[0])
    pairs = jnp.pad(jnp.stack([first, second]), ((0, 0), (0, pad)), constant_values=n)
    return pairs[:, :capacity], jnp.sum(keep) > capacity


def _pairs(neighbors, capacity: int | None):
    if neighbors.format is partition.NeighborListFormat.Dense:
        return dense_to_pairs(neighbors.idx, capacity)
    return canonical_order(neighbors.idx), jnp.zeros((), bool)


def _with_fast(pair_list: PairList, rebuilt: jax.Array) -> PairList:
    """``pair_list`` with its ``fast`` pairs re-derived when ``rebuilt`` (else kept)."""
    if not pair_list.split:
        return pair_list
    n = pair_list.reference_position.shape[0]
    sizes = _fast_capacity(pair_list)
    fast, overflow = jax.lax.cond(
        rebuilt, lambda idx: split_pairs(idx, n, pair_list.split, *sizes),
        lambda idx: (pair_list.fast, jnp.zeros((), bool)), pair_list.idx)
    return dataclasses.replace(pair_list, fast=fast,
                               pair_overflow=pair_list.pair_overflow | overflow)


def _fast_capacity(pair_list: PairList) -> tuple[int, int]:
    fast = pair_list.fast
    return fast.pairs.shape[1], fast.active.shape[0] - pair_list.split


def update(pair_list: PairList, positions: jax.Array, axis_name=None) -> PairList:
    """The in-step update (rebuild if a bead moved > skin / 2, counted in ``rebuilds``);
    for jax-md's builder the pairs are re-derived (canonical order) only on steps where
    jax-md actually rebuilt the list, and so are the ``fast`` pairs of a split list.
    ``axis_name``: the ``vmap`` axis of an ensemble (``"cells"`` builder: a rebuild runs
    only when some replica needs one)."""
    neighbors = pair_list.neighbors
    keep = dict(fast=pair_list.fast, split=pair_list.split)
    if pair_list.canonical is None:
        new, rebuilt = neighbors.update_fn.and_flag(positions, neighbors, axis_name)
        return _with_fast(PairList(new, pair_list.pair_overflow, pair_list.rebuilds + rebuilt,
                                   **keep), rebuilt)
    new = neighbors.update(positions)
    rebuilt = jnp.any(new.reference_position != neighbors.reference_position)
    capacity = pair_list.idx.shape[1]
    idx, overflow = jax.lax.cond(rebuilt, lambda nb: _pairs(nb, capacity),
                                 lambda nb: (pair_list.idx, jnp.zeros((), bool)), new)
    return _with_fast(PairList(new, pair_list.pair_overflow | overflow,
                               pair_list.rebuilds + rebuilt, idx, **keep), rebuilt)


def allocate(fns, positions: jax.Array, extra_capacity: int = 0,
             capacity_multiplier: float = DEFAULT_CAPACITY_MULTIPLIER,
             capacity: tuple[int, ...] | None = None, split: int = 0) -> PairList:
    """A new `PairList` built at ``positions`` (host call).

    For the dense format the pair capacity is ``pairs x capacity_multiplier + N x
    extra_capacity``, as jax-md sizes its own sparse lists, rounded up to a multiple of
    `cell_list.PAIR_CAPACITY_QUANTUM`. ``capacity = (cell, pair)`` fixes both buffer
    sizes instead of measuring them (the replicas of an ensemble share one shape;
    ``"cells"`` builder only), ``(cell, pair, fast, partners)`` also the ``fast``
    buffers. ``split``: keep the pairs with ``i < split`` also as the list's `FastPairs`,
    in buffers of their count (and of their partners) x ``capacity_multiplier`` +
    ``split x extra_capacity``.
    """
    pair_list = _allocate(fns, positions, extra_capacity, capacity_multiplier,
                          None if capacity is None else capacity[:2])
    if not split:
        return pair_list
    n = positions.shape[0]
    if capacity is not None and len(capacity) > 2:
        sizes = (int(capacity[2]), int(capacity[3]))
    else:
        idx = np.asarray(pair_list.idx)
        fast = idx[:, idx[0] < split]
        partners = np.unique(fast[1][fast[1] >= split]).size
        sizes = tuple(_cell_list.round_capacity(count * capacity_multiplier
                                                + split * extra_capacity)
                      for count in (fast.shape[1], partners))
    fast, overflow = split_pairs(pair_list.idx, n, split, *sizes)
    return dataclasses.replace(pair_list, fast=fast, split=int(split),
                               pair_overflow=pair_list.pair_overflow | overflow)


def _allocate(fns, positions, extra_capacity, capacity_multiplier, capacity) -> PairList:
    if capacity is None:
        neighbors = fns.allocate(positions, extra_capacity=extra_capacity)
    elif getattr(fns.update, "_dpdjax_cell_list", False):
        neighbors = fns.allocate(positions, capacity=capacity)
    else:
        raise ValueError("neighbor_builder: a fixed capacity (ensembles) needs the "
                         "'cells' builder; allowed: 'cells'")
    zero = jnp.zeros((), jnp.int32)
    if _cell_list.is_cell_list(neighbors):
        return PairList(neighbors, neighbors.did_buffer_overflow.astype(bool), zero)
    capacity = None
    if neighbors.format is partition.NeighborListFormat.Dense:
        n = positions.shape[0]
        row = np.arange(n)[:, None]
        dense = np.asarray(neighbors.idx)
        count = int(np.sum((dense < n) & (dense > row)))
        capacity = _cell_list.round_capacity(count * capacity_multiplier + n * extra_capacity)
    idx, overflow = _pairs(neighbors, capacity)
    return PairList(neighbors, overflow | neighbors.did_buffer_overflow.astype(bool), zero,
                    idx)


def capacity_of(pair_list: PairList) -> tuple[int, ...]:
    """``(cell_capacity, pair_capacity)`` of a ``"cells"`` list (host ints), and the
    ``fast`` pair and partner capacities for a split list."""
    sizes = (int(pair_list.cell_list_capacity), int(pair_list.idx.shape[-1]))
    return sizes + (_fast_capacity(pair_list) if pair_list.split else ())


def reallocate(fns, pair_list: PairList, extra_capacity: int,
               capacity_multiplier: float = DEFAULT_CAPACITY_MULTIPLIER) -> PairList:
    """The same list (same pairs, order and reference positions) in a larger buffer.

    Args:
      fns: the ``NeighborListFns`` that built ``pair_list``.
      pair_list: a list that did not overflow.
      extra_capacity: extra cell slots per cell and ``N x extra_capacity`` extra pair
        slots over the estimate at the reference positions.
      capacity_multiplier: as in `NeighborSettings`.
    """
    return allocate(fns, pair_list.reference_position, extra_capacity, capacity_multiplier,
                    split=pair_list.split)
