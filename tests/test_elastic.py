"""Engineering constants <-> moduli (S18-S31) checked against the S13 tensor itself."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import elastic

RNG = np.random.default_rng(20261213)


def _random_orthotropic(n):
    """Random stable (E_t, E_l, nu_lt, G): |nu_lt| < sqrt(E_l/E_t) with a 5% margin."""
    et = RNG.uniform(1.0, 300.0, n)
    el = RNG.uniform(1.0, 300.0, n)
    nu = RNG.uniform(-0.95, 0.95, n) * np.sqrt(el / et)
    g = RNG.uniform(0.5, 100.0, n)
    return et, el, nu, g


def test_orthotropic_round_trip_random():
    # Round trip is algebraic; the only error is float64 rounding of a few operations
    # (condition number grows as nu_lt^2 E_t -> E_l, kept 10% away): 1e-12 relative.
    constants = _random_orthotropic(2000)
    back = elastic.orthotropic_constants(*elastic.orthotropic_moduli(*constants))
    for a, b in zip(constants, back):
        np.testing.assert_allclose(np.asarray(b), a, rtol=1e-12)


def test_orthotropic_moduli_round_trip_random():
    # moduli -> constants -> moduli, starting from moduli of random stable materials.
    # c (S27) is a difference of terms of size ~E and can pass through zero, so its
    # error is relative to the size of those terms, not to c: 1e-12 of max|modulus|.
    moduli = elastic.orthotropic_moduli(*_random_orthotropic(2000))
    back = elastic.orthotropic_moduli(*elastic.orthotropic_constants(*moduli))
    scale = np.max(np.abs(np.stack(moduli)), axis=0)
    for a, b in zip(moduli, back):
        np.testing.assert_array_less(np.abs(np.asarray(b) - np.asarray(a)), 1e-12 * scale)


def test_isotropic_round_trip_random():
    e = RNG.uniform(0.1, 1e6, 2000)
    nu = RNG.uniform(-0.99, 0.99, 2000)
    e2, nu2 = elastic.isotropic_constants(*elastic.isotropic_moduli(e, nu))
    np.testing.assert_allclose(np.asarray(e2), e, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(nu2), nu, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("trial", range(20))
def test_constants_against_inverse_of_s13_tensor(trial):
    """Compliance of the S13 tensor (m = e_x) gives back the engineering constants.

    Derived independently of S24-S31: invert the 3x3 Voigt stiffness, read E_l = 1/S11,
    E_t = 1/S22, nu_lt = -S12/S11 (= -eps_yy/eps_xx under sigma_xx), G = 1/S66.
    Tolerance 1e-10: one 3x3 inverse in float64 on well-conditioned inputs.
    """
    et, el, nu, g = (float(v[0]) for v in _random_orthotropic(1))
    ka, mu, mul, c = elastic.orthotropic_moduli(et, el, nu, g)
    stiffness = np.asarray(elastic.voigt_stiffness(elastic.elastic_tensor(ka, mu, mul, c)))
    compliance = np.linalg.inv(stiffness)
    assert 1.0 / compliance[0, 0] == pytest.approx(el, rel=1e-10)
    assert 1.0 / compliance[1, 1] == pytest.approx(et, rel=1e-10)
    assert -compliance[0, 1] / compliance[0, 0] == pytest.approx(nu, rel=1e-10, abs=1e-12)
    assert 1.0 / compliance[2, 2] == pytest.approx(g, rel=1e-10)
    # S23: nu_lt / E_l = nu_tl / E_t
    nu_tl = -compliance[0, 1] / compliance[1, 1]
    assert nu / el == pytest.approx(nu_tl / et, rel=1e-10, abs=1e-14)


def test_printed_s30_is_wrong_when_mu_l_differs_from_mu():
    # Evidence for the correction documented in dpdjax.elastic: with mu_L != mu the
    # printed S30 disagrees with the tensor, the corrected form agrees.
    ka, mu, mul, c = 40.0, 10.0, 3.0, 20.0
    s = np.linalg.inv(np.asarray(elastic.voigt_stiffness(
        elastic.elastic_tensor(ka, mu, mul, c))))
    nu_tensor = -s[0, 1] / s[0, 0]
    lam = ka - mu
    assert nu_tensor == pytest.approx(lam / (lam + 2 * mu), rel=1e-12)
    assert abs(nu_tensor - lam / (lam + 2 * mul)) > 0.1
    assert float(elastic.orthotropic_constants(ka, mu, mul, c)[2]) == pytest.approx(
        nu_tensor, rel=1e-12)


def test_isotropic_limit_of_s13():
    # mu_L = mu, c = 0: the tensor is isotropic, E_t = E_l = E of S20, nu of S21.
    ka, mu = 7.0, 3.0
    et, el, nu, g = elastic.orthotropic_constants(ka, mu, mu, 0.0)
    e_iso, nu_iso = elastic.isotropic_constants(ka, mu)
    for value, expected in ((et, e_iso), (el, e_iso), (nu, nu_iso), (g, mu)):
        assert float(value) == pytest.approx(float(expected), rel=1e-14)
    rotated = elastic.elastic_tensor(ka, mu, mu, 0.0, axis=(0.6, 0.8))
    np.testing.assert_allclose(rotated, elastic.elastic_tensor(ka, mu), atol=1e-14)


def test_sheet_constants_of_s3_1():
    # S3.1: E_t=50, E_l=250, nu_lt=0.8, G=5.7 gives nu_tl = 0.16 (S23).
    ka, mu, mul, c = elastic.orthotropic_moduli(50.0, 250.0, 0.8, 5.7)
    et, el, nu, g = elastic.orthotropic_constants(ka, mu, mul, c)
    assert float(nu) * float(et) / float(el) == pytest.approx(0.16, rel=1e-12)


def test_vectorised_and_differentiable():
    def young_l(params):
        return elastic.orthotropic_constants(*params)[1]
    params = jnp.array([40.0, 10.0, 8.0, 20.0])
    grad = jax.grad(young_l)(params)
    # Central finite differences, step 1e-5 relative: truncation ~1e-10, rounding ~1e-11.
    eps = 1e-5 * params
    fd = jnp.array([(young_l(params.at[i].add(eps[i])) - young_l(params.at[i].add(-eps[i])))
                    / (2 * eps[i]) for i in range(4)])
    np.testing.assert_allclose(grad, fd, rtol=1e-8)
    batched = jax.vmap(lambda p: jnp.stack(elastic.orthotropic_constants(*p)))(
        jnp.stack([params, 2 * params]))
    assert batched.shape == (2, 4)
    # jit: the stability check is skipped on tracers, the formula still runs.
    jitted = jax.jit(lambda et: elastic.orthotropic_moduli(et, 250.0, 0.8, 5.7)[0])
    assert float(jitted(50.0)) == pytest.approx(
        float(elastic.orthotropic_moduli(50.0, 250.0, 0.8, 5.7)[0]), rel=1e-14)


@pytest.mark.parametrize("args, message", [
    ((-1.0, 250.0, 0.3, 5.0), "E_t > 0"),
    ((50.0, 0.0, 0.3, 5.0), "E_l > 0"),
    ((50.0, 250.0, 0.3, -5.7), "G > 0"),
    ((250.0, 50.0, 0.8, 5.7), r"\|nu_lt\| < sqrt\(E_l/E_t\)"),
])
def test_stability_rejects(args, message):
    with pytest.raises(ValueError, match=message):
        elastic.orthotropic_moduli(*args)


def test_isotropic_stability_rejects():
    with pytest.raises(ValueError, match="-1 < nu < 1"):
        elastic.isotropic_moduli(10.0, 1.0)
    with pytest.raises(ValueError, match="E > 0"):
        elastic.isotropic_moduli(-10.0, 0.3)
