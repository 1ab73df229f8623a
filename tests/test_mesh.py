"""Tests of dpdjax.mesh: generators, orientation, Fig. S2 ordering, io, validation.

NumPy only and float64 throughout (the mesh code never touches jax).
"""

import math

import numpy as np
import pytest

from dpdjax.mesh import (
    GV_DEFAULT_EDGE_LENGTH,
    Mesh,
    MeshError,
    gas_vesicle,
    icosphere,
    quality_summary,
    read_mesh,
    sheet,
    validate,
    write_mesh,
)

# Table S3 sizes in r_c.
EMB_RADIUS = 4.0
GV_DIAMETER, GV_HEIGHT, GV_CONE_HEIGHT = 4.0, 14.3, 2.1

SHAPE_TOLERANCE = 0.01
"""Relative volume/area tolerance at the default resolution (the issue's 1%). The
vertices lie on the exact surface, so the mesh is an inscribed polyhedron whose
volume and area fall short by O((l/R)^2): measured -0.22%/-0.12% (EMB, R = 4, level 4)
and -0.31%/-0.13% (GV, l = 0.275), well inside."""

ROUND_OFF = 1e-12
"""Coordinates that are exact by construction (tips, poles, sides, surface residual):
a few ulps of O(10) numbers."""


def gv_volume_area(diameter=GV_DIAMETER, height=GV_HEIGHT, cone_height=GV_CONE_HEIGHT):
    r = diameter / 2
    cylinder = height - 2 * cone_height
    volume = math.pi * r**2 * cylinder + 2 * math.pi * r**2 * cone_height / 3
    area = 2 * math.pi * r * cylinder + 2 * math.pi * r * math.hypot(r, cone_height)
    return volume, area


@pytest.fixture(scope="module")
def emb():
    return icosphere(EMB_RADIUS, 4)


@pytest.fixture(scope="module")
def gv():
    return gas_vesicle(GV_DIAMETER, GV_HEIGHT, GV_CONE_HEIGHT)


@pytest.fixture(scope="module")
def gv_coarse():
    return gas_vesicle(edge_length=0.6)


@pytest.fixture(scope="module")
def flat():
    return sheet(10.0, 8.0, 0.5)


def axis_point(mesh, centres):
    """Closest point on the symmetry axis (sphere: the centre) of each triangle centre."""
    if "north" in mesh.groups:  # the sphere
        return np.zeros_like(centres)
    return np.stack([0 * centres[:, 0], 0 * centres[:, 1], centres[:, 2]], axis=1)


# --------------------------------------------------------------------------- topology
def test_icosphere_vertex_count_and_poles(emb):
    for level in range(4):
        assert icosphere(1.0, level).n_vertices == 10 * 4**level + 2
    assert emb.n_vertices == 2562 and emb.n_triangles == 5120
    north, south = emb.vertices[emb.groups["north"]], emb.vertices[emb.groups["south"]]
    np.testing.assert_array_equal(north, [[0.0, 0.0, EMB_RADIUS]])
    np.testing.assert_array_equal(south, [[0.0, 0.0, -EMB_RADIUS]])
    radius = np.linalg.norm(emb.vertices, axis=1)
    np.testing.assert_allclose(radius, EMB_RADIUS, rtol=0, atol=ROUND_OFF)


@pytest.mark.parametrize("name", ["emb", "gv", "gv_coarse", "flat"])
def test_euler_characteristic(name, request):
    mesh = request.getfixturevalue(name)
    closed = name != "flat"
    assert mesh.closed == closed
    assert mesh.euler_characteristic == (2 if closed else 1)
    validate(mesh, closed=closed)


def test_gv_resolutions():
    # Default: ~2,500 vertices at the Table S3 size; coarse meshes for fast tests.
    assert GV_DEFAULT_EDGE_LENGTH == 0.275
    assert 2400 <= gas_vesicle().n_vertices <= 2600
    assert 200 <= gas_vesicle(edge_length=0.8).n_vertices <= 600
    assert 200 <= gas_vesicle(edge_length=0.6).n_vertices <= 600


# --------------------------------------------------------------------------- shape
def test_emb_volume_and_area(emb):
    volume, area = 4 / 3 * math.pi * EMB_RADIUS**3, 4 * math.pi * EMB_RADIUS**2
    dv, da = emb.signed_volume() / volume - 1, emb.area() / area - 1
    print(f"EMB R=4 level 4: volume error {dv:+.3%}, area error {da:+.3%}")
    assert -SHAPE_TOLERANCE < dv < 0 and -SHAPE_TOLERANCE < da < 0  # inscribed: below


def test_gv_volume_and_area(gv):
    volume, area = gv_volume_area()
    dv, da = gv.signed_volume() / volume - 1, gv.area() / area - 1
    print(f"GV default (l={GV_DEFAULT_EDGE_LENGTH}): volume error {dv:+.3%}, "
          f"area error {da:+.3%}")
    assert -SHAPE_TOLERANCE < dv < 0 and -SHAPE_TOLERANCE < da < 0


def test_gv_vertices_on_exact_surface(gv, gv_coarse):
    r0, z_rim = GV_DIAMETER / 2, GV_HEIGHT / 2 - GV_CONE_HEIGHT
    for mesh in (gv, gv_coarse):
        x = mesh.vertices
        r, z = np.hypot(x[:, 0], x[:, 1]), x[:, 2]
        on_cone = (GV_HEIGHT / 2 - np.abs(z)) * r0 / GV_CONE_HEIGHT
        residual = np.where(np.abs(z) <= z_rim + ROUND_OFF, np.abs(r - r0), np.abs(r - on_cone))
        assert residual.max() < ROUND_OFF
        assert np.abs(z).max() <= GV_HEIGHT / 2 + ROUND_OFF


def test_gv_tips_and_groups(gv):
    tips = gv.groups["tips"]
    assert len(tips) == 2
    np.testing.assert_array_equal(gv.vertices[tips],
                                  [[0, 0, -GV_HEIGHT / 2], [0, 0, GV_HEIGHT / 2]])
    z_rim = GV_HEIGHT / 2 - GV_CONE_HEIGHT
    z = gv.vertices[:, 2]
    bottom, top, cylinder = gv.groups["cap_bottom"], gv.groups["cap_top"], gv.groups["cylinder"]
    assert tips[0] in bottom and tips[1] in top
    assert (z[bottom] <= -z_rim + ROUND_OFF).all() and (z[top] >= z_rim - ROUND_OFF).all()
    assert (np.abs(z[cylinder]) <= z_rim + ROUND_OFF).all()
    # Every vertex is in a group; only the rim rings are shared (cap and cylinder).
    assert len(np.union1d(np.union1d(bottom, top), cylinder)) == gv.n_vertices
    rim = np.abs(np.abs(z) - z_rim) < ROUND_OFF
    np.testing.assert_array_equal(np.union1d(np.intersect1d(bottom, cylinder),
                                             np.intersect1d(top, cylinder)),
                                  np.flatnonzero(rim))


def test_sheet_geometry_and_groups(flat):
    x, y = flat.vertices[:, 0], flat.vertices[:, 1]
    np.testing.assert_array_equal(flat.vertices[:, 2], 0.0)
    sides = {"left": x == 0.0, "right": x == 10.0, "bottom": y == 0.0, "top": y == 8.0}
    for side, on_side in sides.items():
        np.testing.assert_array_equal(np.sort(flat.groups[side]), np.flatnonzero(on_side))
    # The groups are exactly the boundary, and each corner is in two of them.
    union = np.unique(np.concatenate(list(flat.groups.values())))
    np.testing.assert_array_equal(union, flat.boundary_vertices)
    counts = np.bincount(np.concatenate(list(flat.groups.values())), minlength=flat.n_vertices)
    corners = np.flatnonzero(counts == 2)
    np.testing.assert_array_equal(np.sort(flat.vertices[corners, :2], axis=0)[[0, -1]],
                                  [[0, 0], [10, 8]])
    assert len(corners) == 4
    np.testing.assert_allclose(flat.area(), 80.0, rtol=ROUND_OFF)
    np.testing.assert_allclose(flat.triangle_normals(), np.tile([0, 0, 1.0], (flat.n_triangles, 1)),
                               atol=ROUND_OFF)


# --------------------------------------------------------------------------- orientation
@pytest.mark.parametrize("name", ["emb", "gv", "gv_coarse"])
def test_normals_point_inward(name, request):
    mesh = request.getfixturevalue(name)
    assert mesh.signed_volume() > 0
    centres = mesh.vertices[mesh.triangles].mean(axis=1)
    inward = np.einsum("ij,ij->i", mesh.triangle_normals(), centres - axis_point(mesh, centres))
    assert (inward < 0).all()


def _fold_sign(mesh):
    """``(xi - zeta) . xi_24`` for every dihedral (S60-S63 text), and |xi|, |zeta|."""
    x1, x2, x3, x4 = (mesh.vertices[mesh.dihedrals[:, k]] for k in range(4))
    xi = np.cross(x2 - x1, x3 - x1)
    zeta = np.cross(x1 - x4, x3 - x4)
    return np.einsum("ij,ij->i", xi - zeta, x4 - x2), xi, zeta


def _cyclic_keys(triangles, n):
    """Integer key of each triangle, invariant under cyclic rotation (not reversal)."""
    t = np.asarray(triangles, dtype=np.int64)
    shift = np.argmin(t, axis=1)
    rows = np.arange(len(t))[:, None]
    rolled = t[rows, (shift[:, None] + np.arange(3)) % 3]
    return (rolled[:, 0] * n + rolled[:, 1]) * n + rolled[:, 2]


@pytest.mark.parametrize("name", ["emb", "gv", "gv_coarse", "flat"])
def test_dihedral_order_matches_fig_s2(name, request):
    mesh = request.getfixturevalue(name)
    d, n = mesh.dihedrals, mesh.n_vertices
    keys = set(_cyclic_keys(mesh.triangles, n).tolist())
    first = _cyclic_keys(d[:, [0, 1, 2]], n)   # (x1, x2, x3)
    second = _cyclic_keys(d[:, [3, 0, 2]], n)  # (x4, x1, x3)
    assert all(k in keys for k in first.tolist())
    assert all(k in keys for k in second.tolist())
    # Every interior edge appears exactly once; x1-x3 is the shared edge.
    assert len(d) == len(mesh.edges) - len(mesh.boundary_edges)
    np.testing.assert_array_equal(
        np.unique(np.sort(d[:, [0, 2]], axis=1), axis=0).shape[0], len(d))


def test_fold_sign_rule_on_sphere(emb):
    # Convex closed surface with inward normals: every fold has sin(theta) > 0 under the
    # SI rule "(xi - zeta) . xi_24 > 0" (S60-S63 text).
    sign, _, _ = _fold_sign(emb)
    assert (sign > 0).all()


def fold_angles(mesh):
    """Signed fold angle theta of every dihedral, sign by the S60-S63 rule."""
    sign, xi, zeta = _fold_sign(mesh)
    norms = np.linalg.norm(xi, axis=1) * np.linalg.norm(zeta, axis=1)
    cos = np.einsum("ij,ij->i", xi, zeta) / norms
    return np.arctan2(np.sign(sign) * np.sqrt(np.clip(1 - cos**2, 0, 1)), cos)


CREASE_TOLERANCE = 0.06
"""Rad. A rim-crease fold of the polyhedron differs from the analytic crease angle
atan(R/H_cone) = 0.761 because the crease triangles are chords: measured 0.723-0.752."""

RING_VALLEY_LIMIT = -0.1
"""Rad. Near-equilateral triangles inscribed in a cylinder cannot form a convex
polyhedron: a circumferential (ring) edge is a chord, lying inside the line joining its
two wing vertices, so its fold is a shallow valley (sin theta < 0) of about
-2 (1 - cos(pi/N)) R / h; measured >= -0.042 at the default size. (On the cones the
same happens, down to ~-0.42 next to the tips, where a ring has only four vertices.)"""


def test_fold_signs_on_gv(gv):
    theta = fold_angles(gv)
    x1, x3 = gv.vertices[gv.dihedrals[:, 0]], gv.vertices[gv.dihedrals[:, 2]]
    z_rim = GV_HEIGHT / 2 - GV_CONE_HEIGHT
    crease = ((np.abs(np.abs(x1[:, 2]) - z_rim) < ROUND_OFF)
              & (np.abs(np.abs(x3[:, 2]) - z_rim) < ROUND_OFF) & (x1[:, 2] * x3[:, 2] > 0))
    ring_count = round(2 * math.pi * (GV_DIAMETER / 2) / GV_DEFAULT_EDGE_LENGTH)
    assert crease.sum() == 2 * ring_count
    exact = math.atan2(GV_DIAMETER / 2, GV_CONE_HEIGHT)
    assert (np.abs(theta[crease] - exact) < CREASE_TOLERANCE).all()
    midpoint = 0.5 * (x1 + x3)
    on_cylinder = np.abs(midpoint[:, 2]) < z_rim - GV_DEFAULT_EDGE_LENGTH
    assert (theta[on_cylinder] > RING_VALLEY_LIMIT).all()
    # Valleys are the ring edges only; the other folds are convex (measured 68%).
    assert (theta > 0).mean() > 0.6


# --------------------------------------------------------------------------- quality
def test_quality_summary(emb, gv, gv_coarse, flat):
    q = {m.name + str(m.n_vertices): quality_summary(m) for m in (emb, gv, gv_coarse, flat)}
    for name, s in q.items():
        print(name, {k: (round(v, 4) if isinstance(v, float) else v) for k, v in s.items()})
    s = quality_summary(gv)
    assert s["n_vertices"] == gv.n_vertices and s["n_triangles"] == gv.n_triangles
    assert s["n_edges"] == len(gv.edges) and s["euler_characteristic"] == 2 and s["closed"]
    assert s["edge_length_min"] <= s["edge_length_mean"] <= s["edge_length_max"]
    # Measured: min angle 54.0 deg / spread 6.5% (EMB), 40.5 deg / 4.2% (GV default),
    # 40.1 deg / 5.1% (GV l=0.6); the thresholds leave room for small code changes.
    for mesh in (gv, gv_coarse):
        s = quality_summary(mesh)
        assert s["angle_min_deg"] > 35 and s["angle_max_deg"] < 100
        assert s["edge_length_spread"] < 0.08
    s = quality_summary(emb)
    assert s["angle_min_deg"] > 50 and s["edge_length_spread"] < 0.08
    s = quality_summary(flat)
    assert s["angle_min_deg"] > 25 and not s["closed"] and s["euler_characteristic"] == 1


# --------------------------------------------------------------------------- io
@pytest.mark.parametrize("suffix", [".off", ".ply"])
@pytest.mark.parametrize("name", ["emb", "gv_coarse", "flat"])
def test_round_trip(name, suffix, request, tmp_path):
    mesh = request.getfixturevalue(name)
    path = tmp_path / f"mesh{suffix}"
    write_mesh(path, mesh)
    back = read_mesh(path)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=0, atol=ROUND_OFF)
    np.testing.assert_array_equal(back.dihedrals, mesh.dihedrals)
    assert back.name == "mesh"


def test_binary_ply_through_meshio(gv_coarse, tmp_path):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "binary.ply"
    meshio.write(path, meshio.Mesh(gv_coarse.vertices, [("triangle", gv_coarse.triangles)]),
                 binary=True)
    back = read_mesh(path)
    np.testing.assert_array_equal(back.triangles, gv_coarse.triangles)
    np.testing.assert_allclose(back.vertices, gv_coarse.vertices, rtol=0, atol=ROUND_OFF)


@pytest.mark.parametrize("suffix, text", [
    (".off", "OFF\n3 1 0\n0 0 0\n1 0 0\n"),                       # truncated
    (".off", "OF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),         # bad header
    (".off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 3\n"),  # quad
    (".off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"),        # index out of range
    (".ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
             "property double z\nelement face 1\nproperty list uchar int vertex_indices\n"
             "end_header\n0 0 0\n1 0 0\n"),                         # truncated
    (".ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty double x\n"),  # no end
])
def test_malformed_files_raise_one_line(suffix, text, tmp_path):
    path = tmp_path / f"bad{suffix}"
    path.write_text(text)
    with pytest.raises(MeshError) as info:
        read_mesh(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    assert message.count(str(path)) == 1


@pytest.mark.parametrize("suffix", [".off", ".ply"])
def test_unreadable_file_names_the_path_once(suffix, tmp_path):
    # str(OSError) repeats the file name; the reader names the file itself, so the
    # message must carry it exactly once (a missing file and a folder both fail to open).
    for path in (tmp_path / f"missing{suffix}", tmp_path / f"folder{suffix}"):
        if path.stem == "folder":
            path.mkdir()
        with pytest.raises(MeshError, match="cannot read") as info:
            read_mesh(path)
        message = str(info.value)
        assert message.count(str(path)) == 1 and "\n" not in message


# --------------------------------------------------------------------------- validation
def test_flipped_triangle_is_rejected(gv_coarse):
    triangles = gv_coarse.triangles.copy()
    triangles[7] = triangles[7, ::-1]
    with pytest.raises(MeshError, match="inconsistent orientation"):
        Mesh(gv_coarse.vertices, triangles)


def test_non_manifold_edge_is_rejected(emb):
    a, b, _ = emb.triangles[0]
    vertices = np.concatenate([emb.vertices, [[0.0, 0.0, 0.0]]])
    triangles = np.concatenate([emb.triangles, [[a, b, emb.n_vertices]]])
    with pytest.raises(MeshError, match="non-manifold edge"):
        Mesh(vertices, triangles)


def test_spheres_touching_at_a_vertex_are_rejected():
    # Two level-2 icospheres, the second's south pole glued onto the first's north pole:
    # every edge has two triangles and the orientation is consistent, so only the vertex
    # check can see that the shared vertex has two closed fans (two discs).
    s = icosphere(1.0, 2)
    north, south = int(np.argmax(s.vertices[:, 2])), int(np.argmin(s.vertices[:, 2]))
    n = s.n_vertices
    keep = np.flatnonzero(np.arange(n) != south)
    remap = np.empty(n, dtype=np.int64)
    remap[keep] = n + np.arange(n - 1)
    remap[south] = north
    upper = s.vertices + (s.vertices[north] - s.vertices[south])
    vertices = np.concatenate([s.vertices, upper[keep]])
    triangles = np.concatenate([s.triangles, remap[s.triangles]])
    with pytest.raises(MeshError, match=f"non-manifold vertex {north}: .* 2 separate fans") \
            as info:
        Mesh(vertices, triangles)
    assert "\n" not in str(info.value)


def test_bowtie_vertex_is_rejected():
    # Open case: two triangles sharing only vertex 0 form two open fans there.
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]]
    with pytest.raises(MeshError, match="non-manifold vertex 0: .* 2 separate fans"):
        Mesh(vertices, [[0, 1, 2], [0, 3, 4]])


@pytest.mark.parametrize("name", ["emb", "gv", "gv_coarse", "flat"])
def test_manifold_meshes_pass_the_vertex_check(name, request):
    # The closed icosphere and gas vesicle (one disc per vertex) and the open sheet (one
    # fan per boundary vertex) are built through the same constructor check; rebuilding
    # and validating must not raise.
    mesh = request.getfixturevalue(name)
    validate(Mesh(mesh.vertices, mesh.triangles, name=name), closed=name != "flat")


def test_open_mesh_where_closed_required(emb, flat):
    with pytest.raises(MeshError, match="must be closed"):
        validate(flat, closed=True)
    holed = Mesh(emb.vertices, emb.triangles[1:], name="holed")
    with pytest.raises(MeshError, match="must be closed"):
        validate(holed, closed=True)
    with pytest.raises(MeshError, match="must be open"):
        validate(emb, closed=False)


def test_outward_orientation_is_rejected(gv_coarse):
    outward = Mesh(gv_coarse.vertices, gv_coarse.triangles[:, ::-1], name="outward")
    assert outward.signed_volume() < 0
    with pytest.raises(MeshError, match="oriented outward") as info:
        validate(outward, closed=True)
    assert "\n" not in str(info.value)


def test_degenerate_triangle_is_rejected(flat):
    # Move a vertex onto the line through two of its triangle's other vertices.
    i, j, k = flat.triangles[len(flat.triangles) // 2]
    vertices = flat.vertices.copy()
    vertices[k] = 0.5 * (vertices[i] + vertices[j])
    with pytest.raises(MeshError, match="degenerate triangle"):
        validate(flat.with_vertices(vertices))


def test_generator_arguments_are_checked():
    with pytest.raises(MeshError):
        gas_vesicle(height=3.0)  # below two cone heights
    with pytest.raises(MeshError):
        icosphere(-1.0, 2)
    with pytest.raises(MeshError):
        sheet(1.0, 0.0, 0.1)
