"""Kantor-Nelson bending energy, S33: kappa_b sum_<ij> [1 - cos(theta_ij - theta0_ij)].

Anisotropic option (not in the SI; for ribbed GV walls): each hinge ``e`` (the pair's
shared edge) has its own stiffness ``kappa_e = kappa_b + Delta kappa_b cos^2 phi_e``,
``phi_e`` the angle between the reference edge and the anisotropy axis m
(``MembraneParams.bending_anisotropy`` = Delta kappa_b, ``Reference.hinge_axis_cos2``),
i.e. ``kappa(phi) = kappa_par cos^2 phi + kappa_perp sin^2 phi`` with kappa_perp =
kappa_b, kappa_par = kappa_b + Delta kappa_b. Delta kappa_b = 0 is S33 exactly.

Continuum limit. On an equilateral lattice of edge l whose vertices lie on a smooth
surface with curvature tensor C, the fold of hinge e (unit edge t, in-plane normal n)
is ``theta_e = l (3 n.C.n - t.C.t) / (2 sqrt 3)`` (the two apexes at height sqrt(3) l
/ 2 from the hinge), and there are 2 / (sqrt(3) l^2) hinges per area per edge family,
so the energy density is ``sum_k kappa_k theta_k^2 / (sqrt(3) l^2)``. For
a cylinder of curvature c across the direction a this is D c^2 / 2 with
``D = (1 / (6 sqrt 3)) sum_k kappa_k (4 (n_k.a)^2 - 1)^2`` over the three families:
isotropic, D = (sqrt 3 / 2) kappa_b (the kappa of S33, whatever the lattice's
orientation). On the GV's ring lattice (one family along the hoop, phi = 90 deg, two
at +-30 deg to the axis):

* hoop bending (curvature across m, ring buckling): D_theta = (sqrt 3 / 2) kappa_b
  + Delta kappa_b / sqrt 3;
* axial bending (curvature along m): D_z = (sqrt 3 / 2) kappa_b, whatever Delta
  kappa_b (the ring hinges, phi = 90 deg, carry it alone).

``tests/test_collapse.py`` measures both on a bent lattice
(:func:`dpdjax.mechanics.shells.kantor_rigidities`).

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
    """U_b of S33 (scalar), with the hinge anisotropy of the module docstring."""
    cos_t, sin_t = fold_angles(positions, ref)
    stiffness = params.bending + params.bending_anisotropy * ref.hinge_axis_cos2
    return jnp.sum(stiffness * (1.0 - cos_t * ref.cos_spontaneous
                                - sin_t * ref.sin_spontaneous))
