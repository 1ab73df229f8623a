"""Isotropic in-plane elasticity of Lim et al., S9, on the CST deformation gradient.

Per triangle the deformation gradient in the local bases of Fig. S1 is the upper
triangular ``F = [[a, b], [0, c]]`` of S35, with a, b, c from S38. Its principal
stretches give the invariants of S10 without an eigen-decomposition:
``lambda1 lambda2 = det F = a c`` and ``lambda1^2 + lambda2^2 = tr(F^T F) = a^2 + b^2 + c^2``::

    alpha = a c - 1,   beta = (a^2 + b^2 + c^2) / (2 a c) - 1.
"""

from __future__ import annotations

import jax.numpy as jnp

from .reference import MembraneParams, Reference, triangle_edges

__all__ = ["deformation_gradient", "invariants", "lim_energy", "cst_energy"]


def deformation_gradient(positions, ref: Reference):
    """The entries a, b, c of F (S35, S38), each ``[t]``, and the deformed area A.

    Args:
      positions: ``[n, 3]`` vertex positions (unwrapped).
      ref: stress-free reference.

    Returns:
      ``(a, b, c, area)``.
    """
    xi12, xi13 = triangle_edges(positions, ref.triangles)
    length = jnp.linalg.norm(xi12, axis=-1)
    area = 0.5 * jnp.linalg.norm(jnp.cross(xi12, xi13), axis=-1)
    a = length / ref.edge_length
    b = (jnp.sum(xi12 * xi13, axis=-1) / a - a * ref.edge_dot) / (2.0 * ref.area)
    c = area / (a * ref.area)
    return a, b, c, area


def invariants(a, b, c):
    """alpha and beta of S10 from the entries of F."""
    det = a * c
    return det - 1.0, (a * a + b * b + c * c) / (2.0 * det) - 1.0


def lim_energy(positions, ref: Reference, params: MembraneParams):
    """U_el^iso of S9 (scalar)."""
    a, b, c, _ = deformation_gradient(positions, ref)
    alpha, beta = invariants(a, b, c)
    dilation = alpha**2 + params.a3 * alpha**3 + params.a4 * alpha**4
    shear = beta + params.b1 * alpha * beta + params.b2 * beta**2
    return jnp.sum(ref.area * (0.5 * params.area_modulus * dilation
                               + params.shear_modulus * shear))


def green_strain(a, b, c):
    """Green-Lagrange strain eps = (F^T F - 1)/2 (S52), entries ``(exx, exy, eyy)``."""
    return 0.5 * (a * a - 1.0), 0.5 * a * b, 0.5 * (b * b + c * c - 1.0)


def cst_energy(positions, ref: Reference, params: MembraneParams):
    """The linear CST energy S8, sum_t (1/2) C_ijkl eps_ij eps_kl A0, isotropic C.

    With the isotropic S13 tensor, ``C_ijkl eps_ij eps_kl = K_a tr(eps)^2 +
    2 mu (tr(eps^2) - tr(eps)^2 / 2)``. Used to check the small-strain equivalence of
    S9 and S8 (S11-S12); not a simulation term.
    """
    a, b, c, _ = deformation_gradient(positions, ref)
    exx, exy, eyy = green_strain(a, b, c)
    trace = exx + eyy
    trace_sq = exx**2 + 2.0 * exy**2 + eyy**2
    density = params.area_modulus * trace**2 + 2.0 * params.shear_modulus * (
        trace_sq - 0.5 * trace**2)
    return jnp.sum(0.5 * density * ref.area)
