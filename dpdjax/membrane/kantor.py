"""Kantor-Nelson bending energy, S33: kappa_b sum_<ij> [1 - cos(theta_ij - theta0_ij)].

Written as ``1 - cos(theta) cos(theta0) - sin(theta) sin(theta0)`` with the signed sine
of :func:`dpdjax.membrane.reference.dihedral_angles`, so no arccos/atan2 (whose
derivatives blow up at theta = 0) enters the gradient.

Arranged for a cheap reverse pass (measured in ``experiments/bench_membrane.py``: the
plain per-pair form ran 1.5-1.8x slower than the closed-form S60-S63 on CPU, this one
0.9-1.25x): the normals are computed once per *triangle* and gathered by the two
triangles of each pair, and the signed sine needs no second cross product: with
``zeta = xi_13 x xi_14``, ``(xi x zeta) . xi_13 = |xi_13|^2 xi . xi_14``, so
``sin(theta) = |xi_13| xi . xi_14 / (|xi| |zeta|)``.
"""

from __future__ import annotations

import jax.numpy as jnp

import jax

from .reference import MembraneParams, Reference

__all__ = ["kantor_energy", "fold_angles"]


def fold_angles(positions, ref: Reference):
    """cos theta and signed sin theta of every pair, each ``[d]`` (same values as
    :func:`~dpdjax.membrane.reference.dihedral_angles`, cheaper to differentiate)."""
    x1, x2, x3 = (positions[ref.triangles[:, k]] for k in range(3))
    normal = jnp.cross(x2 - x1, x3 - x1)
    inv_norm = jax.lax.rsqrt(jnp.sum(normal * normal, axis=-1))
    one, two = ref.dihedral_triangles[:, 0], ref.dihedral_triangles[:, 1]
    xi, zeta = normal[one], normal[two]
    y1, y3, y4 = (positions[ref.dihedrals[:, k]] for k in (0, 2, 3))
    edge = y3 - y1
    inv = inv_norm[one] * inv_norm[two]
    cos_t = jnp.sum(xi * zeta, axis=-1) * inv
    sin_t = jnp.sqrt(jnp.sum(edge * edge, axis=-1)) * jnp.sum(xi * (y4 - y1), axis=-1) * inv
    return cos_t, sin_t


def kantor_energy(positions, ref: Reference, params: MembraneParams):
    """U_b of S33 (scalar)."""
    cos_t, sin_t = fold_angles(positions, ref)
    return params.bending * jnp.sum(
        1.0 - cos_t * ref.cos_spontaneous - sin_t * ref.sin_spontaneous)
