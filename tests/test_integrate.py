"""Tests of the modified velocity-Verlet step (dpdjax.integrate, SI S81-S84)."""

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import integrate


def _damped_spring(positions, velocities, step, aux):
    # a velocity-dependent force, so that lambda of S82 matters
    return -2.0 * positions - 0.7 * velocities + 0.1 * step


def test_one_step_is_equations_s81_to_s84():
    x = jnp.array([[0.3, -0.2, 1.0], [0.1, 0.5, -0.4]])
    v = jnp.array([[1.0, 0.0, -0.5], [0.2, -0.3, 0.4]])
    m = jnp.array([1.0, 2.5])
    dt, lam = 0.05, 0.65
    state = integrate.init_state(x, v, _damped_spring, seed=3, step=4)
    new, _ = integrate.modified_velocity_verlet_step(state, None, _damped_spring, m, dt,
                                                     lam=lam)
    f0 = _damped_spring(x, v, 4, None)
    x1 = x + dt * v + dt**2 / (2 * m[:, None]) * f0                 # S81
    v_tilde = v + lam * dt / m[:, None] * f0                         # S82
    f1 = _damped_spring(x1, v_tilde, 5, None)                        # S83
    v1 = v + dt / (2 * m[:, None]) * (f0 + f1)                       # S84
    # the same float64 operations in a different grouping: a few ulp
    np.testing.assert_allclose(new.positions, x1, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(new.velocities, v1, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(new.forces, f1, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(new.displacement, x1 - x, rtol=1e-13, atol=1e-15)
    assert int(new.step) == 5 and int(new.seed) == 3


def test_prepare_fn_runs_between_position_and_force_update():
    seen = []

    def prepare(positions, aux):
        return aux + 1

    def force(positions, velocities, step, aux):
        seen.append(aux)
        return jnp.zeros_like(positions)

    state = integrate.init_state(jnp.zeros((1, 3)), jnp.ones((1, 3)), force, aux=0)
    new, aux = integrate.modified_velocity_verlet_step(state, 0, force, jnp.ones(1), 0.1,
                                                       prepare_fn=prepare)
    assert aux == 1 and seen[-1] == 1


def test_periodic_shift_wraps_and_displacement_stays_unwrapped():
    box = jnp.array([2.0, 2.0, 2.0])
    zero = lambda x, v, s, a: jnp.zeros_like(x)  # noqa: E731
    state = integrate.init_state(jnp.array([[1.9, 0.1, 1.0]]), jnp.array([[1.0, -1.0, 0.0]]),
                                 zero)
    for _ in range(3):
        state, _ = integrate.modified_velocity_verlet_step(
            state, None, zero, jnp.ones(1), 0.1, shift_fn=integrate.periodic_shift(box))
    np.testing.assert_allclose(state.positions, [[0.2, 1.8, 1.0]], atol=1e-12)
    np.testing.assert_allclose(state.displacement, [[0.3, -0.3, 0.0]], atol=1e-12)


def test_harmonic_energy_is_conserved_without_friction():
    # Without velocity dependence S81-S84 is velocity Verlet: symplectic, so the energy
    # error stays bounded at O(dt^2) (here ~ (omega dt)^2 / 8 ~ 1e-4) over 10^4 steps.
    k = 3.0
    force = lambda x, v, s, a: -k * x  # noqa: E731
    x0 = jnp.array([[1.0, 0.0, 0.0]])
    state = integrate.init_state(x0, jnp.zeros_like(x0), force)
    step = jax.jit(lambda s: integrate.modified_velocity_verlet_step(s, None, force,
                                                                     jnp.ones(1), 0.02)[0])
    state = jax.lax.fori_loop(0, 10_000, lambda i, s: step(s), state)
    energy = 0.5 * jnp.sum(state.velocities**2) + 0.5 * k * jnp.sum(state.positions**2)
    assert abs(float(energy) - 1.5) / 1.5 < 3e-4


def test_sum_forces_adds_terms():
    a = lambda x, v, s, aux: x  # noqa: E731
    b = lambda x, v, s, aux: 2 * v  # noqa: E731
    total = integrate.sum_forces(a, b)
    x, v = jnp.ones((2, 3)), jnp.full((2, 3), 0.5)
    np.testing.assert_array_equal(total(x, v, 0, None), 2 * jnp.ones((2, 3)))
