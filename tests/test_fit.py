"""Inverse fitting (dpdjax.fit, dpdjax.fit_cases): gradients and recovery of known values."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from dpdjax import fit, fit_cases
from dpdjax.membrane import MembraneParams

SHEET_TARGETS = {"E_t": 50.0, "E_l": 250.0, "nu_lt": 0.8, "G": 5.7}   # SI S3.1


def _richardson(f, p, h):
    """Central difference of f at p with relative step h, Richardson-extrapolated:
    truncation O(h^4) instead of O(h^2)."""
    d1 = (f(p * (1 + h)) - f(p * (1 - h))) / (2 * h * p)
    d2 = (f(p * (1 + 2 * h)) - f(p * (1 - 2 * h))) / (4 * h * p)
    return (4 * d1 - d2) / 3


def test_adjoint_gradient_of_toy_equilibrium():
    # E = sum k4 x^4/4 + k2 x^2/2 - b x has a unique minimum; the adjoint gradient of
    # L(x*) must equal the derivative of L along the solution branch. The branch is
    # solved here in closed form (Newton to machine precision), so FD error is the
    # truncation of the Richardson formula (~h^4 ~ 1e-8 relative): tolerance 1e-7.
    b = jnp.linspace(0.5, 2.0, 5)

    def energy(x, th):
        return jnp.sum(th["k4"] * x**4 / 4 + th["k2"] * x**2 / 2 - b * x)

    def solve(th):
        x = jnp.ones(5)
        for _ in range(60):
            x = x - (th["k4"] * x**3 + th["k2"] * x - b) / (3 * th["k4"] * x**2 + th["k2"])
        return x

    def loss(x, th):
        return jnp.sum(x**2) + 0.1 * th["k2"]

    theta = {"k4": 1.3, "k2": 0.7}
    value, grad = fit.equilibrium_gradient(energy, loss, solve(theta), theta)
    for key in theta:
        def along(p, key=key):
            th = dict(theta, **{key: p})
            return float(loss(solve(th), th))
        assert float(grad[key]) == pytest.approx(_richardson(along, theta[key], 1e-2),
                                                 rel=1e-7)


def test_checkpointed_rollout_gives_the_plain_gradient():
    def step(c):
        return 0.99 * c + 0.01 * jnp.sin(3.0 * c)

    x0 = jnp.array([0.3, 1.0, -2.0])
    plain = jax.grad(lambda c: jnp.sum(fit.checkpointed_rollout(step, c, 400, chunk=400)))(x0)
    ckpt = jax.grad(lambda c: jnp.sum(fit.checkpointed_rollout(step, c, 400)))(x0)
    # Same arithmetic in a different order of recomputation: equal to round-off.
    np.testing.assert_allclose(ckpt, plain, rtol=1e-13)
    with pytest.raises(ValueError, match="multiple of chunk"):
        fit.checkpointed_rollout(step, x0, 10, chunk=3)


@functools.cache
def _sheet_case(strain, size=(8.0, 4.0)):
    return fit_cases.SheetCase(SHEET_TARGETS, strain=strain, size=size)


@pytest.mark.slow
def test_sheet_loss_gradient_matches_finite_differences():
    """Adjoint gradient of the S3.1 loss vs Richardson central differences of the loss.

    At strain 1e-2 (the measurement is then nonlinear, which a gradient check does not
    mind) the equilibria are solved to 1e-9 of the load, so the loss carries ~1e-9 of
    noise and the FD with relative step 1e-2 ~1e-8 of noise and h^4 truncation:
    tolerance 1e-6 of the gradient norm (per-component relative errors of the small
    components would measure the noise, not the gradient).
    """
    case = _sheet_case(1e-2, size=(4.0, 2.0))
    truth = fit_cases.sheet_moduli_for(SHEET_TARGETS)
    start = {k: v * f for (k, v), f in zip(truth.items(), (1.3, 0.7, 1.3, 0.7))}
    _, grad = case.value_and_grad(start)
    norm = math.sqrt(sum(g * g for g in grad.values()))
    for key in start:
        def along(p, key=key):
            return case.value_and_grad(dict(start, **{key: p}))[0]
        fd = _richardson(along, start[key], 1e-2)
        assert abs(grad[key] - fd) < 1e-6 * norm, (key, grad[key], fd)


@pytest.mark.slow
def test_sheet_fit_recovers_moduli():
    """Start 30% off, recover (K_a, mu, mu_L, c) of S24-S27 to 0.5% (issue target).

    The discrete sheet is measured at strain 1e-3, where the nonlinearity of S9/S14
    shifts the optimum by O(1e-3) from the continuum values: 0.5% is the physical
    tolerance, and the loss itself must drop by > 1e8 (a real optimum).
    """
    case = _sheet_case(1e-3)
    truth = fit_cases.sheet_moduli_for(SHEET_TARGETS)
    start = {k: v * f for (k, v), f in zip(truth.items(), (1.3, 0.7, 1.3, 0.7))}
    first, _ = case.value_and_grad(start)
    result = fit.minimize(case.value_and_grad, start, log_space=list(start), progress=None)
    assert result.loss < 1e-8 * first
    for key, value in truth.items():
        assert result.params[key] == pytest.approx(value, rel=5e-3), key


@functools.cache
def _dynamic_case():
    base = MembraneParams(area_modulus=100.0, shear_modulus=50.0, bending=20.0)
    case = fit_cases.DynamicShellCase(base, level=1, n_steps=1000, record_every=20)
    case.set_target({"area_modulus": 100.0})
    return case


def test_dynamic_gradient_through_1000_steps_matches_finite_differences():
    # Reverse mode through 1,000 checkpointed S81-S84 steps in float64; the loss is a
    # smooth deterministic function of K_a, so Richardson FD with h = 1e-3 is accurate
    # to ~1e-10 relative: tolerance 1e-6.
    case = _dynamic_case()
    loss, grad = case.value_and_grad({"area_modulus": 70.0})
    fd = _richardson(lambda p: case.value_and_grad({"area_modulus": p})[0], 70.0, 1e-3)
    assert grad["area_modulus"] == pytest.approx(fd, rel=1e-6)
    # and without checkpointing the gradient is the same to round-off
    plain = fit_cases.DynamicShellCase(case.base, level=1, n_steps=1000, record_every=20,
                                       checkpoint=False, target=case.target)
    assert plain.value_and_grad({"area_modulus": 70.0})[1]["area_modulus"] == pytest.approx(
        grad["area_modulus"], rel=1e-12)


def test_dynamic_fit_recovers_area_modulus():
    result = fit.minimize(_dynamic_case().value_and_grad, {"area_modulus": 70.0},
                          log_space=["area_modulus"], progress=None)
    # Noise-free synthetic target: the optimum is exact; 1e-6 allows for the optimiser's
    # stopping rule on a loss that is ~(dK/K)^2 near the optimum.
    assert result.params["area_modulus"] == pytest.approx(100.0, rel=1e-6)
    assert result.converged


def test_minimize_rejects_bad_bounds_and_keeps_best_on_nan(tmp_path):
    with pytest.raises(ValueError, match="outside its bounds"):
        fit.minimize(lambda p: (0.0, {"a": 0.0}), {"a": 5.0}, bounds={"a": (0.0, 1.0)})
    with pytest.raises(ValueError, match="log-space"):
        fit.minimize(lambda p: (0.0, {"a": 0.0}), {"a": -1.0}, log_space=["a"])

    def blows_up(p):   # a parabola that turns NaN past a = 2
        a = p["a"]
        return (float("nan"), {"a": 0.0}) if a > 2.0 else ((a - 3.0) ** 2, {"a": 2 * (a - 3.0)})

    result = fit.minimize(blows_up, {"a": 0.0}, progress=None,
                          checkpoint_path=tmp_path / "best.json")
    assert not result.converged and "nan" in result.message.lower()
    assert result.params["a"] <= 2.0 and math.isfinite(result.loss)
    assert (tmp_path / "best.json").exists()


@pytest.mark.parametrize("text, message", [
    ('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\n[start]\narea_modulus = 1.0\n'
     '[oops]\n', "unknown section"),
    ('[fit]\ncase = "rbc"\nfree = ["area_modulus"]\n', "fit.case"),
    ('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\n', "start values missing"),
    ('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\nspeed = 1\n', "unknown key"),
    ('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\n[start]\nKa = 1.0\n',
     "not a membrane parameter"),
    ('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\n[start]\narea_modulus = 1.0\n'
     '[bounds]\narea_modulus = [5.0, 2.0]\n', "low < high"),
])
def test_fit_config_errors(tmp_path, text, message):
    from dpdjax.commands.fit import FitConfigError, load_fit_config
    path = tmp_path / "fit.toml"
    path.write_text(text)
    with pytest.raises(FitConfigError, match=message):
        load_fit_config(path)


def test_fit_rejects_unstable_targets(tmp_path):
    # Targets no stable material satisfies (|nu_lt| > sqrt(E_l/E_t)): clear message.
    from dpdjax.commands.fit import build_case, load_fit_config
    path = tmp_path / "fit.toml"
    path.write_text('[fit]\ncase = "sheet"\nfree = ["area_modulus"]\n[start]\n'
                    'area_modulus = 50.0\n[targets]\nE_t = 250.0\nE_l = 50.0\n'
                    'nu_lt = 0.8\nG = 5.7\n')
    with pytest.raises(ValueError, match="nu_lt"):
        build_case(load_fit_config(path))


@pytest.mark.slow
def test_gas_vesicle_gradient_matches_finite_differences():
    """GV stretching + torsion loss (S74, Fig. S7) in the GV unit set: adjoint vs FD.

    Table S3 moduli are ~1e4-1e5, the equilibria are solved to 1e-9 of the load;
    Richardson FD with h = 1e-3: tolerance 1e-6 of the gradient norm.
    """
    from dpdjax import elastic, units
    table = units.gv_parameters()
    base = MembraneParams(**{k: table[k].model for k in (
        "area_modulus", "shear_modulus", "longitudinal_shear", "anisotropic_stiffness",
        "bending")})
    _, el, _, g = (float(v) for v in elastic.orthotropic_constants(
        base.area_modulus, base.shear_modulus, base.longitudinal_shear,
        base.anisotropic_stiffness))
    case = fit_cases.GasVesicleCase({"E_l": el, "G": g}, base, edge_length=0.8)
    start = {"longitudinal_shear": 1.3 * base.longitudinal_shear,
             "anisotropic_stiffness": 0.7 * base.anisotropic_stiffness}
    _, grad = case.value_and_grad(start)
    norm = math.sqrt(sum(v * v for v in grad.values()))
    for key in start:
        fd = _richardson(lambda p: case.value_and_grad(dict(start, **{key: p}))[0],
                         start[key], 1e-3)
        assert abs(grad[key] - fd) < 1e-6 * norm, (key, grad[key], fd)


def test_fit_refuses_to_overwrite_without_force(tmp_path):
    from dpdjax.commands.fit import FitConfigError, run_fit
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "result.json").write_text("{}")
    config = tmp_path / "fit.toml"
    config.write_text('[fit]\ncase = "dynamic"\nfree = ["area_modulus"]\n'
                      f'out = "{tmp_path / "out"}"\n[start]\narea_modulus = 70.0\n')
    with pytest.raises(FitConfigError, match="exists"):
        run_fit(config)


def test_dynamic_target_can_change_after_first_evaluation():
    # The target is an argument of the compiled loss, not a constant baked in at the
    # first trace: a new target gives the new loss (here: zero at the new truth).
    case = _dynamic_case()
    base_target = case.target
    try:
        case.set_target({"area_modulus": 80.0})
        assert case.value_and_grad({"area_modulus": 80.0})[0] < 1e-28
    finally:
        case.target = base_target
