"""Autodiff membrane forces vs the hand-derived S39-S63 forces and finite differences.

Meshes: EMB (icosphere level 2, 162 vertices), GV (edge 0.9, ~240 vertices, axis from
the cone tips) and a small sheet (m = e_x), each stretched by a random affine map
(~10 %) and every vertex displaced by ~7 % of the mean edge length, so that a, b, c,
theta and the axis components all differ from their reference values. Parameters have
nonzero a3, a4, b1, b2, mu_L != mu and c != 0.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import membrane as mb
from dpdjax.membrane import closed_form as cf
from dpdjax.membrane.lim import deformation_gradient, green_strain
from dpdjax.mesh.generators import gas_vesicle, icosphere, sheet

PARAMS = mb.MembraneParams(area_modulus=50.0, shear_modulus=10.0, a3=-2.0, a4=8.0,
                           b1=0.7, b2=0.75, longitudinal_shear=25.0,
                           anisotropic_stiffness=15.0, bending=7.0,
                           area_penalty=100.0, volume_penalty=200.0)

AGREEMENT = 1e-9
"""Autodiff vs closed form, relative L2 over all vertices. Both are exact formulas in
float64; measured agreement is 1e-16 to 3e-14 (kantor worst: its 1/sin(theta))."""

FD_STEP = 1e-5
"""Central-difference step (positions ~1-4, edges ~0.7-1.2). Error of the difference:
truncation h^2 |U'''|/6 ~ 1e-10 * 50 / 6 ~ 1e-9 and round-off eps |U| / h ~ 2e-16 * 200
/ 1e-5 ~ 4e-9 (|U| <= ~200 here), i.e. ~1e-10 of the force scale (|f| ~ 15-80)."""

FD_TOLERANCE = 1e-6
"""FD vs analytic, absolute error over max |f| of the term;
measured 6e-11 to 2e-9 (worst: the sheet, whose half triangles make U''' largest),
so the margin is ~500x while a wrong coefficient (an O(1) error) still fails."""


# ------------------------------------------------------------------------ fixtures
@functools.cache
def _case(kind):
    mesh = {"emb": lambda: icosphere(4.0, 2),
            "gv": lambda: gas_vesicle(edge_length=0.9),
            "sheet": lambda: sheet(4.0, 3.0, 0.7)}[kind]()
    axis = (1.0, 0.0, 0.0) if kind == "sheet" else None
    ref = mb.reference_geometry(mesh, axis=axis)
    rng = np.random.default_rng({"emb": 1, "gv": 2, "sheet": 3}[kind])
    stretch = np.eye(3) + 0.1 * rng.uniform(-1.0, 1.0, size=(3, 3))
    edge = float(np.mean(np.asarray(ref.edge_length)))
    x = mesh.vertices @ stretch.T + 0.07 * edge * rng.normal(size=mesh.vertices.shape)
    return mesh, ref, jnp.asarray(x)


def _held_axis_energy(positions, ref, params, m_x, m_y):
    """The S14 addition with (m_x, m_y) frozen at given values: its gradient is S39."""
    a, b, c, _ = deformation_gradient(positions, ref)
    exx, exy, eyy = green_strain(a, b, c)
    em_x, em_y = exx * m_x + exy * m_y, exy * m_x + eyy * m_y
    i3, i4 = em_x**2 + em_y**2, m_x * em_x + m_y * em_y
    return jnp.sum(ref.area * (2.0 * (params.longitudinal_shear - params.shear_modulus) * i3
                               + 0.5 * params.anisotropic_stiffness * i4**2))


def _term(name, x, ref):
    """(closed-form force function, energy whose -gradient is the autodiff force)."""
    if name == "anisotropic":
        m_x, m_y = mb.axis_components(x, ref)
        energy = functools.partial(_held_axis_energy, m_x=m_x, m_y=m_y)
        return cf.anisotropic_forces, energy
    return {"lim": (cf.lim_forces, mb.lim_energy),
            "kantor": (cf.kantor_forces, mb.kantor_energy),
            "area_penalty": (cf.area_penalty_forces, mb.area_penalty),
            "volume_penalty": (cf.volume_penalty_forces, mb.volume_penalty)}[name]


def _relative(f, g):
    return float(jnp.linalg.norm(f - g) / jnp.linalg.norm(g))


CASES = [(k, t) for k in ("emb", "gv", "sheet")
         for t in ("lim", "anisotropic", "kantor", "area_penalty", "volume_penalty")
         if not (k == "sheet" and t == "volume_penalty")]


# ------------------------------------------------- closed form vs autodiff vs FD
FD_TERMS = ("lim", "anisotropic", "kantor")


@pytest.mark.parametrize("kind,term", CASES)
def test_term_matches_autodiff_and_finite_differences(kind, term):
    _, ref, x = _case(kind)
    closed_fn, energy = _term(term, x, ref)
    closed = closed_fn(x, ref, PARAMS)
    if term == "anisotropic":   # the library's own held-axis path, not our frozen energy
        auto = -jax.grad(mb.anisotropic_energy)(x, ref, PARAMS, hold_axis=True)
    else:
        auto = -jax.grad(energy)(x, ref, PARAMS)
    assert float(jnp.linalg.norm(auto)) > 0.0
    assert _relative(closed, auto) < AGREEMENT
    if term not in FD_TERMS:
        return
    energy = jax.jit(energy)
    flat = np.random.default_rng(11).choice(x.size, size=6, replace=False)
    fd = []
    for k in flat:
        step = jnp.zeros(x.size).at[k].set(FD_STEP).reshape(x.shape)
        fd.append(-(energy(x + step, ref, PARAMS) - energy(x - step, ref, PARAMS))
                  / (2.0 * FD_STEP))
    fd = np.asarray(fd)
    scale = float(jnp.abs(closed).max())
    for force in (closed, auto):
        assert np.abs(np.asarray(force).reshape(-1)[flat] - fd).max() < FD_TOLERANCE * scale


@pytest.mark.parametrize("kind", ["gv", "sheet"])   # every term is checked per mesh above
def test_total_matches_membrane_forces(kind):
    mesh, ref, x = _case(kind)
    model = mb.MembraneModel(elasticity="orthotropic", bending=True, hold_axis=True,
                             area_penalty=True, volume_penalty=mesh.closed)
    auto = mb.membrane_forces(x, ref, PARAMS, model)
    assert _relative(cf.closed_form_forces(x, ref, PARAMS, model), auto) < AGREEMENT


# --------------------------------------------------------------- SI as printed
def _abc(x1, x2, x3, ref):
    """a, b, c of S38 per triangle from independent vertex arrays (for per-triangle FD)."""
    xi12, xi13 = x2 - x1, x3 - x1
    l = jnp.linalg.norm(xi12, axis=-1)
    a = l / ref.edge_length
    b = (jnp.sum(xi12 * xi13, -1) / (l * ref.edge_length_prime) - a * ref.cos_angle) \
        / ref.sin_angle
    c = jnp.linalg.norm(jnp.cross(xi12, xi13), axis=-1) / (
        l * ref.edge_length_prime * ref.sin_angle)
    return a, b, c


def _fd(fn, vertices, k, h=FD_STEP):
    """Central-difference gradient of per-element scalars ``fn(*vertices)`` w.r.t.
    vertex ``k`` of every element (each element moved independently), ``[e, 3]``."""
    cols = []
    for d in range(3):
        e = jnp.zeros(3).at[d].set(h)
        plus = [v + e if i == k else v for i, v in enumerate(vertices)]
        minus = [v - e if i == k else v for i, v in enumerate(vertices)]
        cols.append((fn(*plus) - fn(*minus)) / (2.0 * h))
    return jnp.stack(cols, axis=-1)


def test_printed_si_derivatives_are_wrong():
    """Evidence for the corrections listed in closed_form's docstring (S45, S48, S63,
    beta_b): the printed formula misses the FD derivative by O(1), the corrected one
    matches it to the FD error.

    Measured (max over the 320 triangles / 480 pairs of the deformed EMB of the
    per-element relative error): S45 printed 1.4, corrected 7e-11; S48 printed 1.4e2,
    corrected 7e-10; S61 with the printed beta_b 1.5 (and exactly -sin(theta) times the
    FD force, to 7e-8); S63 printed (beta_b corrected) 2.7; corrected S60-S63 <= 7e-8;
    S40, S44, S46, S47, S49 as printed <= 2e-9. Per-element FD errors are larger than
    the global ones of FD_TOLERANCE because some per-element derivatives are small.
    """
    _, ref, x = _case("emb")
    tri = ref.triangles
    x1, x2, x3 = (x[tri[:, k]] for k in range(3))
    xi12, xi13 = x2 - x1, x3 - x1
    l = jnp.linalg.norm(xi12, axis=-1)[:, None]
    normal = jnp.cross(xi12, xi13)
    area = 0.5 * jnp.linalg.norm(normal, axis=-1)[:, None]
    l0, l0p = ref.edge_length[:, None], ref.edge_length_prime[:, None]
    cos0, sin0 = ref.cos_angle[:, None], ref.sin_angle[:, None]
    dot = jnp.sum(xi12 * xi13, -1)[:, None]
    _, _, _, _, db, dc = cf.deformation_gradient_derivatives(x, ref)

    def rel(f, g):
        return float(jnp.max(jnp.linalg.norm(f - g, axis=-1) / jnp.linalg.norm(g, axis=-1)))

    verts = (x1, x2, x3)
    fd_b = _fd(lambda p, q, r: _abc(p, q, r, ref)[1], verts, 1)
    printed_s45 = (xi13 / (l * l0p) - dot / (l**3 * l0p) * xi13 - cos0 / (l * l0) * xi13) / sin0
    assert rel(db[:, 1], fd_b) < 1e-8
    assert rel(printed_s45, fd_b) > 0.1

    fd_c = _fd(lambda p, q, r: _abc(p, q, r, ref)[2], verts, 1)
    printed_s48 = jnp.cross(normal, xi13) / (2 * area * l * l0p * sin0) \
        - 2 * area / (l**3 * l0p * sin0) * xi12
    assert rel(dc[:, 1], fd_c) < 1e-8
    assert rel(printed_s48, fd_c) > 0.1

    # the printed S40, S44, S47 (x1) and S46, S49 (x3) are right
    area_fn = lambda p, q, r: 0.5 * jnp.linalg.norm(jnp.cross(q - p, r - p), axis=-1)
    printed_s40 = -jnp.cross(normal, x2 - x3) / (4 * area)
    assert rel(printed_s40, _fd(area_fn, verts, 0)) < 1e-8
    for k in (0, 2):
        assert rel(db[:, k], _fd(lambda p, q, r: _abc(p, q, r, ref)[1], verts, k)) < 1e-8
        assert rel(dc[:, k], _fd(lambda p, q, r: _abc(p, q, r, ref)[2], verts, k)) < 1e-8

    # Kantor, per pair: printed beta_b and printed S63 against the true (autodiff) force.
    dih = ref.dihedrals
    y1, y2, y3, y4 = (x[dih[:, k]] for k in range(4))
    xi = jnp.cross(y2 - y1, y3 - y1)
    zeta = jnp.cross(y1 - y4, y3 - y4)
    cos_t, sin_t = mb.dihedral_angles(x, dih)
    sign_rule = jnp.where(jnp.sum((xi - zeta) * (y4 - y2), -1) > 0, 1.0, -1.0)
    assert bool(jnp.all(sign_rule == jnp.sign(sin_t)))
    kappa, c0, s0 = PARAMS.bending, ref.cos_spontaneous, ref.sin_spontaneous
    beta_printed = kappa * (sin_t * c0 - cos_t * s0)
    nx, nz = jnp.linalg.norm(xi, axis=-1), jnp.linalg.norm(zeta, axis=-1)
    b11 = (-beta_printed * cos_t / nx**2)[:, None]
    b12 = (beta_printed / (nx * nz))[:, None]
    b22 = (-beta_printed * cos_t / nz**2)[:, None]
    f2_printed = b11 * jnp.cross(xi, y3 - y1) + b12 * jnp.cross(zeta, y3 - y1)       # S61
    f4_printed = b11 * jnp.cross(xi, y1 - y3) + b12 * jnp.cross(zeta, y1 - y3)       # S63

    def pair_energies(z1, z2, z3, z4):
        c, s = mb.dihedral_angles(jnp.concatenate([z1, z2, z3, z4]),
                                  jnp.arange(4 * len(dih)).reshape(4, -1).T)
        return kappa * (1 - c * c0 - s * s0)

    fd = [-_fd(pair_energies, (y1, y2, y3, y4), k) for k in range(4)]
    # printed = -sin(theta) x the FD force on x2 (beta_b: sign, and missing 1/sin theta)
    assert rel(f2_printed, -sin_t[:, None] * fd[1]) < 1e-6
    assert rel(f2_printed, fd[1]) > 0.5
    # S63 even with beta_b corrected is wrong (b11 xi x xi31 cannot act on x4) ...
    assert rel(f4_printed / -sin_t[:, None], fd[3]) > 0.1
    # ... and the corrected S60-S63 match FD on every vertex of every pair
    per_pair = cf.kantor_forces(jnp.concatenate([y1, y2, y3, y4]),
                                dataclasses.replace(ref, dihedrals=jnp.arange(
                                    4 * len(dih)).reshape(4, -1).T), PARAMS)
    for k in range(4):
        assert rel(per_pair[k * len(dih):(k + 1) * len(dih)], fd[k]) < 1e-6
    corrected = cf.kantor_forces(x, ref, PARAMS)
    assert _relative(corrected, -jax.grad(mb.kantor_energy)(x, ref, PARAMS)) < AGREEMENT


# --------------------------------------------------------------- held vs exact axis
def test_held_and_exact_axis_differ_on_deformed_gv():
    """Same energy value, forces differ by the dm/dx part that S39 leaves out.

    Measured on this GV: |f_held - f_exact| / |f_exact| = 0.069 (relative L2; 0.096 in
    max-norm), asserted within a factor ~3 so that mesh-generator tweaks pass. Both
    are free of net torque: the held-axis energy of each triangle is a function of its
    own rotation invariants a, b, c (fixed m_x, m_y), so it is torque-free triangle by
    triangle although the force is not the gradient of any energy.
    """
    _, ref, x = _case("gv")
    held = mb.anisotropic_energy(x, ref, PARAMS, hold_axis=True)
    exact = mb.anisotropic_energy(x, ref, PARAMS, hold_axis=False)
    assert float(held) == float(exact)
    f_held = cf.anisotropic_forces(x, ref, PARAMS)
    f_exact = -jax.grad(mb.anisotropic_energy)(x, ref, PARAMS, hold_axis=False)
    difference = _relative(f_held, f_exact)
    assert 0.02 < difference < 0.2, difference
    centre = x.mean(axis=0)
    lever = float(jnp.linalg.norm(x - centre, axis=-1).max())
    for f in (f_held, f_exact):
        torque = jnp.linalg.norm(jnp.sum(jnp.cross(x - centre, f), axis=0))
        assert float(torque) < 1e-10 * lever * float(jnp.linalg.norm(f))
