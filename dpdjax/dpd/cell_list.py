"""A sort-based cell-list neighbor builder behind jax-md's interface (issue 12).

`neighbor_list_fns` returns jax-md ``NeighborListFns`` whose lists are genuine
``jax_md.partition.NeighborList`` objects in ``OrderedSparse`` format: ``idx`` is
``[2, P]`` with ``idx[0] < idx[1]``, each pair within ``r_c + skin`` once, padded with
``N``; ``update`` rebuilds inside the compiled step when a bead has moved more than
``skin / 2`` (minimum image) since ``reference_position``; ``did_buffer_overflow`` is set
through the same error bits as jax-md's (cell or pair capacity exceeded), and the caller
re-allocates and replays exactly as with jax-md's own builder.

Why a builder of our own. jax-md materialises every cell candidate: ``N x 27 x C``
ids, gathered positions with a periodic ``mod`` per component and two flat scatters of
the whole buffer (~10 M candidates at N = 24,000), which cost ~0.5 s per rebuild on two
CPU cores. This builder never materialises a per-candidate array:

1. beads are sorted by cell (one sort of packed ``cell * N + bead`` int32 keys), cell
   starts found by ``searchsorted``;
2. a structure-of-arrays cell buffer ``[cells, C]`` holds the x, y, z of each cell's
   beads (empty slots hold a far-away sentinel);
3. each bead tests only the half stencil (its own cell, later slots only, and 13 of the
   26 neighbouring cells), with the periodic image of each neighbouring cell a shift
   precomputed on the host (no ``mod`` or ``round`` on the candidates); the test results
   of one (bead, cell) are packed into the bits of ``ceil(C / 32)`` uint32 words inside
   one fused reduction, so the candidates only ever exist in registers;
4. pairs are read out with gathers only: an exclusive cumulative sum of the words'
   popcounts gives each output slot its word (a marker scatter of the non-empty words
   and a running maximum), and a five-step bit search its bit. The per-word data are
   packed as int32 rows so that a slot makes one row gather, and the stages are
   materialised one by one (XLA's CPU fusions would otherwise recompute them per use).

Measured at N = 24,000, rho = 3, float32, 2 cores: a rebuild takes 9-14 ms (the spread is
between processes, not between calls), against 1.2 s for jax-md's builder.

The output order is a pure function of the reference positions (bead, stencil cell,
slot), not of any capacity, so a re-allocated list holds the same pairs in the same
order and a replay after an overflow, or a restart from a checkpoint, is bit-identical
without the canonical sort jax-md's lists need.

Wall beads (``wall`` mask, e.g. the shell vertices, whose mutual DPD parameters are zero
and which are paired by the membrane energy instead) are kept out of the cell buffer:
they search the full 27-cell stencil of the fluid beads, and no wall-wall pair is ever
a candidate. The cell capacity is then set by the fluid density alone, not by the
densely packed vertices of a shell.

Open boundary (``open_x``, `dpdjax.obmd`): a bead at ``x >= open_x`` is a parked,
inactive slot of an open system. It is kept out of the cell buffer and out of the
queries (no pair of it is ever listed), and its moves do not count for the half-skin
rule; a bead that comes back (an insertion) has moved from its reference position and
triggers a rebuild like any other.

Axes with fewer than 3 cells of side ``r_c + skin`` are one cell wide; along them the
candidate separation takes the minimum image explicitly (small boxes work, any side
``>= 2 r_c``).

Gradients: the builder is integer index work on the reference positions; nothing
differentiable passes through it. The forces are differentiated through the gathered
positions of the listed pairs, exactly as with jax-md's lists.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition

__all__ = ["CellGrid", "neighbor_list_fns", "cell_grid", "build_pairs", "is_cell_list",
           "max_squared_norm"]

PEC = partition.PartitionErrorCode
_WORD_BITS = 32
# Pair capacities are rounded up to a multiple of this. XLA's CPU backend runs the DPD
# force of an odd-length pair list 2.5x slower than that of an even one (N = 24,000,
# float32, 2 cores: 15.9 ms at P = 400,065 against 6.5 ms at 400,064 and 400,128; the
# same at P = 336,055 / 336,054), and the rebuild ~25 % slower: the [2, P] list's second
# row then starts at an odd offset. 128 keeps every row aligned to a cache line.
PAIR_CAPACITY_QUANTUM = 128


def round_capacity(capacity: int) -> int:
    """``capacity`` rounded up to a positive multiple of `PAIR_CAPACITY_QUANTUM`."""
    return max(1, -(-int(capacity) // PAIR_CAPACITY_QUANTUM)) * PAIR_CAPACITY_QUANTUM


@dataclasses.dataclass(frozen=True, eq=False)
class CellGrid:
    """Static geometry of the cell list (host numpy arrays).

    Attributes:
      box: ``[3]`` periodic box sides.
      cells: ``[3]`` cells per side (``>= 3``, or 1 along an axis too short for 3).
      size: ``[3]`` cell sides ``box / cells`` (``>= r_c + skin`` where ``cells >= 3``).
      half: ``[cells, 14]`` the own cell then the 13 cells of the half stencil
        (fewer columns when an axis has one cell).
      half_shift: ``[cells, 14, 3]`` image shift added to a candidate's position.
      full: ``[cells, 27]`` and full_shift ``[cells, 27, 3]``: the whole stencil (walls).
      minimum_image: ``[3]`` bool, axes one cell wide (minimum image taken explicitly).
    """

    box: np.ndarray
    cells: np.ndarray
    size: np.ndarray
    half: np.ndarray
    half_shift: np.ndarray
    full: np.ndarray
    full_shift: np.ndarray
    minimum_image: np.ndarray

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.cells))


def cell_grid(box, list_cutoff: float) -> CellGrid:
    """The cell grid and stencils for cells of side ``>= list_cutoff`` in ``box``."""
    box = np.asarray(box, float)
    cells = np.floor(box / list_cutoff).astype(int)
    cells = np.where(cells >= 3, cells, 1)
    minimum_image = cells == 1
    ranges = [(-1, 0, 1) if c >= 3 else (0,) for c in cells]
    offsets = np.array(list(itertools.product(*ranges)), int)          # [27 or fewer, 3]
    # the half stencil: offsets lexicographically after (0, 0, 0), in (z, y, x) priority
    positive = [o for o in offsets if tuple(o[::-1]) > (0, 0, 0)]
    half_offsets = np.array([(0, 0, 0)] + positive, int).reshape(-1, 3)
    grid = np.stack(np.meshgrid(*[np.arange(c) for c in cells], indexing="ij"), -1)
    grid = grid.reshape(-1, 3)                                          # [cells, 3]

    def table(offs):
        raw = grid[:, None, :] + offs[None, :, :]
        wrapped = np.mod(raw, cells)
        flat = (wrapped[..., 0] * cells[1] + wrapped[..., 1]) * cells[2] + wrapped[..., 2]
        # raw < 0: the neighbour cell's image lies one box below; raw >= cells: above
        shift = np.where(minimum_image, 0.0, np.floor_divide(raw, cells) * box)
        return flat.astype(np.int32), shift

    half, half_shift = table(half_offsets)
    full, full_shift = table(offsets)
    return CellGrid(box, cells, box / cells, half, half_shift, full, full_shift,
                    minimum_image)


def _cell_index(positions, grid: CellGrid):
    size = jnp.asarray(grid.size, positions.dtype)
    index = jnp.floor(positions / size).astype(jnp.int32)
    index = jnp.clip(index, 0, jnp.asarray(grid.cells - 1, jnp.int32))
    cells = [int(c) for c in grid.cells]            # Python ints: the index stays int32
    return (index[:, 0] * cells[1] + index[:, 1]) * cells[2] + index[:, 2]


def _select_bit(word, rank):
    """Position of the ``rank``-th (0-based) set bit of each uint32 ``word``."""
    position = jnp.zeros(word.shape, jnp.uint32)
    for step in (16, 8, 4, 2, 1):
        trial = position + step
        low = jnp.where(trial >= 32, word, word & ((jnp.uint32(1) << trial) - 1))
        below = jax.lax.population_count(low).astype(jnp.int32)
        position = jnp.where(below <= rank, trial, position)
    return position.astype(jnp.int32)


def _stencil_words(query, cell, own_slot, table, shift, buffer, occupancy, cutoff_sq,
                   grid, words_per_cell):
    """``[Q, S * W]`` uint32: bit k of word ``(s, w)`` is set when slot ``32 w + k`` of
    stencil cell s lies within the list cutoff of query bead q (own cell: later slots).

    One fused reduction per (stencil cell, word): the candidates exist only inside it.
    """
    dtype = query.dtype
    capacity = buffer[0].shape[-1]
    neighbor = jnp.asarray(table)[cell]                                 # [Q, S]
    image = jnp.asarray(shift, dtype)[cell]                             # [Q, S, 3]
    box = jnp.asarray(grid.box, dtype)
    words = []
    for s in range(neighbor.shape[1]):
        for w in range(words_per_cell):
            lo, hi = w * _WORD_BITS, min(capacity, (w + 1) * _WORD_BITS)
            d2 = 0.0
            for axis in range(3):
                rows = buffer[axis][:, lo:hi][neighbor[:, s]]           # [Q, <= 32]
                d = query[:, axis, None] - (rows + image[:, s, axis, None])
                if grid.minimum_image[axis]:
                    d = d - box[axis] * jnp.round(d / box[axis])
                d2 = d2 + d * d
            near = d2 < cutoff_sq
            slot = jnp.arange(lo, hi, dtype=jnp.int32)
            if np.any(grid.minimum_image):   # the image would bring the sentinel back
                near = near & (slot[None, :] < occupancy[neighbor[:, s], None])
            if s == 0 and own_slot is not None:     # own cell: later slots only
                near = near & (slot[None, :] > own_slot[:, None])
            bits = near.astype(jnp.uint32) << jnp.arange(hi - lo, dtype=jnp.uint32)
            words.append(jnp.sum(bits, axis=1, dtype=jnp.uint32))       # distinct bits
    return jnp.stack(words, axis=1)


def _running_mark(marks, reach: int):
    """``out[q] = max(marks[q - reach + 1 .. q])`` by doubling (log2(reach) passes)."""
    out = marks
    width = 1
    while width < reach:
        shifted = jnp.pad(out, (width, 0), constant_values=-1)[: out.shape[0]]
        out = jnp.maximum(out, shifted)
        width *= 2
    return out


@functools.partial(jax.jit, static_argnames=("grid", "cutoff", "cell_capacity",
                                             "pair_capacity", "wall_ids", "fluid_count",
                                             "open_x"))
def build_pairs(positions, grid: CellGrid, cutoff: float, cell_capacity: int,
                pair_capacity: int, wall_ids=None, fluid_count: int | None = None,
                open_x: float | None = None):
    """``(idx [2, pair_capacity], n_pairs, max_cell_occupancy)`` at ``positions``.

    Args:
      positions: ``[N, 3]`` positions in ``[0, box)``.
      grid: `CellGrid`; cutoff: the list cutoff ``r_c + skin``.
      cell_capacity, pair_capacity: static buffer sizes.
      wall_ids: static tuple of wall bead indices (or None); fluid_count: ``N`` minus
        their number.
      open_x: beads at ``x >= open_x`` are parked (never paired); None: none are.
    """
    n = positions.shape[0]
    dtype = positions.dtype
    n_cells = grid.n_cells
    cell = _cell_index(positions, grid)
    key = cell
    if open_x is not None:
        # parked beads sort after every fluid cell, walls (never parked) after them, so
        # the first fluid_count sorted beads are the fluid: active ones, then parked
        parked = positions[:, 0] >= open_x
        key = jnp.where(parked, n_cells, key)
    if wall_ids is not None:
        walls = np.asarray(wall_ids, np.int32)
        key = key.at[walls].set(n_cells + (open_x is not None))
    else:
        walls = np.zeros(0, np.int32)
    fluid_count = n if fluid_count is None else fluid_count
    if (n_cells + 2) * n < 2**31:
        # one int32 sort of (cell, bead) packed keys: 3x faster than a stable argsort,
        # which sorts a key and an int64 iota together
        packed = jnp.sort(key * n + jnp.arange(n, dtype=jnp.int32))
        order = packed % n
    else:
        order = jnp.argsort(key, stable=True).astype(jnp.int32)
    sorted_key = key[order]
    starts = jnp.searchsorted(sorted_key, jnp.arange(n_cells + 1, dtype=jnp.int32),
                              side="left").astype(jnp.int32)
    occupancy = starts[1:] - starts[:-1]
    slot = jnp.arange(cell_capacity, dtype=jnp.int32)
    sorted_slot = starts[:-1, None] + slot[None, :]                     # [cells, C]
    filled = slot[None, :] < occupancy[:, None]
    members = jnp.where(filled, order[jnp.minimum(sorted_slot, n - 1)], n)
    # empty slots sit far outside any list cutoff (finite: no inf - inf)
    far = jnp.asarray(4.0 * float(np.max(grid.box)) + 4.0 * cutoff, dtype)
    buffer = [jnp.where(filled, positions[jnp.minimum(members, n - 1), a], far)
              for a in range(3)]
    words_per_cell = -(-cell_capacity // _WORD_BITS)
    cutoff_sq = jnp.asarray(cutoff * cutoff, dtype)

    fluid_rank = jnp.arange(fluid_count, dtype=jnp.int32)
    fluid_bead = order[:fluid_count]
    fluid_cell = sorted_key[:fluid_count]
    own_slot = fluid_rank - starts[fluid_cell]
    query_position = positions
    if open_x is not None:
        # a parked query (key n_cells) searches a real cell's stencil at a NaN position,
        # so that no distance test passes
        fluid_cell = jnp.minimum(fluid_cell, n_cells - 1)
        query_position = jnp.where(parked[:, None], jnp.asarray(jnp.nan, dtype), positions)
    queries = [(fluid_bead, fluid_cell, own_slot, grid.half, grid.half_shift)]
    if walls.size:
        queries.append((jnp.asarray(walls), cell[walls], None, grid.full, grid.full_shift))
    # Read-out. Per query, the words' popcounts and their running sum (a short loop
    # over the stencil columns), the queries' offsets by one cumsum over the queries;
    # each non-empty word marks its first output slot with its id, and a slot's word is
    # the last mark at or before it: at most 32 slots back, since no word holds more.
    # Per word: its bits, first slot, query bead and the flat cell-buffer index of its
    # slot 0, so that a slot needs four gathers and a bit search, no index arithmetic.
    bits, begins, bead, base, n_pairs = [], [], [], [], 0
    for beads, cells_q, own, table, shift in queries:
        w = _stencil_words(query_position[beads], cells_q, own, table, shift, buffer,
                           occupancy, cutoff_sq, grid, words_per_cell)   # [Q, S * W]
        counts = jax.lax.population_count(w).astype(jnp.int32)
        running = [jnp.zeros(w.shape[0], jnp.int32)]
        for col in range(w.shape[1] - 1):
            running.append(running[-1] + counts[:, col])
        within = jnp.stack(running, axis=1)
        totals = within[:, -1] + counts[:, -1]
        offsets = jnp.cumsum(totals, dtype=jnp.int32) - totals + n_pairs
        n_pairs = n_pairs + jnp.sum(totals, dtype=jnp.int32)
        begins.append(jnp.where(counts > 0, offsets[:, None] + within, pair_capacity))
        bits.append(w)
        bead.append(jnp.broadcast_to(beads[:, None], w.shape))
        first_slot = jnp.asarray(table, jnp.int32)[cells_q] * cell_capacity   # [Q, S]
        column_base = first_slot[:, :, None] + (
            _WORD_BITS * jnp.arange(words_per_cell, dtype=jnp.int32))
        base.append(column_base.reshape(w.shape))
    # The four are packed as int32 rows [words, 4] and materialised once (without the
    # barrier XLA fuses the word computation into the per-slot gathers below and
    # recomputes it for every output slot, 3x slower); each output slot then makes one
    # row gather, itself materialised (inside a fusion a row gather is emitted as four
    # scalar gathers), and the bit search is materialised before the last gather.
    # Measured at N = 24,000, float32: the rebuild 14.8 -> 9.9 ms.
    begins = jnp.concatenate([x.ravel() for x in begins])
    words = jax.lax.optimization_barrier(jnp.stack([
        jax.lax.bitcast_convert_type(jnp.concatenate([x.ravel() for x in bits]), jnp.int32),
        begins,
        jnp.concatenate([x.ravel() for x in bead]),
        jnp.concatenate([x.ravel() for x in base])], axis=1))
    word_id = jnp.arange(words.shape[0], dtype=jnp.int32)
    marks = jnp.full(pair_capacity, -1, jnp.int32).at[begins].set(
        word_id, mode="drop", unique_indices=True)
    word = jnp.maximum(_running_mark(marks, _WORD_BITS), 0)
    out_slot = jnp.arange(pair_capacity, dtype=jnp.int32)
    row = jax.lax.optimization_barrier(words[word])                     # [P, 4]
    bit = jax.lax.optimization_barrier(_select_bit(
        jax.lax.bitcast_convert_type(row[:, 0], jnp.uint32), out_slot - row[:, 1]))
    bead_i = row[:, 2]
    k = jnp.minimum(row[:, 3] + bit, members.size - 1)
    bead_j = members.ravel()[k]
    valid = out_slot < n_pairs
    first = jnp.where(valid, jnp.minimum(bead_i, bead_j), n)
    second = jnp.where(valid, jnp.maximum(bead_i, bead_j), n)
    return jnp.stack([first, second]), n_pairs, jnp.max(occupancy[: n_cells])


def _count_pairs(positions: np.ndarray, box: np.ndarray, cutoff: float, wall,
                 open_x: float | None = None) -> int:
    """Pairs within ``cutoff`` (minimum image), wall-wall pairs and parked beads
    (``x >= open_x``) excluded: host k-d tree, to size the pair buffer at allocation
    without compiling a counting pass."""
    from scipy.spatial import cKDTree

    wrapped = np.mod(positions, box)
    if open_x is not None:
        keep = wrapped[:, 0] < open_x
        wrapped = wrapped[keep]
        wall = None if wall is None else wall[keep]
    wrapped[wrapped >= box] = 0.0          # float round-off at the upper face
    if np.any(box < 2.0 * cutoff):         # the tree's periodic metric needs box > 2 r
        found = []
        for start in range(0, len(wrapped), 512):          # rows in blocks: O(512 N)
            d = wrapped[start:start + 512, None, :] - wrapped[None, :, :]
            d -= box * np.round(d / box)
            a, b = np.nonzero(np.sum(d * d, axis=-1) < cutoff * cutoff)
            a = a + start
            found.append(np.stack([a[a < b], b[a < b]], axis=1))
        pairs = np.concatenate(found)
    else:
        pairs = cKDTree(wrapped, boxsize=box).query_pairs(cutoff, output_type="ndarray")
    if wall is not None and len(pairs):
        pairs = pairs[~(wall[pairs[:, 0]] & wall[pairs[:, 1]])]
    return int(len(pairs))


def max_squared_norm(vectors: jax.Array, block: int = 512) -> jax.Array:
    """``max_k |v_k|^2`` of ``[3, N]`` component rows (the largest move of any bead).

    On XLA's CPU backend a reduction over the short minor axis of ``[N, 3]`` followed by
    a max over N is slow (220 us at N = 24,000, float32, the time of a third of the pair
    force); on component rows, with the max taken over ``[N / block, block]`` along the
    major axis, 125 us. Padding with zeros does not change the max of squares.
    """
    squares = vectors[0] * vectors[0] + vectors[1] * vectors[1] + vectors[2] * vectors[2]
    pad = (-squares.shape[0]) % block
    if pad:
        squares = jnp.pad(squares, (0, pad))
    return jnp.max(jnp.max(squares.reshape(-1, block), axis=0))


def is_cell_list(neighbors) -> bool:
    """True for a ``NeighborList`` built by this module."""
    return getattr(neighbors.update_fn, "_dpdjax_cell_list", False)


def neighbor_list_fns(box, cutoff: float, skin: float, capacity_multiplier: float = 1.25,
                      wall=None, pair_capacity_multiplier: float | None = None,
                      open_x: float | None = None) -> partition.NeighborListFns:
    """jax-md ``NeighborListFns`` (``OrderedSparse``) built by this module's cell list.

    Args:
      box: ``[3]`` periodic box sides.
      cutoff: ``r_c``; skin: ``r_s`` (pairs are listed up to ``r_c + r_s``; rebuild
        when a bead has moved more than ``r_s / 2``).
      capacity_multiplier: slack over the cell occupancy measured at allocation.
      wall: optional ``[N]`` bool mask of beads never paired with each other.
      pair_capacity_multiplier: slack over the pair count measured at allocation
        (default: ``capacity_multiplier``, as jax-md's).
      open_x: beads at ``x >= open_x`` are parked slots of an open system (never paired,
        their moves ignored); None for a closed box.
    """
    box = np.asarray(box, float)
    list_cutoff = float(cutoff + skin)
    grid = cell_grid(box, list_cutoff)
    wall_ids = None
    fluid_count = None
    if wall is not None and np.any(wall):
        wall = np.asarray(wall, bool)
        wall_ids = tuple(int(i) for i in np.flatnonzero(wall))
        fluid_count = int(wall.size - wall.sum())
    else:
        wall = None
    threshold_sq = (0.5 * skin) ** 2
    if open_x is not None:
        open_x = float(open_x)
    if pair_capacity_multiplier is None:
        pair_capacity_multiplier = capacity_multiplier

    def make(position, cell_capacity, pair_capacity, error):
        idx, n_pairs, occupancy = build_pairs(position, grid, list_cutoff, cell_capacity,
                                              pair_capacity, wall_ids, fluid_count, open_x)
        error = error.update(PEC.CELL_LIST_OVERFLOW, occupancy > cell_capacity)
        error = error.update(PEC.NEIGHBOR_LIST_OVERFLOW, n_pairs > pair_capacity)
        return partition.NeighborList(idx, position, error, cell_capacity, pair_capacity,
                                      partition.NeighborListFormat.OrderedSparse,
                                      list_cutoff, None, update)

    def update_and_flag(position, neighbors, axis_name=None):
        """``(list, rebuilt)``. Under ``vmap`` over replicas, pass its ``axis_name``:
        a batched ``cond`` would run the rebuild of every replica at every step, so the
        rebuild runs when any replica needs it and each replica keeps its new list only
        if it needed one itself (its schedule, hence its trajectory, is its own)."""
        # half-skin rule on the minimum-image move since the reference positions
        d = (position - neighbors.reference_position).T                   # [3, N]
        d = d - jnp.asarray(box, d.dtype)[:, None] * jnp.round(
            d / jnp.asarray(box, d.dtype)[:, None])
        if open_x is not None:          # a bead parked since the last build has no pairs
            d = jnp.where(position[:, 0] >= open_x, jnp.zeros((), d.dtype), d)
        moved = max_squared_norm(d) > threshold_sq

        def rebuild(pos):
            return make(pos, neighbors.cell_list_capacity, neighbors.max_occupancy,
                        neighbors.error)

        def keep(pos):
            return neighbors

        if axis_name is None:
            return jax.lax.cond(moved, rebuild, keep, position), moved

        def rebuild_where_moved(pos):
            return jax.tree_util.tree_map(lambda new, old: jnp.where(moved, new, old),
                                          rebuild(pos), neighbors)

        any_moved = jax.lax.psum(moved.astype(jnp.int32), axis_name) > 0
        return jax.lax.cond(any_moved, rebuild_where_moved, keep, position), moved

    def update(position, neighbors, **kwargs):
        if kwargs:
            raise ValueError(f"cell_list: unsupported update arguments {sorted(kwargs)}")
        return update_and_flag(position, neighbors)[0]

    update._dpdjax_cell_list = True
    update.and_flag = update_and_flag      # (neighbors, rebuilt), for the rebuild count

    def allocate(position, extra_capacity: int = 0, capacity=None, **kwargs):
        """The list at ``position``; ``capacity = (cell, pair)`` fixes both buffer sizes
        (an ensemble's replicas share one shape) instead of measuring them."""
        if kwargs:
            raise ValueError(f"cell_list: unsupported allocate arguments {sorted(kwargs)}")
        position = jnp.asarray(position)
        n = position.shape[0]
        error = partition.PartitionError(jnp.zeros((), jnp.uint8))
        if capacity is not None:
            cell_capacity, pair_capacity = (int(c) for c in capacity)
            return make(position, cell_capacity, round_capacity(pair_capacity), error)
        key = np.asarray(_cell_index(position, grid))
        counted = np.ones(n, bool)
        if wall_ids is not None:
            counted[np.asarray(wall_ids)] = False
        if open_x is not None:
            counted &= np.asarray(position)[:, 0] < open_x
        key = key[counted]
        occupancy = int(np.bincount(key, minlength=grid.n_cells).max()) if key.size else 1
        cell_capacity = max(1, int(occupancy * capacity_multiplier) + extra_capacity)
        n_pairs = _count_pairs(np.asarray(position, float), box, list_cutoff, wall, open_x)
        pair_capacity = round_capacity(n_pairs * pair_capacity_multiplier + n * extra_capacity)
        return make(position, cell_capacity, pair_capacity, error)

    return partition.NeighborListFns(allocate, update)
