"""Periodic space and triangulated-surface geometry, written once for the whole package.

Periodic space (orthorhombic box, side lengths ``box [3]``):

* `minimum_image`: the periodic image of a separation vector closest to zero;
* `SpanningTree` / `spanning_tree` / `unwrap`: a shell stored wrapped into the box put
  back in one piece (each tree edge made its own minimum image).

Surfaces (``triangles [t, 3]`` with the SI's inward orientation, Fig. S2 note):

* `triangle_area_vectors` / `triangle_areas`, `surface_area`;
* `enclosed_volume`: ``V = -(1/6) sum_t x1 . (x2 x x3)``, positive for an inward
  oriented closed mesh;
* `vertex_area_shares` (a third of the area of the triangles around each vertex, the
  weights that spread a traction or a pressure over the vertices) and
  `vertex_area_vectors` (the same with direction: the vertex's inward area normal).

Every function takes NumPy or JAX arrays and answers in kind: NumPy in, NumPy out (host
set-up code, no device round trip), JAX in (or traced), JAX out, differentiable.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "minimum_image", "SpanningTree", "spanning_tree", "unwrap",
    "triangle_area_vectors", "triangle_areas", "surface_area", "enclosed_volume",
    "vertex_area_shares", "vertex_area_vectors",
]


def _xp(*arrays):
    """``np`` when every argument is a NumPy array or scalar, else ``jnp``."""
    return np if all(isinstance(a, (np.ndarray, np.generic, float, int)) for a in arrays) else jnp


# ----------------------------------------------------------------------- periodic space
def minimum_image(separation, box):
    """``[..., 3]`` periodic minimum-image vector of ``separation`` in an orthorhombic box."""
    xp = _xp(separation, box)
    return separation - box * xp.round(separation / box)


@dataclasses.dataclass(frozen=True)
class SpanningTree:
    """A rooted spanning tree of a mesh's edges, for `unwrap`.

    Attributes:
      parent: ``[n]`` int parent of every vertex (the root is its own parent).
      root: the root vertex.
      levels: pointer-doubling rounds, ``ceil(log2(depth + 1))``.
    """

    parent: np.ndarray
    root: int
    levels: int


def spanning_tree(mesh, root: int = 0) -> SpanningTree:
    """Breadth-first spanning tree of the edges of ``mesh`` (a `dpdjax.mesh.Mesh`; host, SciPy)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    from dpdjax.mesh import MeshError

    n = mesh.n_vertices
    e = mesh.edges
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    order, predecessors = breadth_first_order(graph, root, directed=False,
                                              return_predecessors=True)
    if len(order) != n:
        raise MeshError(f"mesh '{mesh.name}' is not connected: {n - len(order)} "
                        "vertices unreachable")
    parent = predecessors.astype(np.int64)
    parent[root] = root
    depth = np.zeros(n, int)
    for v in order[1:]:
        depth[v] = depth[parent[v]] + 1
    levels = max(1, math.ceil(math.log2(depth.max() + 1)))
    return SpanningTree(parent.astype(np.int32), int(root), int(levels))


def unwrap(positions: jax.Array, tree: SpanningTree, box: jax.Array) -> jax.Array:
    """``[n, 3]`` shell vertices in one piece, from wrapped ``positions [n, 3]``.

    The root keeps its position; every other vertex is moved by a whole number of box
    sides so that each tree edge is its own minimum image (the shifts summed along the
    path to the root by pointer doubling, ``tree.levels`` rounds). Differentiable
    (identity Jacobian: the shifts are constants).
    """
    box = jnp.asarray(box, positions.dtype)
    parent = jnp.asarray(tree.parent)
    edge = positions - positions[parent]
    shift = jax.lax.stop_gradient(edge - minimum_image(edge, box))
    ancestor = parent
    for _ in range(tree.levels):
        shift = shift + shift[ancestor]
        ancestor = ancestor[ancestor]
    return positions - shift


# ----------------------------------------------------------------------------- surfaces
def triangle_area_vectors(positions, triangles):
    """``[t, 3]`` area vector ``(x2 - x1) x (x3 - x1) / 2`` of each triangle (inward)."""
    xp = _xp(positions)
    x1, x2, x3 = (positions[triangles[:, k]] for k in range(3))
    return 0.5 * xp.cross(x2 - x1, x3 - x1)


def triangle_areas(positions, triangles):
    """``[t]`` area of each triangle."""
    xp = _xp(positions)
    return xp.linalg.norm(triangle_area_vectors(positions, triangles), axis=-1)


def surface_area(positions, triangles):
    """Total area of the surface."""
    return triangle_areas(positions, triangles).sum()


def enclosed_volume(positions, triangles):
    """Signed enclosed volume, positive for inward-oriented closed meshes."""
    xp = _xp(positions)
    x1, x2, x3 = (positions[triangles[:, k]] for k in range(3))
    return -xp.sum(x1 * xp.cross(x2, x3)) / 6.0


def _to_vertices(per_triangle, triangles, n_vertices: int):
    """Sum a third of each triangle's value onto its three corners."""
    third = per_triangle / 3.0
    if isinstance(per_triangle, np.ndarray):
        out = np.zeros((n_vertices,) + per_triangle.shape[1:], per_triangle.dtype)
        for k in range(3):
            np.add.at(out, triangles[:, k], third)
        return out
    out = jnp.zeros((n_vertices,) + per_triangle.shape[1:], per_triangle.dtype)
    for k in range(3):
        out = out.at[triangles[:, k]].add(third)
    return out


def vertex_area_shares(positions, triangles):
    """``[n]`` a third of the area of the triangles around each vertex (they sum to the area)."""
    return _to_vertices(triangle_areas(positions, triangles), triangles, positions.shape[0])


def vertex_area_vectors(positions, triangles):
    """``[n, 3]`` a third of the area vectors of the triangles around each vertex.

    With the SI's orientation they point inward; they sum to zero on a closed surface.
    """
    return _to_vertices(triangle_area_vectors(positions, triangles), triangles,
                        positions.shape[0])
