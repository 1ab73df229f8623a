"""Loads (dpdjax.protocols): pressure schedule, equation of state, vertex forces, force
schedules. Direct unit tests, no simulation; a few seconds.

Tolerances: the quantities are closed-form functions of their inputs, so the checks are
at round-off (1e-12 relative in float64, a few ulp of the sums involved) unless stated.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import protocols
from dpdjax.dpd import make_parameters
from dpdjax.mesh import icosphere
from dpdjax.simulate import cast_params

ROUND_OFF = 1e-12   # float64 sums of O(100) terms of O(1): a few hundred ulp at most


# ------------------------------------------------------------------ pressure (S4.4)
def test_groot_warren_equation_of_state():
    # p = rho k_BT + alpha a rho^2, alpha = 0.101 (Groot & Warren 1997, main text Eq. 5):
    # at a = 25, rho = 3, k_BT = 1 that is 3 + 0.101 x 25 x 9 = 25.725
    assert protocols.GROOT_WARREN_ALPHA == 0.101
    assert float(protocols.eos_pressure(25.0, 3.0)) == pytest.approx(25.725, rel=ROUND_OFF)
    for a, rho, kT in ((40.0, 3.0, 1.0), (80.0, 4.0, 0.5), (25.0, 3.0, 2.0)):
        expected = rho * kT + 0.101 * a * rho**2
        assert float(protocols.eos_pressure(a, rho, kT)) == pytest.approx(expected,
                                                                          rel=ROUND_OFF)


def test_pressure_schedule_values():
    ramp = protocols.PressureSchedule("ramp", a_start=25.0, a_end=65.0, t_start=1.0,
                                      t_end=3.0)
    # constant before t_start, linear between, constant after t_end
    for t, a in ((0.0, 25.0), (1.0, 25.0), (1.5, 35.0), (2.0, 45.0), (3.0, 65.0),
                 (10.0, 65.0)):
        assert float(ramp.a_ww(t)) == pytest.approx(a, rel=ROUND_OFF), t
    step = protocols.PressureSchedule("step", a_start=25.0, a_end=40.0, t_start=2.0)
    assert float(step.a_ww(1.999)) == 25.0 and float(step.a_ww(2.0)) == 40.0
    sine = protocols.PressureSchedule("sinusoid", a_start=25.0, amplitude=5.0, period=0.4,
                                      t_start=1.0)
    for t, a in ((0.5, 25.0), (1.0, 25.0), (1.1, 30.0), (1.2, 25.0), (1.3, 20.0)):
        # the sine's zeros are round-off of 2 pi (t - t_start) / period, ~1e-15 x 25
        assert float(sine.a_ww(t)) == pytest.approx(a, rel=ROUND_OFF, abs=1e-12), t


def test_pressure_schedule_at_step_sets_a_ww_only():
    params = make_parameters({"water": 1.0, "gas": 1.0}, conservative=25.0)
    ramp = protocols.PressureSchedule("ramp", a_start=25.0, a_end=65.0, t_start=0.0,
                                      t_end=1.0)
    loaded = ramp.at_step(params, 250, 1e-3)          # t = 0.25 tau: a_ww = 35
    w, g = params.index("water"), params.index("gas")
    table = np.asarray(loaded.conservative)
    assert table[w, w] == pytest.approx(35.0, rel=ROUND_OFF)
    assert table[w, g] == table[g, w] == table[g, g] == 25.0
    # under jit with a traced step: the same value (the compiled step's path)
    traced = jax.jit(lambda s: ramp.at_step(params, s, 1e-3).conservative[w, w])(250)
    assert float(traced) == pytest.approx(35.0, rel=ROUND_OFF)


# ------------------------------------------------------------------ vertex loads
@pytest.fixture(scope="module")
def sphere():
    mesh = icosphere(4.0, 2)
    bottom, top = protocols.pole_groups(mesh.vertices, (0.0, 0.0, 1.0), 0.05)
    return mesh, bottom, top


def test_pole_groups_are_the_extreme_fractions(sphere):
    mesh, bottom, top = sphere
    z = mesh.vertices[:, 2]
    k = round(0.05 * mesh.n_vertices)
    assert len(bottom) == len(top) == k
    assert z[bottom].max() < np.sort(z)[k] + 1e-12 and z[top].min() > np.sort(z)[-k - 1] - 1e-12
    assert not set(bottom) & set(top)


def test_tweezers_forces_sum_to_plus_minus_f(sphere):
    mesh, bottom, top = sphere
    axis = np.array([0.0, 0.0, 2.0])           # normalised by the load
    load = protocols.Tweezers(tuple(bottom), tuple(top), 30.0, axis)
    x = jnp.asarray(mesh.vertices)
    f = np.asarray(load.forces(x, 0))
    np.testing.assert_allclose(f[top].sum(0), [0.0, 0.0, 30.0], rtol=ROUND_OFF,
                               atol=ROUND_OFF)
    np.testing.assert_allclose(f[bottom].sum(0), [0.0, 0.0, -30.0], rtol=ROUND_OFF,
                               atol=ROUND_OFF)
    np.testing.assert_allclose(f.sum(0), 0.0, atol=ROUND_OFF)
    # equal shares, nothing on the other vertices
    np.testing.assert_allclose(f[top, 2], 30.0 / len(top), rtol=ROUND_OFF)
    others = np.setdiff1d(np.arange(mesh.n_vertices), np.concatenate([bottom, top]))
    assert np.all(f[others] == 0.0)
    distance = mesh.vertices[top, 2].mean() - mesh.vertices[bottom, 2].mean()
    assert float(load.observe(x)["pole_distance"]) == pytest.approx(distance, rel=ROUND_OFF)


def test_constant_force_spreads_its_total(sphere):
    mesh, _, top = sphere
    load = protocols.ConstantForce(tuple(top), np.array([1.0, -2.0, 3.0]))
    f = np.asarray(load.forces(jnp.asarray(mesh.vertices), 0))
    np.testing.assert_allclose(f.sum(0), [1.0, -2.0, 3.0], rtol=ROUND_OFF)
    np.testing.assert_allclose(f[top], np.tile([1.0, -2.0, 3.0], (len(top), 1)) / len(top),
                               rtol=ROUND_OFF)
    assert load.observe(jnp.asarray(mesh.vertices)) == {}


def test_torsion_is_a_pure_couple(sphere):
    mesh, bottom, top = sphere
    X = mesh.vertices
    load = protocols.Torsion(tuple(bottom), tuple(top), X, 0.2, 50.0, np.array([0, 0, 1.0]))
    # any configuration: the springs pull each end towards a rigidly rotated copy of its
    # reference about the end's own centroid, so their net force on each end is zero
    rng = np.random.default_rng(0)
    x = jnp.asarray(X + 0.05 * rng.normal(size=X.shape))
    f = np.asarray(load.forces(x, 0))
    scale = 50.0 * 0.2 * 4.0 * len(top)        # k theta R per vertex, summed
    for group in (bottom, top):
        np.testing.assert_allclose(f[group].sum(0), 0.0, atol=ROUND_OFF * scale)
    # at the stress-free shape each spring pulls a vertex at arm rho (from its end's
    # centroid) to R(+-theta/2) rho: torque k (R rho - rho) x rho . z = +-k sin(theta/2)
    # |rho_perp|^2: T_top = k sin(theta/2) sum_top |rho_perp|^2, T_bottom the same with
    # a minus sign over the bottom (exact; 1e-10: round-off of ~30-term sums, with room)
    torque = {k: float(v) for k, v in load.observe(jnp.asarray(X)).items()}
    for name, group, sign in (("torque_top", top, 1.0), ("torque_bottom", bottom, -1.0)):
        rho = X[group, :2] - X[group, :2].mean(0)
        expected = sign * 50.0 * math.sin(0.1) * np.sum(rho**2)
        assert torque[name] == pytest.approx(expected, rel=1e-10), name
    # untwisted: no force at the reference shape
    flat = protocols.Torsion(tuple(bottom), tuple(top), X, 0.0, 50.0, np.array([0, 0, 1.0]))
    np.testing.assert_allclose(np.asarray(flat.forces(jnp.asarray(X), 0)), 0.0,
                               atol=ROUND_OFF * 50.0)


# ------------------------------------------------------------------ force schedules
SCHEDULE = protocols.ForceSchedule((0.0, 0.5, 1.0), ((100, 200), (300, 400)))


@pytest.mark.parametrize("step,expected", [
    (0, 0.0), (100, 0.0), (150, 0.25), (200, 0.5), (250, 0.5),
    (325, 0.5 + 0.5 * (1 - math.cos(math.pi / 4)) / 2), (400, 1.0), (10**6, 1.0)])
def test_smooth_force_schedule_values(step, expected):
    # m = l0 + sum_k (l_k - l_{k-1}) (1 - cos(pi u_k)) / 2, held between the ramps
    assert float(SCHEDULE.at(step)) == pytest.approx(expected, rel=ROUND_OFF, abs=ROUND_OFF)


def test_linear_force_schedule_values():
    linear = protocols.ForceSchedule((1.0, 3.0), ((10, 20),), "linear")
    for step, expected in ((0, 1.0), (12, 1.4), (15, 2.0), (20, 3.0), (99, 3.0)):
        assert float(linear.at(step)) == pytest.approx(expected, rel=ROUND_OFF)


def test_force_schedule_refuses_bad_ramps():
    with pytest.raises(ValueError, match="one ramp between two levels"):
        protocols.ForceSchedule((0.0, 1.0), ())
    with pytest.raises(ValueError, match="not overlapping"):
        protocols.ForceSchedule((0.0, 1.0, 2.0), ((0, 10), (5, 20)))
    with pytest.raises(ValueError, match="allowed: smooth, linear"):
        protocols.ForceSchedule((0.0, 1.0), ((0, 10),), "cubic")


def test_scheduled_tweezers_follow_the_schedule(sphere):
    mesh, bottom, top = sphere
    tweezers = protocols.Tweezers(tuple(bottom), tuple(top), 40.0, np.array([0, 0, 1.0]))
    load = protocols.ScheduledLoad(tweezers, SCHEDULE)
    x = jnp.asarray(mesh.vertices)

    def pull(load, step):
        return jnp.sum(load.forces(x, step)[jnp.asarray(top), 2])

    compiled = jax.jit(pull)               # the step traced, as in the compiled chunk
    for step in (0, 150, 250, 325, 400):
        expected = 40.0 * float(SCHEDULE.at(step))
        assert float(compiled(load, step)) == pytest.approx(expected, rel=ROUND_OFF,
                                                            abs=ROUND_OFF)
        np.testing.assert_allclose(np.asarray(load.forces(x, step)).sum(0), 0.0,
                                   atol=ROUND_OFF * 40.0)
    assert load.observe(x) == tweezers.observe(x)
    # the levels are leaves: at step 150 (half-way up the first ramp) d(pull)/d(levels)
    # = F (s(1/2), 1 - s(1/2), 0) = F (0.5, 0.5, 0)
    grad = jax.grad(pull)(load, 150)
    np.testing.assert_allclose([float(g) for g in grad.schedule.levels], [20.0, 20.0, 0.0],
                               rtol=ROUND_OFF, atol=ROUND_OFF)
    assert float(grad.load.force) == pytest.approx(float(SCHEDULE.at(150)), rel=ROUND_OFF)
    # cast with the run's parameters (float32 runs): the forces follow the dtype
    single = cast_params(load, jnp.float32)
    assert single.forces(x.astype(jnp.float32), 150).dtype == jnp.float32


def test_scheduled_load_refuses_torsion(sphere):
    mesh, bottom, top = sphere
    torsion = protocols.Torsion(tuple(bottom), tuple(top), mesh.vertices, 0.1, 1.0,
                                np.array([0, 0, 1.0]))
    with pytest.raises(TypeError, match="allowed: Tweezers, ConstantForce"):
        protocols.ScheduledLoad(torsion, SCHEDULE)
