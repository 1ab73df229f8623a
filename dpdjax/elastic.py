"""Engineering constants <-> 2D elastic moduli (SI S17-S31) and stability (after S31).

All functions are pure ``jnp`` and broadcast over array inputs, so they can be
``vmap``-ed, jit-compiled and differentiated (inverse fitting). The stability check
runs only on concrete values (it raises a Python exception, which is meaningless under
tracing), so a differentiated call is checked once, at the edge, by the caller.

Orthotropic convention (S13, S22): the anisotropy axis ``m`` is the *longitudinal*
direction "l" (index 1 of S22); "t" is the transverse in-plane direction. With
``m = e_x`` the 2D stiffness of S13 in Voigt form (sigma_xx, sigma_yy, sigma_xy) vs
(eps_xx, eps_yy, 2 eps_xy) is::

    C11 = Lambda + 2 mu + 4 (mu_L - mu) + c      Lambda = K_a - mu
    C22 = Lambda + 2 mu
    C12 = Lambda
    C66 = mu_L

and the compliance of S22 is its inverse. Everything below is derived from that.

Correction to the SI: the printed S30, ``nu_lt = Lambda / (Lambda + 2 mu_L)``, is wrong
unless ``mu_L = mu``. Under uniaxial stress along ``m``, ``eps_yy = -C12/C22 eps_xx``,
so ``nu_lt = Lambda / (Lambda + 2 mu)``; this is also the only form for which S24/S25
invert (``Lambda/(Lambda + 2 mu) = nu_lt`` identically). ``tests/test_elastic.py``
checks every relation here against the inverse of the S13 tensor. S24-S29 and S31 agree
with the derivation as printed.
"""

from __future__ import annotations

import numpy as np
import jax.numpy as jnp

__all__ = [
    "isotropic_moduli", "isotropic_constants",
    "orthotropic_moduli", "orthotropic_constants",
    "elastic_tensor", "voigt_stiffness", "check_stability", "check_isotropic_stability",
]


def _is_concrete(*xs) -> bool:
    try:
        [np.asarray(x) for x in xs]
    except Exception:  # a jax Tracer cannot be turned into a NumPy array
        return False
    return True


# --- isotropic -------------------------------------------------------------------------

def isotropic_moduli(young, poisson, *, validate: bool = True):
    """2D Young's modulus and Poisson's ratio -> (K_a, mu), S18-S19.

    Args:
      young: 2D Young's modulus E (energy / area), any shape.
      poisson: 2D Poisson's ratio nu, broadcastable with ``young``.
      validate: check ``E > 0`` and ``-1 < nu < 1`` on concrete inputs.

    Returns:
      ``(K_a, mu)`` with ``K_a = E / (2 (1 - nu))`` and ``mu = E / (2 (1 + nu))``.
    """
    if validate and _is_concrete(young, poisson):
        check_isotropic_stability(young, poisson)
    return young / (2.0 * (1.0 - poisson)), young / (2.0 * (1.0 + poisson))


def isotropic_constants(area_modulus, shear_modulus):
    """(K_a, mu) -> (E, nu), S20-S21."""
    total = area_modulus + shear_modulus
    return (4.0 * area_modulus * shear_modulus / total,
            (area_modulus - shear_modulus) / total)


def check_isotropic_stability(young, poisson) -> None:
    """Raise ValueError unless E > 0 and -1 < nu < 1 (K_a, mu > 0) everywhere."""
    young, poisson = np.asarray(young, float), np.asarray(poisson, float)
    if not np.all(young > 0):
        raise ValueError(f"unstable isotropic material: need E > 0, got E = {young}")
    if not np.all(np.abs(poisson) < 1):
        raise ValueError(f"unstable isotropic material: need -1 < nu < 1, got nu = {poisson}")


# --- orthotropic -----------------------------------------------------------------------

def check_stability(young_t, young_l, poisson_lt, shear) -> None:
    """Thermodynamic stability of the 2D orthotropic material (text after S31).

    Raises:
      ValueError: naming the first violated condition and the offending values, if not
        ``E_t > 0``, ``E_l > 0``, ``G > 0`` and ``|nu_lt| < sqrt(E_l / E_t)``.
    """
    et, el, nu, g = (np.asarray(v, float) for v in (young_t, young_l, poisson_lt, shear))
    for name, value in (("E_t", et), ("E_l", el), ("G", g)):
        if not np.all(value > 0):
            raise ValueError(f"unstable orthotropic material: need {name} > 0, "
                             f"got {name} = {value}")
    if not np.all(np.abs(nu) < np.sqrt(el / et)):
        raise ValueError(
            "unstable orthotropic material: need |nu_lt| < sqrt(E_l/E_t), got "
            f"nu_lt = {nu}, sqrt(E_l/E_t) = {np.sqrt(el / et)} (E_t = {et}, E_l = {el})")


def orthotropic_moduli(young_t, young_l, poisson_lt, shear, *, validate: bool = True):
    """Engineering constants -> (K_a, mu, mu_L, c), S24-S27.

    Args:
      young_t: transverse 2D Young's modulus E_t.
      young_l: longitudinal 2D Young's modulus E_l (along the anisotropy axis m).
      poisson_lt: nu_lt = -eps_t / eps_l under uniaxial stress along m.
      shear: in-plane shear modulus G.
      validate: run :func:`check_stability` on concrete inputs.

    Returns:
      ``(K_a, mu, mu_L, c)`` of S13/S14.
    """
    if validate and _is_concrete(young_t, young_l, poisson_lt, shear):
        check_stability(young_t, young_l, poisson_lt, shear)
    et, el, nu, g = young_t, young_l, poisson_lt, shear
    denom = el - nu**2 * et
    area_modulus = et * el * (1.0 + nu) / (2.0 * denom)                       # S24
    shear_modulus = et * el * (1.0 - nu) / (2.0 * denom)                      # S25
    longitudinal_shear = g * jnp.ones_like(area_modulus)                      # S26
    anisotropic_stiffness = (el**2 + el * et + 4.0 * et * g * nu**2 - 4.0 * el * g
                             - 2.0 * el * et * nu) / denom                    # S27
    return area_modulus, shear_modulus, longitudinal_shear, anisotropic_stiffness


def orthotropic_constants(area_modulus, shear_modulus, longitudinal_shear,
                          anisotropic_stiffness):
    """(K_a, mu, mu_L, c) -> (E_t, E_l, nu_lt, G), S28-S31 (S30 corrected, see module)."""
    ka, mu, mul, c = area_modulus, shear_modulus, longitudinal_shear, anisotropic_stiffness
    lam = ka - mu                                                             # Lame's first
    det = 4.0 * lam * mul + lam * c + 8.0 * mul * mu - 4.0 * mu**2 + 2.0 * mu * c
    young_t = det / (lam + 4.0 * mul - 2.0 * mu + c)                          # S28
    young_l = det / (lam + 2.0 * mu)                                          # S29
    poisson_lt = lam / (lam + 2.0 * mu)                                       # S30, corrected
    return young_t, young_l, poisson_lt, mul * jnp.ones_like(young_t)         # S31


# --- the tensor itself -----------------------------------------------------------------

def elastic_tensor(area_modulus, shear_modulus, longitudinal_shear=None,
                   anisotropic_stiffness=0.0, axis=(1.0, 0.0)):
    """The 2D elastic tensor C_ijkl of S13, shape ``[2, 2, 2, 2]``.

    Args:
      area_modulus, shear_modulus: K_a and mu.
      longitudinal_shear: mu_L (defaults to mu: isotropic).
      anisotropic_stiffness: c.
      axis: the in-plane anisotropy direction m (normalised here).
    """
    if longitudinal_shear is None:
        longitudinal_shear = shear_modulus
    m = jnp.asarray(axis, dtype=jnp.result_type(float))
    m = m / jnp.linalg.norm(m)
    d = jnp.eye(2)
    dd = jnp.einsum("ij,kl->ijkl", d, d)
    sym = jnp.einsum("ik,jl->ijkl", d, d) + jnp.einsum("il,jk->ijkl", d, d)
    mm = jnp.outer(m, m)
    aniso = (jnp.einsum("il,jk->ijkl", mm, d) + jnp.einsum("jl,ik->ijkl", mm, d)
             + jnp.einsum("ik,jl->ijkl", mm, d) + jnp.einsum("jk,il->ijkl", mm, d))
    return (area_modulus * dd + shear_modulus * (sym - dd)
            + (longitudinal_shear - shear_modulus) * aniso
            + anisotropic_stiffness * jnp.einsum("i,j,k,l->ijkl", m, m, m, m))


def voigt_stiffness(tensor):
    """``[2,2,2,2]`` tensor -> 3x3 Voigt matrix for (xx, yy, xy) with engineering shear.

    ``sigma = S @ (eps_xx, eps_yy, 2 eps_xy)``.
    """
    index = [(0, 0), (1, 1), (0, 1)]
    return jnp.array([[tensor[i + k] for k in index] for i in index])
