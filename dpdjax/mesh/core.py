"""The triangulated-surface type shared by every membrane term.

Conventions (SI section S2, Figs. S1-S2):

* A triangle ``(i1, i2, i3)`` has the normal ``n* = xi_12 x xi_13`` with
  ``xi_ij = x_j - x_i``. On a closed mesh every ``n*`` points *inward* (the SI's
  convention); then the signed volume ``-(1/6) sum x1 . (x2 x x3)`` is positive.
  On an open sheet in the xy-plane the normals point along +z.
* An adjacent-triangle pair ("dihedral") is stored as the four vertices
  ``(x1, x2, x3, x4)`` of Fig. S2: triangle one is ``(x1, x2, x3)`` with normal
  ``xi = xi_12 x xi_13``, triangle two is ``(x4, x1, x3)`` with normal
  ``zeta = xi_41 x xi_43``; the shared edge is ``x1 -> x3`` and ``x2``, ``x4`` are the
  wing vertices. With inward normals a convex fold has ``sin(theta) > 0``, which is the
  SI's sign rule ``(xi - zeta) . xi_24 > 0``.

Everything here is NumPy: topology is static data, computed once on the host and
handed to the jit-compiled energies as integer index arrays.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

__all__ = ["Mesh", "MeshError"]


class MeshError(ValueError):
    """A mesh that violates a requirement (manifold, orientation, closure, ...)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """A triangulated surface and its derived topology.

    Attributes:
      vertices: ``[n, 3]`` float64 positions.
      triangles: ``[t, 3]`` int32 vertex indices, oriented as in the module docstring.
      groups: named vertex index sets, e.g. ``"tips"`` (the two cone tips of a gas
        vesicle, S55) or ``"left"``/``"right"``/``"bottom"``/``"top"`` (sheet sides).
      name: free text, used in summaries and output files.

    The derived arrays ``edges``, ``dihedrals``, ``boundary_edges`` and
    ``vertex_triangles`` are computed on construction; construction fails with a
    one-line :class:`MeshError` on a degenerate index, a non-manifold edge, an
    inconsistently oriented pair of triangles or a non-manifold vertex (one whose
    triangles do not form a single disc or a single open fan, e.g. two spheres touching
    at one vertex).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    groups: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    name: str = "mesh"

    def __post_init__(self):
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        triangles = np.ascontiguousarray(self.triangles, dtype=np.int32)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise MeshError(f"vertices must have shape [n, 3], got {vertices.shape}")
        if triangles.ndim != 2 or triangles.shape[1] != 3:
            raise MeshError(f"triangles must have shape [t, 3], got {triangles.shape}")
        if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
            raise MeshError(
                f"triangle indices must lie in [0, {len(vertices) - 1}], "
                f"got [{triangles.min()}, {triangles.max()}]")
        repeated = ((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                    | (triangles[:, 0] == triangles[:, 2]))
        if repeated.any():
            raise MeshError(f"degenerate triangle {int(np.argmax(repeated))}: a vertex repeats "
                            f"({triangles[np.argmax(repeated)].tolist()})")
        groups = {k: np.asarray(v, dtype=np.int32) for k, v in dict(self.groups).items()}
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "triangles", triangles)
        object.__setattr__(self, "groups", groups)
        edges, dihedrals, dihedral_triangles, boundary = _topology(triangles)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "dihedrals", dihedrals)
        object.__setattr__(self, "dihedral_triangles", dihedral_triangles)
        object.__setattr__(self, "boundary_edges", boundary)
        object.__setattr__(self, "vertex_triangles", _vertex_triangles(triangles, len(vertices)))

    # Derived attributes, declared for readers and type checkers.
    edges: np.ndarray = dataclasses.field(init=False, repr=False)
    """``[e, 2]`` int32 unique undirected edges, ``i < j``."""
    dihedrals: np.ndarray = dataclasses.field(init=False, repr=False)
    """``[d, 4]`` int32 adjacent-triangle pairs in the Fig. S2 order ``(x1, x2, x3, x4)``."""
    dihedral_triangles: np.ndarray = dataclasses.field(init=False, repr=False)
    """``[d, 2]`` int32 the triangles of each pair: ``(x1, x2, x3)`` and ``(x4, x1, x3)``
    (stored as cyclic rotations of those, so their normals are xi and zeta of Fig. S2)."""
    boundary_edges: np.ndarray = dataclasses.field(init=False, repr=False)
    """``[b, 2]`` int32 directed edges that belong to one triangle only."""
    vertex_triangles: np.ndarray = dataclasses.field(init=False, repr=False)
    """``[n, k]`` int32 triangles around each vertex, padded with ``-1``."""

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    @property
    def closed(self) -> bool:
        return len(self.boundary_edges) == 0

    @property
    def euler_characteristic(self) -> int:
        return self.n_vertices - len(self.edges) + self.n_triangles

    @property
    def boundary_vertices(self) -> np.ndarray:
        return np.unique(self.boundary_edges)

    def with_vertices(self, vertices) -> "Mesh":
        """The same topology and groups at new vertex positions."""
        return Mesh(np.asarray(vertices), self.triangles, self.groups, self.name)

    def require_closed(self) -> "Mesh":
        """Return self, or raise MeshError if the surface has a boundary."""
        if not self.closed:
            raise MeshError(f"mesh '{self.name}' must be closed but has "
                            f"{len(self.boundary_edges)} boundary edges")
        return self

    # geometry by dpdjax.geometry (imported on use: it imports jax, a mesh does not)
    def signed_volume(self) -> float:
        """Enclosed volume, positive for inward normals (SI convention)."""
        from dpdjax.geometry import enclosed_volume

        return float(enclosed_volume(self.vertices, self.triangles))

    def area(self) -> float:
        from dpdjax.geometry import surface_area

        return float(surface_area(self.vertices, self.triangles))

    def triangle_normals(self) -> np.ndarray:
        """``[t, 3]`` unit normals ``n* / |n*|`` (inward on closed meshes)."""
        from dpdjax.geometry import triangle_area_vectors

        n = triangle_area_vectors(self.vertices, self.triangles)
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def _topology(triangles: np.ndarray):
    """Edges, Fig. S2 dihedrals and boundary edges, with manifold/orientation checks."""
    t = len(triangles)
    # Directed half-edges (a -> b) of triangle k, in cyclic order.
    a = triangles.reshape(-1)
    b = np.roll(triangles, -1, axis=1).reshape(-1)
    opposite = np.roll(triangles, -2, axis=1).reshape(-1)  # vertex not on the half-edge
    tri_of = np.repeat(np.arange(t), 3)

    key = np.minimum(a, b).astype(np.int64) * (int(a.max(initial=0)) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    uniq, start, counts = np.unique(key_sorted, return_index=True, return_counts=True)
    if (counts > 2).any():
        bad = order[start[np.argmax(counts > 2)]]
        raise MeshError(f"non-manifold edge ({a[bad]}, {b[bad]}): shared by "
                        f"{counts.max()} triangles")
    # Each directed half-edge may appear once; twice means two triangles disagree.
    dkey = a.astype(np.int64) * (int(a.max(initial=0)) + 1) + b
    dvals, dcounts = np.unique(dkey, return_counts=True)
    if (dcounts > 1).any():
        bad = np.flatnonzero(dkey == dvals[np.argmax(dcounts > 1)])
        raise MeshError(f"inconsistent orientation: triangles {tri_of[bad].tolist()} both "
                        f"traverse edge ({a[bad[0]]} -> {b[bad[0]]}) in the same direction")

    first = order[start]
    edges = np.stack([np.minimum(a[first], b[first]), np.maximum(a[first], b[first])], axis=1)

    boundary = first[counts == 1]
    boundary_edges = np.stack([a[boundary], b[boundary]], axis=1)

    pairs = start[counts == 2]
    h1, h2 = order[pairs], order[pairs + 1]
    # In triangle one (x1, x2, x3) the shared edge runs x3 -> x1; pick which half-edge
    # plays that role: half-edge h1 = (a -> b) in triangle one means x3 = a, x1 = b.
    x3, x1 = a[h1], b[h1]
    x2 = opposite[h1]
    x4 = opposite[h2]
    dihedrals = np.stack([x1, x2, x3, x4], axis=1)
    dihedral_triangles = np.stack([tri_of[h1], tri_of[h2]], axis=1)
    _check_vertex_fans(a, h1, h2)
    return (edges.astype(np.int32), dihedrals.astype(np.int32),
            dihedral_triangles.astype(np.int32), boundary_edges.astype(np.int32))


def _check_vertex_fans(a: np.ndarray, h1: np.ndarray, h2: np.ndarray) -> None:
    """Raise MeshError unless the triangles at every vertex form one fan.

    A corner is a (triangle, vertex) pair, indexed like the half-edge that leaves the
    vertex in that triangle. Across each interior edge (h1 = a -> b in one triangle,
    h2 = b -> a in the other) the two corners at ``a`` are joined, and the two at ``b``.
    The connected groups of corners at a vertex are its fans: one for a manifold vertex
    (a closed disc inside, an open fan on the boundary), more where surfaces touch at a
    point. Components are found by min-label propagation with pointer jumping; a fan
    has a handful of triangles, so it converges in a few sweeps.
    """
    def next_corner(h):
        return h - h % 3 + (h % 3 + 1) % 3

    i = np.concatenate([h1, next_corner(h1)])
    j = np.concatenate([next_corner(h2), h2])
    labels = np.arange(len(a))
    while True:
        m = np.minimum(labels[i], labels[j])
        new = labels.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    fans = np.bincount(a[labels == np.arange(len(a))], minlength=int(a.max(initial=-1)) + 1)
    if (fans > 1).any():
        bad = int(np.argmax(fans > 1))
        raise MeshError(f"non-manifold vertex {bad}: its triangles form {int(fans[bad])} "
                        "separate fans (surfaces touching at a point); allowed: one disc, "
                        "or one open fan on a boundary")


def _vertex_triangles(triangles: np.ndarray, n: int) -> np.ndarray:
    flat = triangles.reshape(-1)
    tri = np.repeat(np.arange(len(triangles)), 3)
    counts = np.bincount(flat, minlength=n)
    width = int(counts.max(initial=0))
    out = -np.ones((n, width), dtype=np.int32)
    order = np.argsort(flat, kind="stable")
    slot = np.arange(len(flat)) - np.repeat(np.cumsum(counts) - counts, counts)
    out[flat[order], slot] = tri[order]
    return out
