"""Kantor-Nelson bending energy, S33: kappa_b sum_<ij> [1 - cos(theta_ij - theta0_ij)].

Written as ``1 - cos(theta) cos(theta0) - sin(theta) sin(theta0)`` with the signed sine
of :func:`dpdjax.membrane.reference.dihedral_angles`, so no arccos/atan2 (whose
derivatives blow up at theta = 0) enters the gradient.
"""

from __future__ import annotations

import jax.numpy as jnp

from .reference import MembraneParams, Reference, dihedral_angles

__all__ = ["kantor_energy"]


def kantor_energy(positions, ref: Reference, params: MembraneParams):
    """U_b of S33 (scalar)."""
    cos_t, sin_t = dihedral_angles(positions, ref.dihedrals)
    return params.bending * jnp.sum(
        1.0 - cos_t * ref.cos_spontaneous - sin_t * ref.sin_spontaneous)
