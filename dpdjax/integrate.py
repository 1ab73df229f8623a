"""Modified velocity-Verlet integrator of DPD (SI S4.2, Eqs. S81-S84; Groot & Warren 1997).

One step from ``t`` to ``t + dt``, for every bead k:

    r_k(t+dt)  = r_k(t) + dt v_k(t) + dt^2 / (2 m_k) f_k(t)                 (S81)
    v~_k(t+dt) = v_k(t) + lambda dt / m_k f_k(t)                            (S82)
    f_k(t+dt)  = f_k(r(t+dt), v~(t+dt))                                     (S83)
    v_k(t+dt)  = v_k(t) + dt / (2 m_k) (f_k(t) + f_k(t+dt))                 (S84)

with ``lambda = 1/2`` by default. The forces are a function argument, so any number of
force terms (DPD pairs, membrane energies, protocol loads) enter the same step:

    force_fn(positions, velocities, step, aux) -> forces      # [N, 3]

``aux`` is whatever the forces need that changes along the run (e.g. a neighbor list);
``prepare_fn(positions, aux) -> aux`` refreshes it between S81 and S83 (the neighbor-list
update). `sum_forces` adds force terms that share one ``aux``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

__all__ = [
    "DEFAULT_LAMBDA",
    "MDState",
    "ForceFn",
    "init_state",
    "sum_forces",
    "free_shift",
    "periodic_shift",
    "modified_velocity_verlet_step",
]

# Groot & Warren (1997): lambda = 1/2 is plain velocity Verlet for the velocity-dependent
# DPD forces; the SI uses it (S4.2). lambda ~ 0.65 reduces the temperature error at large dt.
DEFAULT_LAMBDA = 0.5

ForceFn = Callable[[jax.Array, jax.Array, jax.Array, Any], jax.Array]
PrepareFn = Callable[[jax.Array, Any], Any]
ShiftFn = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class MDState:
    """Dynamic state of a run (a pytree).

    Attributes:
      positions: ``[N, 3]`` positions (wrapped into the box by a periodic shift).
      velocities: ``[N, 3]`` velocities at ``step``.
      forces: ``[N, 3]`` total forces at ``step`` (``f(t)`` of S81, S82, S84).
      displacement: ``[N, 3]`` unwrapped displacement accumulated since the start (MSD).
      step: ``[]`` int32 step counter; the state is at time ``step * dt``.
      seed: ``[]`` uint32 run seed (keys the pair noise).
      fast_forces: ``[N, 3]`` the inner (fast) part of ``forces`` in a multiple-time-step
        run (`dpdjax.simulate`; velocity-dependent and stochastic, so carried, not
        recomputed); None in a single-step run.
    """

    positions: jax.Array
    velocities: jax.Array
    forces: jax.Array
    displacement: jax.Array
    step: jax.Array
    seed: jax.Array
    fast_forces: jax.Array | None = None


jax.tree_util.register_dataclass(
    MDState,
    data_fields=["positions", "velocities", "forces", "displacement", "step", "seed",
                 "fast_forces"],
    meta_fields=[],
)


def free_shift(positions: jax.Array, delta: jax.Array) -> jax.Array:
    """``positions + delta`` (no boundaries)."""
    return positions + delta


def periodic_shift(box: jax.Array) -> ShiftFn:
    """A shift that wraps positions into ``[0, box)`` (orthorhombic periodic box)."""

    def shift(positions: jax.Array, delta: jax.Array) -> jax.Array:
        return jnp.mod(positions + delta, jnp.asarray(box, positions.dtype))

    return shift


def sum_forces(*force_fns: ForceFn) -> ForceFn:
    """One `ForceFn` that returns the sum of several force terms sharing ``aux``."""

    def total(positions, velocities, step, aux):
        out = force_fns[0](positions, velocities, step, aux)
        for fn in force_fns[1:]:
            out = out + fn(positions, velocities, step, aux)
        return out

    return total


def init_state(
    positions: jax.Array,
    velocities: jax.Array,
    force_fn: ForceFn,
    aux: Any = None,
    seed: int | jax.Array = 0,
    step: int | jax.Array = 0,
) -> MDState:
    """An `MDState` with the forces ``f(t_0)`` evaluated at the given positions/velocities."""
    step = jnp.asarray(step, jnp.int32)
    forces = force_fn(positions, velocities, step, aux)
    return MDState(positions, velocities, forces, jnp.zeros_like(positions), step,
                   jnp.asarray(seed, jnp.uint32))


def modified_velocity_verlet_step(
    state: MDState,
    aux: Any,
    force_fn: ForceFn,
    masses: jax.Array,
    dt: float | jax.Array,
    shift_fn: ShiftFn = free_shift,
    lam: float | jax.Array = DEFAULT_LAMBDA,
    prepare_fn: PrepareFn | None = None,
) -> tuple[MDState, Any]:
    """One step S81-S84.

    Args:
      state: the state at ``t``.
      aux: auxiliary data for ``force_fn`` (e.g. a neighbor list), or None.
      force_fn: ``(positions, velocities, step, aux) -> [N, 3]`` total force.
      masses: ``[N]`` bead masses.
      dt: time step.
      shift_fn: ``(positions, delta) -> positions``, e.g. `periodic_shift`.
      lam: ``lambda`` of S82.
      prepare_fn: ``(new_positions, aux) -> aux`` run after S81, before S83.

    Returns:
      ``(state at t + dt, aux)``.
    """
    dtype = state.positions.dtype
    dt = jnp.asarray(dt, dtype)
    inv_mass = (1.0 / jnp.asarray(masses, dtype))[:, None]
    acceleration = state.forces * inv_mass
    delta = dt * state.velocities + (0.5 * dt * dt) * acceleration                 # S81
    positions = shift_fn(state.positions, delta)
    predicted_velocities = state.velocities + (jnp.asarray(lam, dtype) * dt) * acceleration  # S82
    if prepare_fn is not None:
        aux = prepare_fn(positions, aux)
    step = state.step + 1
    forces = force_fn(positions, predicted_velocities, step, aux)                   # S83
    velocities = state.velocities + (0.5 * dt) * (state.forces + forces) * inv_mass  # S84
    return MDState(positions, velocities, forces, state.displacement + delta, step,
                   state.seed), aux
