"""Cell-list neighbor lists for the DPD pair forces (jax-md ``partition``).

The list is a jax-md ``partition.neighbor_list`` in ``OrderedSparse`` format: a ``[2, P]``
array holding each pair ``i < j`` once, padded with index ``N``. It lists every pair
closer than ``r_c + skin`` at the positions where it was last built (its
``reference_position``); jax-md rebuilds it inside the jit-compiled step, at a fixed
capacity, as soon as any bead has moved more than ``skin / 2`` since then (the half-skin
criterion: two beads that approach each other then close at most ``skin``, so no pair
within ``r_c`` is missing). A rebuild that does not fit the capacity sets
``did_buffer_overflow``; the driver (`dpdjax.dpd.run`) then re-allocates and replays.

Re-allocation keeps the trajectory bit for bit: `reallocate` rebuilds the list from its
``reference_position`` (not from the current positions), so the new list holds the same
pairs, and the rebuild schedule is unchanged. jax-md's slot order, however, depends on
the cell capacity (a bead's cell slot is its global sort rank modulo the capacity), and
a floating-point sum depends on its order; so every freshly built list is put in the
canonical order (lexicographic in ``(i, j)``, padding last) by `canonical_order`, and the
forces are summed in an order that depends only on the pair set. `update` does this
inside the compiled step, only on steps where jax-md actually rebuilt the list.

Settings and their measured effect are in `experiments/bench_dpd.py` (see README).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition, space

__all__ = [
    "DEFAULT_SKIN",
    "DEFAULT_CAPACITY_MULTIPLIER",
    "MAX_CANDIDATE_BYTES",
    "NeighborSettings",
    "neighbor_list_fns",
    "check_capacity",
    "allocate",
    "reallocate",
    "update",
    "canonical_order",
]

# Skin r_s: the list holds pairs up to r_c + r_s. Measured at N = 24,000, rho = 3,
# dt = 0.01 (experiments/bench_dpd.py): 0.3 gives the best total time per step of the
# values tried (rebuild frequency against list length).
DEFAULT_SKIN = 0.3
# jax-md's default slack over the allocation-time occupancy of the cells and of the pair
# list; the fluid's density fluctuations rarely exceed it (re-allocations are counted).
DEFAULT_CAPACITY_MULTIPLIER = 1.25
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
      capacity_multiplier: slack over the measured occupancy at allocation.
      max_candidate_bytes: memory limit of the rebuild's candidate buffer.
    """

    skin: float = DEFAULT_SKIN
    capacity_multiplier: float = DEFAULT_CAPACITY_MULTIPLIER
    max_candidate_bytes: int = MAX_CANDIDATE_BYTES

    def __post_init__(self):
        if not (np.isfinite(self.skin) and self.skin >= 0):
            raise ValueError(f"skin: {self.skin}; allowed: skin >= 0")
        if not (np.isfinite(self.capacity_multiplier) and self.capacity_multiplier >= 1):
            raise ValueError(
                f"capacity_multiplier: {self.capacity_multiplier}; allowed: >= 1"
            )


def neighbor_list_fns(box: np.ndarray, cutoff: float, settings: NeighborSettings):
    """jax-md ``NeighborListFns`` (OrderedSparse, cell list, half-skin rebuild).

    Args:
      box: ``[3]`` periodic box sides.
      cutoff: ``r_c``.
      settings: `NeighborSettings`.
    """
    box = np.asarray(box, dtype=float)
    displacement, _ = space.periodic(box)
    return partition.neighbor_list(
        displacement,
        box,
        r_cutoff=cutoff,
        dr_threshold=settings.skin,
        capacity_multiplier=settings.capacity_multiplier,
        format=partition.NeighborListFormat.OrderedSparse,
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


def canonical_order(idx: jax.Array) -> jax.Array:
    """``[2, P]`` pair list sorted lexicographically by ``(idx[0], idx[1])``.

    Padding slots (``N, N``) sort last. The order then depends only on the set of pairs.
    """
    first, second = jax.lax.sort((idx[0], idx[1]), num_keys=2)
    return jnp.stack([first, second])


def update(nbrs, positions: jax.Array):
    """jax-md's in-step update (rebuild if a bead moved > skin / 2) in canonical order."""
    new = nbrs.update(positions)
    rebuilt = jnp.any(new.reference_position != nbrs.reference_position)
    idx = jax.lax.cond(rebuilt, canonical_order, lambda i: i, new.idx)
    return dataclasses.replace(new, idx=idx)


def allocate(fns, positions: jax.Array, extra_capacity: int = 0):
    """A new neighbor list built at ``positions``, in canonical order (host call)."""
    nbrs = fns.allocate(positions, extra_capacity=extra_capacity)
    return dataclasses.replace(nbrs, idx=canonical_order(nbrs.idx))


def reallocate(fns, nbrs, extra_capacity: int):
    """The same list (same pairs, order and reference positions) in a larger buffer.

    Args:
      fns: the ``NeighborListFns`` that built ``nbrs``.
      nbrs: a neighbor list that did not overflow.
      extra_capacity: extra cell slots per cell and ``N x extra_capacity`` extra pair
        slots over jax-md's estimate at the reference positions.
    """
    return allocate(fns, nbrs.reference_position, extra_capacity)
