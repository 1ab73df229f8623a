"""The host loop over the pure chunks of `dpdjax.simulate`: overflow, blow-up, replicas.

A `Driver` jit-compiles ``Simulator.chunk_fn`` once per chunk length (and per list
capacity) and runs it chunk by chunk. After every chunk it reads the `Report` on the
host:

* **blow-up** first: a non-finite state, or a step that moved a bead further than
  ``max_step_displacement``, raises `ChunkBlowUp` (the state stays at the chunk's start,
  the last good one); it is checked before the overflow because an exploding state also
  overflows the list, and re-allocating for it only grows the list without end;
* **overflow**: a rebuild that did not fit the list's capacity invalidates the chunk;
  the list is re-allocated larger from its own reference positions (same pairs, same
  order) and the chunk replayed from its start: since the noise is keyed on bead
  indices, the result is bit-identical to a run that never overflowed
  (``stats.reallocations`` counts them).

`Driver.locate_blowup` replays a bad chunk one step at a time to name the first bad
step and beads (`BlowUp`).

Replicas (ensembles). With ``replicas=R`` every leaf of the parameters and of the state
carries a leading replica axis (`stack`, `broadcast`), the chunk is ``jax.vmap(chunk_fn)``
(or a ``lax.map`` over the replicas on a CPU, `BATCHING`), and all replicas share one
neighbor-list capacity (the largest any of them needs; an overflow in any replica
re-allocates all of them, and the replay is exact for each). With ``devices`` (more than
one), the replica axis is sharded over them (``jax.shard_map`` over a one-axis ``Mesh``,
the arrays placed with a ``NamedSharding``): each device advances its own replicas, and
the results equal the single-device run. Several hosts join by calling
``jax.distributed.initialize()`` before building the driver and passing
``jax.devices()`` (all processes' devices), with R a multiple of the device count.
"""

from __future__ import annotations

import dataclasses
import logging

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.dpd import neighbors as _neighbors
from dpdjax.geometry import minimum_image
from dpdjax.simulate import Params, Report, Simulator, State

log = logging.getLogger("dpdjax")

__all__ = ["ChunkBlowUp", "BlowUp", "RunStats", "Driver", "stack", "broadcast", "replica",
           "DEFAULT_CHUNK_STEPS"]

# Steps per jit-compiled chunk: long enough that the host round trip (overflow check,
# output) is negligible, short enough that a replay after an overflow is cheap.
DEFAULT_CHUNK_STEPS = 100
# The vmap axis of an ensemble's replicas, and the mesh axis of the devices they are
# sharded over.
REPLICA_AXIS = "replica"
DEVICE_AXIS = "devices"
# How the replicas of an ensemble share a device: "vmap" batches them into one
# program (jax.vmap; the GPU's choice), "map" runs them one after another inside one
# program (lax.map: the unbatched kernels, measured faster on CPU, where vmap's batched
# gathers and scatters cost: water N = 3,000, 2 cores, replica-steps/s 327 unbatched,
# 228 for one vmapped replica, 175 each for two), "auto" picks "map" on a CPU and
# "vmap" elsewhere.
BATCHING = ("auto", "vmap", "map")
# Re-allocation retries before giving up (each doubles the extra capacity).
_MAX_REALLOCATIONS_PER_CHUNK = 8


class ChunkBlowUp(RuntimeError):
    """A chunk ended with a non-finite state, or a step of it moved a bead too far.

    Attributes:
      step: the step the chunk started at (the state of the run stays there).
      reason: what was wrong (one phrase).
      replica: the first bad replica (None without replicas).
    """

    def __init__(self, message: str, step: int, reason: str, replica: int | None = None):
        super().__init__(message)
        self.step = step
        self.reason = reason
        self.replica = replica


class BlowUp(RuntimeError):
    """Where a run blew up: the first bad ``step`` and its ``beads``."""

    def __init__(self, message: str, step: int, beads: np.ndarray,
                 replica: int | None = None):
        super().__init__(message)
        self.step = step
        self.beads = beads
        self.replica = replica


@dataclasses.dataclass
class RunStats:
    """Host-side counters of a `Driver`.

    Attributes:
      steps: steps accepted so far; chunks: chunks accepted.
      reallocations: neighbor-list re-allocations (each followed by a replay).
      extra_capacity: the extra capacity of the current list (per cell, per bead).
      rebuilds: neighbor-list rebuilds inside accepted chunks (summed over replicas).
      last_max_move: the largest one-step move of any bead in the last `Driver.run`.
    """

    steps: int = 0
    chunks: int = 0
    reallocations: int = 0
    extra_capacity: int = 0
    rebuilds: int = 0
    last_max_move: float = 0.0


def stack(trees):
    """One pytree with a leading replica axis from a sequence of equal-structure trees."""
    return jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *trees)


def broadcast(tree, replicas: int):
    """Every leaf of ``tree`` repeated along a new leading axis of length ``replicas``."""
    return jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (replicas,) + jnp.shape(x)), tree)


def replica(tree, r: int):
    """Replica ``r`` of a batched pytree."""
    return jax.tree_util.tree_map(lambda x: x[r], tree)


class Driver:
    """Runs a `Simulator` chunk by chunk on the host.

    Args:
      sim: the `Simulator`.
      chunk_steps: steps per compiled chunk.
      max_step_displacement: a chunk in which any bead moved more than this in one step
        is a blow-up; None checks finiteness only.
      replicas: None for one run; R for an ensemble of R runs (batched leaves).
      devices: devices to shard the replica axis over (default: the first device).
      extra_capacity: extra list capacity to start with (e.g. from a checkpoint).
      batching: how replicas share a device (`BATCHING`).
    """

    def __init__(self, sim: Simulator, chunk_steps: int = DEFAULT_CHUNK_STEPS,
                 max_step_displacement: float | None = None, replicas: int | None = None,
                 devices=None, extra_capacity: int = 0, batching: str = "auto"):
        every = sim.sample_every if sim.sample is not None else 1
        if chunk_steps < 1 or chunk_steps % every:
            raise ValueError(f"chunk_steps: {chunk_steps}; allowed: a positive multiple of "
                             f"sample_every = {every}")
        if replicas is not None and int(replicas) < 1:
            raise ValueError(f"replicas: {replicas}; allowed: >= 1")
        if batching not in BATCHING:
            raise ValueError(f"batching: {batching!r}; allowed: {', '.join(BATCHING)}")
        self.sim = sim
        self.chunk_steps = int(chunk_steps)
        self.max_step_displacement = max_step_displacement
        self.replicas = None if replicas is None else int(replicas)
        self.stats = RunStats(extra_capacity=int(extra_capacity))
        devices = list(devices) if devices is not None else jax.devices()[:1]
        if batching == "auto":
            batching = "map" if devices[0].platform == "cpu" else "vmap"
        self.batching = batching
        self.mesh = None
        self.sharding = None
        if len(devices) > 1:
            if self.replicas is None or self.replicas % len(devices):
                raise ValueError(f"devices: {len(devices)} devices need replicas to be a "
                                 f"multiple of {len(devices)}; got replicas = {replicas}")
            self.mesh = jax.sharding.Mesh(np.asarray(devices), (DEVICE_AXIS,))
            self.sharding = jax.sharding.NamedSharding(
                self.mesh, jax.sharding.PartitionSpec(DEVICE_AXIS))
        if self.replicas is None:
            self._chunk = jax.jit(sim.chunk_fn, static_argnums=2)
            self._init = jax.jit(sim.init_fn)
        else:
            self._chunk = jax.jit(self._ensemble_chunk, static_argnums=2)
            self._init = jax.jit(jax.vmap(sim.init_fn))
        self._one_step = None

    def _ensemble_chunk(self, params: Params, state: State, n_steps: int):
        """The chunk of every replica (traced): vmapped or mapped over the local replicas,
        inside ``shard_map`` over the devices when there are several."""
        sim = self.sim
        if self.batching == "vmap":
            def local(params, state):
                return jax.vmap(lambda p, s: sim.chunk_fn(p, s, n_steps, REPLICA_AXIS),
                                axis_name=REPLICA_AXIS)(params, state)
        else:
            def local(params, state):
                return jax.lax.map(lambda ps: sim.chunk_fn(ps[0], ps[1], n_steps),
                                   (params, state))
        if self.mesh is None:
            return local(params, state)
        spec = jax.sharding.PartitionSpec(DEVICE_AXIS)
        # check_vma off: the chunk's scans start from constants (the largest move so
        # far, 0) that the replication checker would want cast to "varying" per device;
        # every value is per replica anyway (no collective crosses the device axis)
        return jax.shard_map(local, mesh=self.mesh, in_specs=(spec, spec),
                             out_specs=spec, check_vma=False)(params, state)

    # ------------------------------------------------------------------ placement
    def place(self, tree):
        """``tree`` on the driver's devices (replica axis sharded); unchanged otherwise."""
        if self.sharding is None:
            return tree
        return jax.device_put(tree, self.sharding)

    def allocate(self, positions, extra_capacity: int | None = None,
                 capacity: tuple[int, ...] | None = None) -> _neighbors.PairList:
        """The neighbor list at ``positions`` (``[R, N, 3]`` with replicas, one capacity);
        ``capacity`` (one replica): the buffer sizes of `neighbors.capacity_of` instead of
        measured ones (a restart: the list it saved)."""
        extra = self.stats.extra_capacity if extra_capacity is None else int(extra_capacity)
        if self.replicas is None:
            return self.sim.allocate(positions, extra, capacity=capacity)
        positions = np.asarray(positions)
        if positions.shape[0] != self.replicas:
            raise ValueError(f"positions: {positions.shape[0]} replicas; allowed: "
                             f"{self.replicas} (the driver's replicas)")
        sizes = [_neighbors.capacity_of(self.sim.allocate(x, extra)) for x in positions]
        capacity = tuple(max(s[k] for s in sizes) for k in range(len(sizes[0])))
        return stack([self.sim.allocate(x, extra, capacity=capacity) for x in positions])

    def init(self, params: Params, positions, velocities, seed=0, step: int = 0) -> State:
        """The start `State` (positions wrapped into the box; forces evaluated).

        With replicas: ``positions``, ``velocities`` ``[R, N, 3]``, ``seed`` ``[R]`` (or
        one seed for all), ``params`` batched.
        """
        positions = jnp.asarray(positions)
        velocities = jnp.asarray(velocities, positions.dtype)
        pairs = self.allocate(positions)           # both wrap the positions into the box
        if self.replicas is not None:
            seed = jnp.broadcast_to(jnp.asarray(seed, jnp.uint32), (self.replicas,))
            step = jnp.full((self.replicas,), step, jnp.int32)
        args = self.place((params, positions, velocities, pairs,
                           jnp.asarray(seed, jnp.uint32), jnp.asarray(step, jnp.int32)))
        return self._init(*args)

    def reallocate(self, state: State, extra_capacity: int) -> State:
        """``state`` with its list in a larger buffer: same pairs, order and reference
        positions (counted in ``stats.reallocations``)."""
        self.stats.extra_capacity = int(extra_capacity)
        self.stats.reallocations += 1
        pairs = self.allocate(np.asarray(state.pairs.reference_position))
        return self.place(dataclasses.replace(state, pairs=pairs))

    # ------------------------------------------------------------------ open systems
    def _open_overflow(self, state: State) -> bool:
        """Whether an open system's chunk ran out of slots or USHER candidates (then it
        is replayed, grown); raises if a bead that is never deleted left the region."""
        o = state.open
        if bool(np.any(np.asarray(o.escaped))):
            raise RuntimeError("open boundary: a bead of a species that is never deleted "
                               "(shell or gas) left the open region 0 <= x < L; allowed: "
                               "only the inserted species crosses the buffers (keep the "
                               "shell inside the region of interest)")
        return bool(np.any(np.asarray(o.slot_overflow))
                    | np.any(np.asarray(o.candidate_overflow)))

    def grow(self, state: State, flags) -> State:
        """``state`` (a chunk start) in a grown open system: a quarter more slots (at
        least 64) when ``flags.slot_overflow``, twice the USHER candidates when
        ``flags.candidate_overflow``; recompiles the chunk. The new slots come after
        every bead and are parked, so the replay is bit-identical to a run that had them
        from the start (counted in ``stats.reallocations``)."""
        from dpdjax import obmd

        if self.replicas is not None:
            raise ValueError("replicas: an open boundary with replicas; allowed: one "
                             "replica")
        sim = self.sim
        boundary = sim.boundary
        n = state.positions.shape[0]
        extra = max(64, n // 4) if bool(flags.slot_overflow) else 0
        if bool(flags.candidate_overflow):
            boundary = dataclasses.replace(
                boundary, candidate_capacity=2 * boundary.candidate_capacity)
        self.grow_to(extra, boundary)
        log.info("open boundary: grown to %d slots, %d USHER candidates", n + extra,
                 boundary.candidate_capacity)
        self.stats.reallocations += 1
        grown = obmd.with_slots(state, extra, boundary)
        pairs = self.allocate(np.asarray(obmd.with_slots_positions(
            state.pairs.reference_position, extra, boundary)))
        return dataclasses.replace(grown, pairs=pairs)

    def grow_to(self, extra_slots: int, boundary) -> None:
        """Replace the open system by one with ``extra_slots`` more slots and
        ``boundary`` (`Simulator.grown`); recompiles the chunk (a restart of a grown run
        calls it before allocating)."""
        self.sim = self.sim.grown(extra_slots, boundary)
        self._chunk = jax.jit(self.sim.chunk_fn, static_argnums=2)
        self._one_step = None

    # ------------------------------------------------------------------ running
    def chunk(self, params: Params, state: State, n_steps: int) -> tuple[State, Report]:
        """One compiled chunk, no host checks (the pure ``chunk_fn`` under ``jit``)."""
        return self._chunk(params, state, n_steps)

    def _check_blowup(self, start: State, report: Report, length: int):
        finite = np.asarray(report.finite)
        moves = np.asarray(report.max_move, float)
        step = int(np.max(np.asarray(start.step)))
        where = f"in steps {step + 1}..{step + length}"
        limit = self.max_step_displacement
        bad = ~finite.reshape(-1) | (~(moves.reshape(-1) <= limit) if limit is not None
                                     else False)
        if not bad.any():
            return
        r = int(np.flatnonzero(bad)[0])
        replica_ = None if self.replicas is None else r
        tag = "" if replica_ is None else f" (replica {r})"
        if not finite.reshape(-1)[r]:
            raise ChunkBlowUp(f"non-finite positions or velocities {where}{tag}; reduce dt",
                              step, "non-finite positions or velocities", replica_)
        raise ChunkBlowUp(f"a bead moved {moves.reshape(-1)[r]:.3g} > {limit:g} in one step "
                          f"{where}{tag}; reduce dt", step,
                          f"a step moved a bead more than {limit:g}", replica_)

    def run(self, params: Params, state: State, n_steps: int):
        """Advance ``n_steps`` in chunks, re-allocating and replaying on overflow.

        Returns:
          ``(state, samples)``: the samples stacked along the step axis (numpy; with
          replicas ``[R, samples, ...]``), or None when nothing is sampled.

        Raises:
          ChunkBlowUp: non-finite state or a too-large move; the run's state is then the
            last good chunk start (the caller's ``state`` for the first chunk).
          RuntimeError: a list that still overflows after repeated re-allocation.
          ValueError: a re-allocation past the physical ceiling.
        """
        collected = []
        done = 0
        self.stats.last_max_move = 0.0
        axis = 0 if self.replicas is None else 1
        while done < n_steps:
            length = min(self.chunk_steps, n_steps - done)
            for _ in range(_MAX_REALLOCATIONS_PER_CHUNK + 1):
                new_state, report = self._chunk(params, state, length)
                self._check_blowup(state, report, length)
                if self.sim.boundary is not None and self._open_overflow(new_state):
                    state = self.grow(state, new_state.open)
                    continue
                if not np.any(np.asarray(report.overflow)):
                    break
                state = self.reallocate(state, max(1, 2 * self.stats.extra_capacity))
            else:
                raise RuntimeError(f"neighbor list still overflows after "
                                   f"{_MAX_REALLOCATIONS_PER_CHUNK} re-allocations")
            state = new_state
            self.stats.last_max_move = max(self.stats.last_max_move,
                                           float(np.max(np.asarray(report.max_move))))
            if report.samples is not None:
                collected.append(jax.tree_util.tree_map(np.asarray, report.samples))
            done += length
            self.stats.steps += length
            self.stats.chunks += 1
            self.stats.rebuilds += int(np.sum(np.asarray(report.rebuilds)))
        if not collected:
            return state, None
        return state, jax.tree_util.tree_map(lambda *x: np.concatenate(x, axis=axis),
                                             *collected)

    def locate_blowup(self, params: Params, state: State, n_steps: int, why: str,
                      replica_: int | None = None) -> BlowUp:
        """Replay ``n_steps`` from the good ``state`` one step at a time and name the
        first step with a non-finite bead or a move above ``max_step_displacement``
        (exact: the run is a function of the step). Returns the `BlowUp` to raise."""
        if self.replicas is not None:
            r = 0 if replica_ is None else int(replica_)
            params, state = replica(params, r), replica(state, r)
        if self._one_step is None:
            self._one_step = jax.jit(self.sim.step_fn)
        limit = self.max_step_displacement
        box = np.asarray(self.sim.box, float)
        step, beads = int(state.step) + n_steps, np.zeros(0, int)
        for _ in range(n_steps):
            before = np.asarray(state.positions)
            state = self._one_step(params, state)
            after = np.asarray(state.positions)
            moved = after - before
            moved = np.linalg.norm(minimum_image(moved, box), axis=1)
            bad = ~np.isfinite(after).all(1) | ~np.isfinite(
                np.asarray(state.velocities)).all(1)
            if limit is not None:
                bad |= ~(moved <= limit)
            if bad.any():
                step, beads = int(state.step), np.flatnonzero(bad)
                break
        names = np.asarray(self.sim.species_names)[
            self.sim.species_host[beads]] if len(beads) and self.sim.species_host is not None \
            else ["bead"] * len(beads)
        listed = ", ".join(f"{b} ({n})" for b, n in list(zip(beads, names))[:10])
        more = f" and {len(beads) - 10} more" if len(beads) > 10 else ""
        tag = "" if replica_ is None else f" in replica {replica_}"
        moved_text = f" or moved more than {limit:g} r_c in one step" if limit else ""
        return BlowUp(f"blow-up at step {step}{tag}: {why}; beads {listed}{more} "
                      f"(non-finite{moved_text}); reduce run.dt or check the loads",
                      step, beads, replica_)
