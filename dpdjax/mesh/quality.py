"""Mesh quality summary and validation with one-line errors.

The Mesh constructor (``core.py``) already rejects repeated indices, non-manifold
edges, inconsistently oriented neighbours and non-manifold vertices (more than one fan
of triangles, e.g. two spheres touching at a point). :func:`validate` re-runs those checks on
the current arrays and adds the geometric ones: finite coordinates, no degenerate
(zero-area) triangle, and optionally closure with the SI's inward orientation
(section S2: ``n*`` points inside, so the signed volume is positive).
"""

from __future__ import annotations

import numpy as np

from .core import Mesh, MeshError

__all__ = ["DEGENERATE_AREA_RATIO", "quality_summary", "triangle_angles", "validate"]

DEGENERATE_AREA_RATIO = 1e-6
"""A triangle is degenerate if its area is below this times the squared mean edge
length. An equilateral triangle has ``sqrt(3)/4 ~ 0.43``; the generated meshes stay
above ~0.2. The elastic energy divides by the reference area (S38: ``c = A / (a A0)``,
S40: ``1 / (4A)``), and below ~1e-6 the normal ``n* / |n*|`` of a float32 state (eps
1.2e-7) loses its direction to round-off; no usable mesh comes close."""


def triangle_angles(mesh: Mesh) -> np.ndarray:
    """Interior angles in radians.

    Args:
      mesh: any Mesh.

    Returns:
      ``[t, 3]`` angle at vertex 1, 2, 3 of each triangle.
    """
    x = mesh.vertices[mesh.triangles]  # [t, 3, 3]
    out = np.empty(mesh.triangles.shape)
    for k in range(3):
        u = x[:, (k + 1) % 3] - x[:, k]
        v = x[:, (k + 2) % 3] - x[:, k]
        out[:, k] = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1),
                               np.einsum("ij,ij->i", u, v))
    return out


def quality_summary(mesh: Mesh) -> dict:
    """Counts, topology and element-quality numbers of a mesh.

    Args:
      mesh: any Mesh.

    Returns:
      Plain-Python dict: ``name``, ``n_vertices``, ``n_edges``, ``n_triangles``,
      ``n_boundary_edges``, ``closed``, ``euler_characteristic``, ``edge_length_min``,
      ``edge_length_mean``, ``edge_length_max``, ``edge_length_spread`` (std/mean),
      ``angle_min_deg``, ``angle_max_deg``, ``signed_volume`` (SI convention, positive for
      inward normals; meaningful for closed meshes), ``area``.
    """
    lengths = np.linalg.norm(mesh.vertices[mesh.edges[:, 1]] - mesh.vertices[mesh.edges[:, 0]],
                             axis=1)
    angles = np.degrees(triangle_angles(mesh))
    return {
        "name": mesh.name,
        "n_vertices": mesh.n_vertices,
        "n_edges": int(len(mesh.edges)),
        "n_triangles": mesh.n_triangles,
        "n_boundary_edges": int(len(mesh.boundary_edges)),
        "closed": bool(mesh.closed),
        "euler_characteristic": int(mesh.euler_characteristic),
        "edge_length_min": float(lengths.min()),
        "edge_length_mean": float(lengths.mean()),
        "edge_length_max": float(lengths.max()),
        "edge_length_spread": float(lengths.std() / lengths.mean()),
        "angle_min_deg": float(angles.min()),
        "angle_max_deg": float(angles.max()),
        "signed_volume": mesh.signed_volume(),
        "area": mesh.area(),
    }


def validate(mesh: Mesh, closed: bool | None = None) -> Mesh:
    """Check a mesh; raise a one-line :class:`MeshError` on the first violation.

    Checks, in order: the constructor's topology checks re-run on the current arrays
    (repeated index, non-manifold edge, inconsistent orientation, non-manifold vertex),
    finite coordinates, degenerate triangles (area < ``DEGENERATE_AREA_RATIO`` x mean
    edge length squared), and, if ``closed`` is True, no boundary and a positive signed volume (SI S2: normals
    inward; a negative volume means the mesh is oriented outward). ``closed=False``
    requires a boundary (an open sheet); ``None`` checks neither.

    Args:
      mesh: the mesh to check.
      closed: whether the surface must be closed (True), open (False) or either (None).

    Returns:
      ``mesh`` itself, for chaining.
    """
    Mesh(mesh.vertices, mesh.triangles, mesh.groups, mesh.name)  # topology checks
    if not np.isfinite(mesh.vertices).all():
        bad = int(np.argmax(~np.isfinite(mesh.vertices).all(axis=1)))
        raise MeshError(f"mesh '{mesh.name}': vertex {bad} has a non-finite coordinate")
    from dpdjax.geometry import triangle_areas

    area = triangle_areas(mesh.vertices, mesh.triangles)
    mean_edge = np.linalg.norm(mesh.vertices[mesh.edges[:, 1]]
                               - mesh.vertices[mesh.edges[:, 0]], axis=1).mean()
    ratio = area / mean_edge**2
    if (ratio < DEGENERATE_AREA_RATIO).any():
        k = int(np.argmin(ratio))
        raise MeshError(f"mesh '{mesh.name}': degenerate triangle {k} "
                        f"{mesh.triangles[k].tolist()} (area {area[k]:.3g} < "
                        f"{DEGENERATE_AREA_RATIO:g} x mean edge^2 {mean_edge**2:.3g})")
    if closed is True:
        mesh.require_closed()
        volume = mesh.signed_volume()
        if not volume > 0:
            raise MeshError(f"mesh '{mesh.name}' is oriented outward (signed volume "
                            f"{volume:.6g} <= 0); the SI wants inward normals: reverse "
                            f"every triangle")
    elif closed is False and mesh.closed:
        raise MeshError(f"mesh '{mesh.name}' must be open but has no boundary edges")
    return mesh
