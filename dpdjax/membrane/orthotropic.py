"""Orthotropic in-plane elasticity, S14: S9 plus sum_t A0 [2 (mu_L - mu) I3 + c I4^2 / 2].

I3 = m^T eps^T eps m (S15) and I4 = m^T eps m (S16), with the Green strain
``eps = (F^T F - 1)/2`` of the CST element (S52) and the per-triangle axis components
``(m_x, m_y)`` of S58-S59. Equivalently I4 = (I4^C - 1)/2 and I3 = (I3^C - 4 I4 - 1)/4
with the invariants of the right Cauchy tensor, S50-S51.

The axis and its gradient (S39). The SI recomputes m from the cone tips every step and
differentiates as if it were fixed: S39 differentiates I3 and I4 through a, b, c only.
``hold_axis=True`` reproduces that (``lax.stop_gradient`` on (m_x, m_y)). Because the
components are frozen in each triangle's own basis, every triangle's held energy
depends on its intrinsic a, b, c alone, so the held force still has zero net force and
torque; but it is not the gradient of U(x) along a motion that turns the triangles
relative to m (the part that flows through the tips and the normals is dropped), so
the work it does around a closed path need not vanish. ``hold_axis=False`` (default)
differentiates through m as well: the force is exactly -grad U, so a Verlet run
conserves U + kinetic energy up to its own O(dt^2) error. The simulator uses the exact
gradient by default for that reason; ``hold_axis=True`` is there for parity with the
paper and Mirheo (tests/test_membrane.py measures how much the two differ).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .axis import axis_components
from .lim import deformation_gradient, green_strain, lim_energy
from .reference import MembraneParams, Reference

__all__ = ["axis_invariants", "anisotropic_energy", "orthotropic_energy"]


def axis_invariants(positions, ref: Reference, *, hold_axis: bool = False):
    """I3, I4 of S15-S16 per triangle (each ``[t]``)."""
    a, b, c, _ = deformation_gradient(positions, ref)
    m_x, m_y = axis_components(positions, ref)
    if hold_axis:
        m_x, m_y = jax.lax.stop_gradient(m_x), jax.lax.stop_gradient(m_y)
    exx, exy, eyy = green_strain(a, b, c)
    em_x = exx * m_x + exy * m_y
    em_y = exy * m_x + eyy * m_y
    return em_x**2 + em_y**2, m_x * em_x + m_y * em_y


def anisotropic_energy(positions, ref: Reference, params: MembraneParams, *,
                       hold_axis: bool = False):
    """The orthotropic addition of S14 alone (scalar)."""
    i3, i4 = axis_invariants(positions, ref, hold_axis=hold_axis)
    return jnp.sum(ref.area * (2.0 * (params.longitudinal_shear - params.shear_modulus) * i3
                               + 0.5 * params.anisotropic_stiffness * i4**2))


def orthotropic_energy(positions, ref: Reference, params: MembraneParams, *,
                       hold_axis: bool = False):
    """U_el^aniso of S14 (scalar): :func:`lim_energy` plus :func:`anisotropic_energy`."""
    return lim_energy(positions, ref, params) + anisotropic_energy(
        positions, ref, params, hold_axis=hold_axis)
