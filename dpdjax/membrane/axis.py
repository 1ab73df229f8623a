"""The anisotropy axis of a gas vesicle and its projection on each triangle (S55-S59).

``m* = v_t - v_b`` from the two cone tips (S55), or a constant vector (S3.1 sheet:
``m = e_x``). On each triangle it is projected on the plane (S56, S57) and expressed
in the basis of the deformation gradient, ``e1 = xi_12/|xi_12|``, ``e2 = n x e1``
(S58, S59), giving the unit components ``(m_x, m_y)``.
"""

from __future__ import annotations

import jax.numpy as jnp

from .reference import Reference, triangle_edges

__all__ = ["anisotropy_axis", "axis_components"]


def anisotropy_axis(positions, ref: Reference):
    """m* of S55 (``[3]``, not normalised), or the reference's constant axis."""
    if ref.axis_vertices is None:
        return ref.constant_axis
    bottom, top = ref.axis_vertices
    return positions[top] - positions[bottom]


def axis_components(positions, ref: Reference):
    """``(m_x, m_y)`` of S58-S59 on every triangle, each ``[t]``.

    The projection is safe when m* is normal to a triangle (|m_par| = 0 would be 0/0):
    the norm is floored at ``_TINY`` times |m*|, giving ``(0, 0)`` (no anisotropic
    energy on that triangle) instead of NaN. For a GV, cone triangles are inclined
    ~45 degrees from the axis, so this never triggers on a sane shape.
    """
    m_star = anisotropy_axis(positions, ref)
    xi12, xi13 = triangle_edges(positions, ref.triangles)
    normal = jnp.cross(xi12, xi13)
    normal = normal / jnp.linalg.norm(normal, axis=-1, keepdims=True)          # S57
    m_par = m_star - normal * jnp.sum(normal * m_star, axis=-1, keepdims=True)  # S56
    scale = jnp.linalg.norm(m_star)
    m_norm = jnp.sqrt(jnp.sum(m_par * m_par, axis=-1) + (_TINY * scale) ** 2)
    e1 = xi12 / jnp.linalg.norm(xi12, axis=-1, keepdims=True)
    e2 = jnp.cross(normal, e1)   # already unit: normal is orthogonal to e1
    m_x = jnp.sum(m_par * e1, axis=-1) / m_norm                                  # S58
    m_y = jnp.sum(m_par * e2, axis=-1) / m_norm                                  # S59
    return m_x, m_y


_TINY = 1e-12
"""Relative floor of |m_par| (see axis_components); far below any physical value."""
