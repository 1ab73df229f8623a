"""Shell observables (dpdjax.shell_observables) on constructed configurations: the
point-in-mesh test, the leak count, vertex area vectors and the wall pressures.

Tolerances: the winding number is a sum of ~1,300 solid angles over 4 pi, exact for a
closed mesh up to round-off (1e-10 leaves ~1e5 ulp); area sums are at float64 round-off
(1e-12 relative); the wall pressures are exact sums of constructed pair forces
(1e-12 relative).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import shell_observables as so
from dpdjax.dpd.forces import PairTerms
from dpdjax.mesh import icosphere, sheet

RADIUS = 4.0


@pytest.fixture(scope="module")
def sphere():
    mesh = icosphere(RADIUS, 3)
    return jnp.asarray(mesh.vertices), jnp.asarray(mesh.triangles)


def _directions(n, seed):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_winding_number_inside_and_outside(sphere):
    vertices, triangles = sphere
    d = _directions(20, 0)
    # the inscribed polyhedron's faces lie within 1 - cos(edge / R) ~ 1 % of R of the
    # sphere: 0.9 R is inside it, 1.1 R outside
    inside = np.concatenate([[[0.0, 0.0, 0.0]], 0.5 * RADIUS * d, 0.9 * RADIUS * d])
    outside = np.concatenate([1.1 * RADIUS * d, 3.0 * RADIUS * d, [[100.0, 0.0, 0.0]]])
    w_in = np.asarray(so.winding_number(jnp.asarray(inside), vertices, triangles))
    w_out = np.asarray(so.winding_number(jnp.asarray(outside), vertices, triangles))
    # +-1 inside (the sign is the mesh's orientation), the same for every point
    np.testing.assert_allclose(np.abs(w_in), 1.0, atol=1e-10)
    assert len(set(np.sign(w_in))) == 1
    np.testing.assert_allclose(w_out, 0.0, atol=1e-10)
    # batching changes nothing
    np.testing.assert_allclose(
        np.asarray(so.winding_number(jnp.asarray(inside), vertices, triangles, batch_size=7)),
        w_in, rtol=0, atol=1e-12)


def test_count_leaks_finds_the_planted_beads(sphere):
    vertices, triangles = sphere
    box = np.array([20.0, 20.0, 20.0])
    # the shell centred at x = 1: it crosses the periodic boundary, so the beads inside
    # it near x = 0 are wrapped to x ~ 20 (the count must use minimum images)
    centre = np.array([1.0, 10.0, 10.0])
    shell = vertices + jnp.asarray(centre)
    d = _directions(40, 1)
    gas_in = centre + 0.6 * RADIUS * d[:12]
    gas_out = centre + 1.5 * RADIUS * d[12:15]                 # 3 gas beads outside
    water_out = centre + 1.3 * RADIUS * d[15:35]
    water_in = centre + 0.4 * RADIUS * d[35:37]                # 2 water beads inside
    water_far = np.array([[11.0, 1.0, 1.0], [15.0, 18.0, 3.0]])  # outside the bounding box
    positions = np.mod(np.concatenate([gas_in, gas_out, water_out, water_in, water_far]),
                       box)
    assert np.any(positions[:12, 0] > 15.0)                    # some gas wrapped
    species = np.array([1] * 15 + [0] * 24)
    gas_index = jnp.arange(15)
    # compiled, as the runner calls it (Job.leak_count): one program per capacity instead
    # of ~60 op-by-op dispatches, each compiled on its own
    count_leaks = jax.jit(so.count_leaks, static_argnames=("water_id", "capacity"))
    out = count_leaks(jnp.asarray(positions), jnp.asarray(species), shell, triangles,
                      jnp.asarray(box), gas_index, water_id=0, capacity=32)
    assert int(out["gas_outside"]) == 3
    assert int(out["water_inside"]) == 2
    # candidates: the water beads in the padded bounding box, at least the two inside and
    # at most the 22 near ones (a bead at 1.3 R is in the box only along some directions)
    assert 2 <= int(out["water_candidates"]) <= 22
    leaked = np.flatnonzero(np.asarray(out["leaked"]))
    np.testing.assert_array_equal(leaked, [12, 13, 14, 35, 36])
    # a capacity below the candidates is reported, not hidden
    small = count_leaks(jnp.asarray(positions), jnp.asarray(species), shell, triangles,
                        jnp.asarray(box), gas_index, water_id=0, capacity=1)
    assert int(small["water_candidates"]) > 1


def test_vertex_area_vectors_close_and_sum_to_the_area(sphere):
    vertices, triangles = sphere
    a = np.asarray(so.vertex_area_vectors(vertices, triangles))
    area = float(so.surface_area(vertices, triangles))
    # closed surface: the area vectors sum to zero
    np.testing.assert_allclose(a.sum(0), 0.0, atol=1e-12 * area)
    # each vertex's vector is a third of its triangles' vectors: the norms add up to
    # at most the area (triangle inequality), close to it on a fine sphere (adjacent
    # normals differ by ~edge / R = 0.15 rad: a deficit ~ angle^2 / 2 ~ 1 %)
    norms = np.linalg.norm(a, axis=1).sum()
    assert norms <= area * (1 + 1e-12)
    assert norms == pytest.approx(area, rel=0.02)
    # a flat sheet: all vectors parallel, so the norms add up to the area exactly
    flat = sheet(4.0, 3.0, 0.5)
    x, t = jnp.asarray(flat.vertices), jnp.asarray(flat.triangles)
    flat_norms = np.linalg.norm(np.asarray(so.vertex_area_vectors(x, t)), axis=1).sum()
    assert flat_norms == pytest.approx(float(so.surface_area(x, t)), rel=1e-12)
    assert float(so.surface_area(x, t)) == pytest.approx(12.0, rel=1e-12)


def test_wall_pressures_of_constructed_pairs(sphere):
    vertices, triangles = sphere
    n = vertices.shape[0]
    a = np.asarray(so.vertex_area_vectors(vertices, triangles))
    norm = np.linalg.norm(a, axis=1)
    # the vertex area vectors point the same way on every vertex (the mesh's
    # orientation); "inward" below is along them, as wall_pressures takes it
    inward = a / norm[:, None]
    assert np.all(np.sum(inward * np.asarray(vertices), axis=1) < 0) or np.all(
        np.sum(inward * np.asarray(vertices), axis=1) > 0)
    # one water bead per vertex on the far side, one gas bead on the near side, each
    # at 0.5 r_c along the vertex normal, pushing the vertex with a repulsion of 2
    # (water) and 3 (gas); plus pairs that must not count: a shell-shell pair, a masked
    # slot, a padded slot
    v = np.asarray(vertices)
    water = v - 0.5 * inward
    gas = v + 0.5 * inward
    positions = np.concatenate([v, water, gas])
    species = np.array([2] * n + [0] * n + [1] * n)            # water 0, gas 1, shell 2
    idx = np.arange(n)
    i = np.concatenate([idx, idx, [0, 1, 0]])
    j = np.concatenate([n + idx, 2 * n + idx, [1, n + 1, 3 * n]])
    separation = positions[np.minimum(i, 3 * n - 1)] - positions[np.minimum(j, 3 * n - 1)]
    r = np.linalg.norm(separation, axis=1)
    r[r == 0] = 1.0
    conservative = np.concatenate([np.full(n, 2.0), np.full(n, 3.0), [5.0, 7.0, 11.0]])
    mask = np.concatenate([np.ones(2 * n, bool), [True, False, False]])
    zeros = np.zeros_like(conservative)
    terms = PairTerms(jnp.asarray(i), jnp.asarray(j), jnp.asarray(mask),
                      jnp.asarray(separation), jnp.asarray(conservative * mask),
                      jnp.asarray(zeros), jnp.asarray(zeros), jnp.asarray(1.0 / r))
    p = np.asarray(so.wall_pressures(terms, jnp.asarray(species), vertices, triangles, 3))
    # water pushes each vertex along +inward with 2, the gas along -inward with 3:
    # p = sum_v f_v . n_v / sum_v |a_v| = +-(n f) / sum |a_v|; the shell exerts nothing
    total = norm.sum()
    np.testing.assert_allclose(p, [2.0 * n / total, -3.0 * n / total, 0.0], rtol=1e-12,
                               atol=1e-12)
    # with a random force on every pair, the total wall pressure changes and the
    # conservative part alone (``magnitude``) is the same as before, to round-off
    noisy = terms._replace(random=jnp.asarray(np.full_like(zeros, 0.75) * mask))
    wall = lambda magnitude=None: np.asarray(so.wall_pressures(
        noisy, jnp.asarray(species), vertices, triangles, 3, magnitude))
    assert not np.allclose(wall(), p)
    np.testing.assert_allclose(wall(noisy.conservative), p, rtol=1e-12, atol=1e-12)
