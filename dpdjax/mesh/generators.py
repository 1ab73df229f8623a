"""Reference shell meshes: EMB sphere, GV cylinder-with-cones, flat sheet.

Every generator returns a :class:`~dpdjax.mesh.core.Mesh` oriented as the SI requires
(section S2, Figs. S1-S2): on the closed shells every ``n* = xi_12 x xi_13`` points
inward, on the sheet along +z. Every vertex lies exactly (to round-off) on the analytic
surface, so the enclosed volume and the area converge to the analytic values as the
mesh is refined; the discrete values are those of an inscribed polyhedron and lie
slightly below them.

* :func:`icosphere`: the EMB shell of radius ``R_0`` (Table S3: 4 r_c), by midpoint
  subdivision of an icosahedron with a vertex at each pole.
* :func:`gas_vesicle`: the GV shell of Table S3 (``D_0 = 4 r_c``, ``H = 14.3 r_c``,
  ``H_cone = 2.1 r_c``), rings of vertices along the axis stitched into near-equilateral
  triangles, then improved by Delaunay edge flips and spring relaxation that keeps
  every vertex on its own part of the exact shape (cone, rim circle, cylinder). The two
  cone tips define the anisotropy axis (S55).
* :func:`sheet`: a flat rectangular triangular lattice with an open boundary, for the
  uniaxial stretching tests of S3.1.

Everything is NumPy on the host; generation loops over rings, not over vertices.
"""

from __future__ import annotations

import math

import numpy as np

from .core import Mesh, MeshError

__all__ = [
    "GV_DEFAULT_EDGE_LENGTH",
    "gas_vesicle",
    "icosphere",
    "sheet",
]

GV_DEFAULT_EDGE_LENGTH = 0.275
"""Default GV target edge length in r_c: ~2,500 vertices at the Table S3 size, the
resolution the issue asks for. A triangular lattice has ``sqrt(3)/2 l^2`` of area per
vertex, and the Table S3 GV has an area of ~163 r_c^2."""

_RING_SPACING = math.sqrt(3.0) / 2.0
"""Distance between rings in units of the edge length: the height of an equilateral
triangle, so a ring lattice with half-spacing offsets is equilateral."""

_SPRING_STEP = 0.3
"""Step of the spring relaxation (per unit length mismatch, averaged over a vertex's
edges). Below the explicit-Euler stability limit of ~1/2 for a valence-6 lattice, large
enough to settle in ~20 steps."""

_GV_SMOOTHING_ITERATIONS = 30
"""Smoothing steps per flip/smooth round for the GV; the quality saturates well before
(measured: 30 and 100 steps give the same minimum angle to 0.3 degrees)."""

_GV_ROUNDS = 3
"""Rounds of (Delaunay flips, smoothing) for the GV; each round's flips undo the worst
valence defects of the ring stitching, smoothing then re-spaces the vertices."""

_DELAUNAY_SLACK = 1e-9
"""An edge is flipped only if its two opposite angles sum to more than pi by this much
(radians): guards against flipping back and forth on exactly cocircular quads (the
perfect cylinder lattice is full of them)."""


# --------------------------------------------------------------------------- sphere
def icosphere(radius: float = 4.0, level: int = 4, name: str = "emb") -> Mesh:
    """Sphere of radius ``radius`` by ``level`` midpoint subdivisions of an icosahedron.

    The base icosahedron has a vertex at each pole; subdivision keeps the base vertices,
    so ``(0, 0, +R)`` and ``(0, 0, -R)`` are mesh vertices exactly (groups ``"north"``
    and ``"south"``, one index each, e.g. for optical tweezers). New vertices are edge
    midpoints projected radially onto the sphere.

    Args:
      radius: sphere radius ``R_0`` (Table S3 EMB: 4 r_c).
      level: number of subdivisions; ``10 * 4**level + 2`` vertices (level 4: 2,562).
      name: mesh name.

    Returns:
      Closed Mesh, normals inward (SI S2), groups ``"north"``, ``"south"``.
    """
    if not radius > 0:
        raise MeshError(f"icosphere radius must be positive, got {radius}")
    if int(level) != level or level < 0:
        raise MeshError(f"icosphere level must be a non-negative integer, got {level}")
    k = np.arange(5)
    z, rho = 1.0 / math.sqrt(5.0), 2.0 / math.sqrt(5.0)
    upper = np.stack([rho * np.cos(2 * np.pi * k / 5), rho * np.sin(2 * np.pi * k / 5),
                      np.full(5, z)], axis=1)
    lower = np.stack([rho * np.cos(2 * np.pi * k / 5 + np.pi / 5),
                      rho * np.sin(2 * np.pi * k / 5 + np.pi / 5), np.full(5, -z)], axis=1)
    vertices = np.concatenate([[[0.0, 0.0, 1.0]], upper, lower, [[0.0, 0.0, -1.0]]])
    u, d, k1 = 1 + k, 6 + k, (k + 1) % 5
    triangles = np.concatenate([
        np.stack([np.zeros(5, int), u, 1 + k1], axis=1),
        np.stack([u, d, 1 + k1], axis=1),
        np.stack([1 + k1, d, 6 + k1], axis=1),
        np.stack([np.full(5, 11), 6 + k1, d], axis=1),
    ])
    # Orient inward: for a convex body centred at the origin, n* . centroid < 0.
    x1, x2, x3 = (vertices[triangles[:, i]] for i in range(3))
    outward = np.einsum("ij,ij->i", np.cross(x2 - x1, x3 - x1), x1 + x2 + x3) > 0
    triangles[outward] = triangles[outward][:, ::-1]
    for _ in range(int(level)):
        vertices, triangles = _subdivide(vertices, triangles)
    vertices = vertices / np.linalg.norm(vertices, axis=1, keepdims=True) * radius
    # The poles are base vertices 0 and 11; pin them exactly on the axis.
    vertices[0], vertices[11] = (0.0, 0.0, radius), (0.0, 0.0, -radius)
    return Mesh(vertices, triangles, {"north": np.array([0]), "south": np.array([11])},
                name)


def _subdivide(vertices: np.ndarray, triangles: np.ndarray):
    """One midpoint subdivision on the unit sphere; orientation is preserved.

    Args:
      vertices: ``[n, 3]`` unit vectors.
      triangles: ``[t, 3]`` oriented triangles.

    Returns:
      ``([n + e, 3], [4 t, 3])``: old vertices first, then one per edge.
    """
    a, b, c = triangles.T
    half = np.concatenate([np.stack([a, b], 1), np.stack([b, c], 1), np.stack([c, a], 1)])
    n = len(vertices)
    key = np.minimum(half[:, 0], half[:, 1]).astype(np.int64) * n + half.max(axis=1)
    uniq, inverse = np.unique(key, return_inverse=True)
    i, j = uniq // n, uniq % n
    mid = vertices[i] + vertices[j]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    ab, bc, ca = (n + inverse.reshape(3, -1))
    new = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                          np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return np.concatenate([vertices, mid]), new


# --------------------------------------------------------------------------- gas vesicle
# Vertex parts of the GV surface; each vertex keeps its part during smoothing.
_TIP, _CONE_BOTTOM, _RIM_BOTTOM, _CYLINDER, _RIM_TOP, _CONE_TOP = range(6)


def gas_vesicle(diameter: float = 4.0, height: float = 14.3, cone_height: float = 2.1,
                edge_length: float = GV_DEFAULT_EDGE_LENGTH, name: str = "gv") -> Mesh:
    """GV shell: a cylinder of diameter ``D_0`` closed by two cones (Table S3).

    The axis is z, the centre the origin, the cone tips at ``z = -H/2`` and ``+H/2``.
    Vertices sit on rings along the meridian (tip, cone rings of growing radius, the rim,
    cylinder rings, the other rim, ...), ring spacing ``l sqrt(3)/2`` and each ring
    offset by half its own spacing against the previous, so the cylinder is an
    equilateral triangular lattice. On the cones the number of vertices per ring follows
    the circumference ``2 pi r / l``. Consecutive rings are stitched by the shortest
    diagonal; then ``_GV_ROUNDS`` rounds of Delaunay edge flips (never across a rim
    crease) and edge-length spring relaxation, each vertex projected back onto its own
    part of the exact surface (tips fixed, rim vertices on their rim circle, cone and
    cylinder vertices on their cone or cylinder).

    The polyhedron is not convex: a ring edge is a chord inside the line joining its two
    wing vertices, so its fold is a shallow valley (``sin(theta_0) < 0`` by the S60-S63
    sign rule; ~-0.04 rad on the cylinder at the default size, down to ~-0.4 rad on the
    first ring around a tip). The Kantor energy (S33) takes theta_0 from this reference
    mesh, so the stress-free state is still the generated shape.

    Args:
      diameter: cylinder diameter ``D_0`` (Table S3: 4 r_c).
      height: total height ``H = H_cyl + 2 H_cone`` (Table S3: 14.3 r_c).
      cone_height: cone height ``H_cone`` (Table S3: 2.1 r_c).
      edge_length: target edge length. The default gives 2,482 vertices at the Table
        S3 size; 0.6 gives ~500 and 0.8 ~300 (fast tests).
      name: mesh name.

    Returns:
      Closed Mesh, normals inward (SI S2), with groups ``"tips"`` = ``[bottom, top]``
      (exactly on the axis at ``z = -H/2, +H/2``; S55), ``"cap_bottom"``/``"cap_top"``
      (the vertices of each cone, tip and rim ring included) and ``"cylinder"`` (the
      cylinder vertices, both rim rings included).
    """
    radius = 0.5 * diameter
    cylinder_height = height - 2.0 * cone_height
    if not (radius > 0 and cone_height > 0 and edge_length > 0):
        raise MeshError(f"gas_vesicle needs positive diameter, cone_height and edge_length, "
                        f"got {diameter}, {cone_height}, {edge_length}")
    if cylinder_height < 0:
        raise MeshError(f"gas_vesicle height {height} is below twice the cone height "
                        f"{cone_height}")
    slant = math.hypot(radius, cone_height)
    spacing = _RING_SPACING * edge_length
    n_cone = max(1, round(slant / spacing))
    n_cyl = round(cylinder_height / spacing)
    if cylinder_height > 0 and n_cyl == 0:
        n_cyl = 1
    ring_count = max(3, round(2 * math.pi * radius / edge_length))
    z_rim = 0.5 * height - cone_height

    # Rings from bottom to top: (radius, z, part, count). The tips are 1-point "rings".
    rings = [(0.0, -0.5 * height, _TIP, 1)]
    for k in range(1, n_cone + 1):
        r = radius * k / n_cone
        part = _RIM_BOTTOM if k == n_cone else _CONE_BOTTOM
        rings.append((r, -0.5 * height + cone_height * k / n_cone, part,
                      ring_count if k == n_cone else max(3, round(2 * math.pi * r / edge_length))))
    for k in range(1, n_cyl + 1):
        rings.append((radius, -z_rim + cylinder_height * k / n_cyl,
                      _RIM_TOP if k == n_cyl else _CYLINDER, ring_count))
    for k in range(n_cone - 1, 0, -1):
        r = radius * k / n_cone
        rings.append((r, 0.5 * height - cone_height * k / n_cone, _CONE_TOP,
                      max(3, round(2 * math.pi * r / edge_length))))
    rings.append((0.0, 0.5 * height, _TIP, 1))

    points, parts, ring_index = [], [], []
    phase, start = 0.0, 0
    for r, z, ring_part, count in rings:
        if count > 1:
            phase += np.pi / count
        theta = phase + 2 * np.pi * np.arange(count) / count
        xyz = np.stack([r * np.cos(theta), r * np.sin(theta), np.full(count, z)], axis=1)
        if count == 1:
            xyz[:] = (0.0, 0.0, z)
        points.append(xyz)
        parts.append(np.full(count, ring_part))
        ring_index.append(np.arange(start, start + count))
        start += count
    vertices = np.concatenate(points)
    part = np.concatenate(parts)

    triangles = np.concatenate([
        _stitch(vertices, ring_index[k], ring_index[k + 1], periodic=True)
        for k in range(len(rings) - 1)])
    triangles = triangles[:, ::-1]  # stitching gives outward normals; the SI wants inward

    tips = np.array([0, len(vertices) - 1])
    project = _gv_projector(radius, height, cone_height, part)
    rim = (part == _RIM_BOTTOM) | (part == _RIM_TOP)
    # A crease edge joins two vertices of the same rim; flipping it would cut the corner.

    def protected(edges):
        return rim[edges[:, 0]] & (part[edges[:, 0]] == part[edges[:, 1]])

    fixed = part == _TIP  # rim vertices may slide along their rim circle
    for _ in range(_GV_ROUNDS):
        triangles = _delaunay_flips(vertices, triangles, protected)
        vertices = _smooth(vertices, triangles, project, fixed, _GV_SMOOTHING_ITERATIONS)
    triangles = _delaunay_flips(vertices, triangles, protected)

    z = vertices[:, 2]
    groups = {
        "tips": tips,
        "cap_bottom": np.flatnonzero((part == _CONE_BOTTOM) | (part == _RIM_BOTTOM)
                                     | ((part == _TIP) & (z < 0))),
        "cap_top": np.flatnonzero((part == _CONE_TOP) | (part == _RIM_TOP)
                                  | ((part == _TIP) & (z > 0))),
        "cylinder": np.flatnonzero((part == _CYLINDER) | rim),
    }
    if n_cyl == 0:  # bicone: the single rim belongs to both caps
        groups["cap_top"] = np.union1d(groups["cap_top"], np.flatnonzero(rim))
    return Mesh(vertices, triangles, groups, name)


def _gv_projector(radius, height, cone_height, part):
    """Closest-point projection of each vertex onto its own part of the GV surface.

    Works in the meridian half-plane ``(r, z)``, keeping the azimuth: cone vertices go to
    the closest point of their generatrix segment, cylinder vertices to ``r = R`` (z
    clamped to the cylinder), rim vertices to their rim circle. Tips are not moved.
    """
    z_rim = 0.5 * height - cone_height

    def project(x):
        r = np.hypot(x[:, 0], x[:, 1])
        z = x[:, 2].copy()
        new_r = np.full_like(r, radius)
        new_z = np.clip(z, -z_rim, z_rim)
        for p, sign in ((_CONE_BOTTOM, -1.0), (_CONE_TOP, 1.0)):
            sel = part == p
            tip = np.array([0.0, sign * 0.5 * height])
            direction = np.array([radius, -sign * cone_height])  # tip -> rim
            rel = np.stack([r[sel], z[sel]], 1) - tip
            t = np.clip(rel @ direction / (direction @ direction), 0.0, 1.0)
            new_r[sel] = t * radius
            new_z[sel] = tip[1] + t * direction[1]
        new_z[part == _RIM_BOTTOM] = -z_rim
        new_z[part == _RIM_TOP] = z_rim
        scale = new_r / np.where(r > 0, r, 1.0)
        out = np.stack([x[:, 0] * scale, x[:, 1] * scale, new_z], axis=1)
        tip_sel = part == _TIP
        out[tip_sel] = x[tip_sel]
        return out

    return project


# --------------------------------------------------------------------------- sheet
def sheet(length_x: float, length_y: float, edge_length: float, name: str = "sheet") -> Mesh:
    """Flat rectangular sheet in the plane z = 0 with an open boundary (SI S3.1).

    A triangular lattice: rows parallel to x, spaced ``~l sqrt(3)/2`` (adjusted so they
    fill ``L_y`` exactly); even rows hold ``n_x + 1`` points at ``x = i dx``, odd rows are
    offset by ``dx/2`` and closed with half-edge vertices at ``x = 0`` and ``x = L_x``, so
    every side is straight. Interior triangles are near-equilateral; the ones at the
    left and right ends are half triangles (30-60-90 degrees).

    Args:
      length_x: side ``L_x``.
      length_y: side ``L_y``.
      edge_length: target edge length ``l``.
      name: mesh name.

    Returns:
      Open Mesh, normals +z, groups ``"left"`` (x = 0), ``"right"`` (x = L_x),
      ``"bottom"`` (y = 0), ``"top"`` (y = L_y); corners belong to two sides.
    """
    if not (length_x > 0 and length_y > 0 and edge_length > 0):
        raise MeshError(f"sheet needs positive sizes and edge length, got "
                        f"{length_x}, {length_y}, {edge_length}")
    nx = max(1, round(length_x / edge_length))
    ny = max(1, round(length_y / (_RING_SPACING * edge_length)))
    dx = length_x / nx
    rows, points, start = [], [], 0
    for j in range(ny + 1):
        if j % 2 == 0:
            x = dx * np.arange(nx + 1)
        else:
            x = np.concatenate([[0.0], dx * (np.arange(nx) + 0.5), [0.0]])
        x[-1] = length_x  # exactly on the right side
        y = np.full(len(x), length_y * j / ny)
        points.append(np.stack([x, y, np.zeros(len(x))], axis=1))
        rows.append(np.arange(start, start + len(x)))
        start += len(x)
    vertices = np.concatenate(points)
    triangles = np.concatenate([_stitch(vertices, rows[j], rows[j + 1], periodic=False)
                                for j in range(ny)])
    groups = {
        "left": np.array([r[0] for r in rows]),
        "right": np.array([r[-1] for r in rows]),
        "bottom": rows[0],
        "top": rows[-1],
    }
    return Mesh(vertices, triangles, groups, name)


# --------------------------------------------------------------------------- helpers
def _stitch(vertices: np.ndarray, lower: np.ndarray, upper: np.ndarray,
            periodic: bool) -> np.ndarray:
    """Triangulate the strip between two rows (or rings) of vertices.

    Walks along both rows, each step adding the triangle whose new edge (the diagonal
    across the strip) is the shorter one. The triangles are oriented so that
    ``n* ~ u x v`` with ``u`` along the rows and ``v`` from ``lower`` to ``upper``
    (+z for the sheet, outward for rings ordered counter-clockwise and bottom to top).

    Args:
      vertices: ``[n, 3]`` positions.
      lower: indices of the first row, in order along it (counter-clockwise for rings).
      upper: indices of the second row, same direction; a ring of one index is a tip.
      periodic: rings (closed loops) instead of open rows sharing both end columns.

    Returns:
      ``[m, 3]`` triangles: ``len(lower) + len(upper)`` for rings (fans for a tip),
      ``len(lower) + len(upper) - 2`` for rows.
    """
    a, b = list(lower), list(upper)
    if periodic:
        # Start the upper ring at the vertex nearest to lower[0]; close both loops.
        j0 = int(np.argmin(np.linalg.norm(vertices[b] - vertices[a[0]], axis=1)))
        b = b[j0:] + b[:j0]
        a, b = a + a[:1], b + b[:1]
    m, n = len(a) - 1, len(b) - 1  # steps to take along each row
    xa, xb = vertices[a], vertices[b]
    i = j = 0
    out = []
    while i < m or j < n:
        if i == m or len(a) == 2 and periodic:  # only the upper row left (or tip below)
            advance_a = False
        elif j == n or len(b) == 2 and periodic:
            advance_a = True
        else:
            advance_a = (np.sum((xa[i + 1] - xb[j]) ** 2)
                         < np.sum((xa[i] - xb[j + 1]) ** 2))
        if advance_a:
            out.append((a[i], a[i + 1], b[j]))
            i += 1
        else:
            out.append((a[i], b[j + 1], b[j]))
            j += 1
        if periodic and len(a) == 2 and j == n:
            break
        if periodic and len(b) == 2 and i == m:
            break
    return np.array(out, dtype=np.int64)


def _unique_edges(triangles: np.ndarray) -> np.ndarray:
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _smooth(vertices, triangles, project, fixed, iterations):
    """Spring relaxation of the edge lengths, projected back onto the exact surface.

    Each step moves every vertex by ``_SPRING_STEP`` times the mean over its edges of
    ``(|d| - l_mean) d / |d|`` (a linear spring of rest length the current mean edge
    length, so the overall size is neutral) and projects it back onto its part of the
    surface. Equalising lengths beats the uniform-Laplacian centroid rule here: near a
    rim the Laplacian pulls the last cone ring onto the crease (measured minimum angle
    34 vs 41 degrees at the default GV size).

    Args:
      vertices: ``[n, 3]`` positions.
      triangles: ``[t, 3]`` triangles.
      project: maps ``[n, 3]`` positions onto the surface (each on its own part).
      fixed: ``[n]`` bool, vertices that never move (the GV tips).
      iterations: number of steps.

    Returns:
      ``[n, 3]`` relaxed positions, all on the surface.
    """
    edges = _unique_edges(triangles)
    valence = np.bincount(edges.ravel(), minlength=len(vertices))[:, None]
    x = vertices.copy()
    for _ in range(iterations):
        d = x[edges[:, 1]] - x[edges[:, 0]]
        length = np.linalg.norm(d, axis=1, keepdims=True)
        pull = (length - length.mean()) / length * d  # > 0: edge too long, pull together
        total = np.zeros_like(x)
        np.add.at(total, edges[:, 0], pull)
        np.add.at(total, edges[:, 1], -pull)
        step = _SPRING_STEP * total / valence
        step[fixed] = 0.0
        x = project(x + step)
    return x


def _delaunay_flips(vertices, triangles, protected, max_passes: int = 50):
    """Flip non-Delaunay edges (opposite angles summing to more than pi) until none.

    Each pass flips an independent set of the worst edges (no triangle touched twice),
    skipping protected edges and flips that would create an existing edge. Orientation
    is preserved: the quad ``(x1, x2, x3, x4)`` of Fig. S2 (shared edge ``x1-x3``)
    becomes ``(x1, x2, x4)`` + ``(x2, x3, x4)``.

    Args:
      vertices: ``[n, 3]`` positions.
      triangles: ``[t, 3]`` consistently oriented triangles.
      protected: maps ``[e, 2]`` edges to ``[e]`` bool, edges never flipped.
      max_passes: bound on the passes (each flip raises the minimum angle locally, so
        this is a guard, never reached in practice).

    Returns:
      ``[t, 3]`` triangles.
    """
    tri = triangles.astype(np.int64).copy()
    n = len(vertices)
    for _ in range(max_passes):
        t = len(tri)
        a = tri.reshape(-1)
        b = np.roll(tri, -1, axis=1).reshape(-1)
        opp = np.roll(tri, -2, axis=1).reshape(-1)
        owner = np.repeat(np.arange(t), 3)
        key = np.minimum(a, b) * n + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        ks = key[order]
        pair = np.flatnonzero(ks[1:] == ks[:-1])
        h1, h2 = order[pair], order[pair + 1]
        # Half-edge h1 = (x3 -> x1) in triangle one (x1, x2, x3); see core._topology.
        x3, x1, x2, x4 = a[h1], b[h1], opp[h1], opp[h2]
        t1, t2 = owner[h1], owner[h2]

        def angle(at, p, q):
            u, v = vertices[p] - vertices[at], vertices[q] - vertices[at]
            return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1),
                              np.einsum("ij,ij->i", u, v))

        excess = angle(x2, x1, x3) + angle(x4, x1, x3) - np.pi
        cand = excess > _DELAUNAY_SLACK
        cand &= ~protected(np.stack([x1, x3], axis=1))
        new_key = np.minimum(x2, x4) * n + np.maximum(x2, x4)
        cand &= ~np.isin(new_key, ks)
        idx = np.flatnonzero(cand)
        if len(idx) == 0:
            break
        idx = idx[np.argsort(-excess[idx])]
        used = np.zeros(t, dtype=bool)
        seen_keys = set()
        chosen = []
        for k in idx:  # loops over the (few) candidates only
            if used[t1[k]] or used[t2[k]] or new_key[k] in seen_keys:
                continue
            used[t1[k]] = used[t2[k]] = True
            seen_keys.add(new_key[k])
            chosen.append(k)
        chosen = np.array(chosen)
        tri[t1[chosen]] = np.stack([x1[chosen], x2[chosen], x4[chosen]], axis=1)
        tri[t2[chosen]] = np.stack([x2[chosen], x3[chosen], x4[chosen]], axis=1)
    return tri
