"""Global area and volume penalties (as offered by Mirheo; not part of the SI model).

``k_A (A - A0)^2 / (2 A0)`` and ``k_V (V - V0)^2 / (2 V0)`` with the total area A and
the enclosed volume V (inward normals: V = -(1/6) sum_t x1 . (x2 x x3)). Useful for
stand-alone tests of a membrane without fluid.
"""

from __future__ import annotations

import jax.numpy as jnp

from .reference import MembraneParams, Reference, triangle_edges

__all__ = ["surface_area", "enclosed_volume", "area_penalty", "volume_penalty"]


def surface_area(positions, triangles):
    xi12, xi13 = triangle_edges(positions, triangles)
    return 0.5 * jnp.sum(jnp.linalg.norm(jnp.cross(xi12, xi13), axis=-1))


def enclosed_volume(positions, triangles):
    """Signed volume, positive for inward-oriented closed meshes."""
    x1, x2, x3 = (positions[triangles[:, k]] for k in range(3))
    return -jnp.sum(x1 * jnp.cross(x2, x3)) / 6.0


def area_penalty(positions, ref: Reference, params: MembraneParams):
    excess = surface_area(positions, ref.triangles) - ref.total_area
    return params.area_penalty * excess**2 / (2.0 * ref.total_area)


def volume_penalty(positions, ref: Reference, params: MembraneParams):
    excess = enclosed_volume(positions, ref.triangles) - ref.total_volume
    return params.volume_penalty * excess**2 / (2.0 * ref.total_volume)
