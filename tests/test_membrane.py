"""Membrane energies S9/S14/S33 and their autodiff forces: physical properties.

The cross-check against the closed-form forces S39-S63 is in test_closed_form.py.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import membrane as mb
from dpdjax.mesh.generators import gas_vesicle, icosphere, sheet

RNG = np.random.default_rng(7)
PARAMS = mb.MembraneParams(area_modulus=300.0, shear_modulus=80.0, a3=-2.0, a4=8.0,
                           b1=0.7, b2=0.75, longitudinal_shear=35.0,
                           anisotropic_stiffness=450.0, bending=20.0,
                           area_penalty=50.0, volume_penalty=70.0)
ALL_ON = mb.MembraneModel(elasticity="orthotropic", bending=True, area_penalty=True,
                          volume_penalty=True)


@functools.cache
def _meshes():
    return {"emb": icosphere(4.0, 2), "gv": gas_vesicle(edge_length=1.0),
            "sheet": sheet(6.0, 5.0, 0.8)}


def _setup(kind):
    mesh = _meshes()[kind]
    axis = (1.0, 0.0, 0.0) if kind == "sheet" else None
    return mesh, mb.reference_geometry(mesh, axis=axis)


def _model(kind, **kw):
    # Isotropic S9 for the microbubble, orthotropic S14 for the GV (axis from the cone
    # tips) and the sheet (m = e_x); penalties need a closed surface.
    closed = kind != "sheet"
    return mb.MembraneModel(elasticity="lim" if kind == "emb" else "orthotropic",
                            area_penalty=closed, volume_penalty=closed, **kw)


def _deformed(mesh, amplitude=0.08, seed=0):
    rng = np.random.default_rng(seed)
    stretch = np.diag([1.03, 0.98, 1.01])
    x = mesh.vertices @ stretch + amplitude * rng.normal(size=mesh.vertices.shape)
    return jnp.asarray(x)


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["emb", "gv", "sheet"])
def test_stress_free_state_has_zero_energy_and_force(kind):
    mesh, ref = _setup(kind)
    x = jnp.asarray(mesh.vertices)
    terms = mb.energy_terms(x, ref, PARAMS, _model(kind))
    forces = mb.membrane_forces(x, ref, PARAMS, _model(kind))
    # Round-off only: energies are sums of O(1e3) terms of size ~K_a A0 eps^2 with
    # eps ~ 1e-16; forces are K_a l0 * O(1e-15). Bounds 1e-9 are far above that and far
    # below any physical strain energy (a strain of 1e-4 gives ~1e-3 here).
    for name, value in terms.items():
        assert abs(float(value)) < 1e-9, (name, float(value))
    assert float(jnp.max(jnp.abs(forces))) < 1e-9


@pytest.mark.parametrize("kind", ["emb", "gv", "sheet"])
def test_rigid_motion_invariance(kind):
    mesh, ref = _setup(kind)
    model = _model(kind)
    x = _deformed(mesh)
    moved = x @ jnp.asarray(_rotation(1)).T + jnp.array([3.0, -2.0, 7.5])
    if kind == "sheet":
        # the sheet's axis m = e_x is a fixed lab vector, so only translations (and
        # rotations about e_x) leave its energy unchanged.
        turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.8, 0.6]])
        moved = x @ jnp.asarray(turn).T + jnp.array([3.0, -2.0, 7.5])
    e0 = mb.membrane_energy(x, ref, PARAMS, model)
    e1 = mb.membrane_energy(moved, ref, PARAMS, model)
    # Relative 1e-12: the same sums in a rotated frame differ by rounding only.
    assert float(e1) == pytest.approx(float(e0), rel=1e-12)


@pytest.mark.parametrize("kind", ["emb", "gv"])
def test_zero_net_force_and_torque(kind):
    # U is invariant under rigid motions (exact-axis gradient), hence sum f = 0 and
    # sum x cross f = 0. Tolerance: 1e-10 of sum |f| and of sum |x||f| (round-off).
    mesh, ref = _setup(kind)
    x = _deformed(mesh)
    f = mb.membrane_forces(x, ref, PARAMS, _model(kind))
    scale = float(jnp.sum(jnp.linalg.norm(f, axis=1)))
    assert float(jnp.linalg.norm(f.sum(0))) < 1e-10 * scale
    torque = jnp.cross(x, f).sum(0)
    lever = float(jnp.sum(jnp.linalg.norm(x, axis=1) * jnp.linalg.norm(f, axis=1)))
    assert float(jnp.linalg.norm(torque)) < 1e-10 * lever


def test_held_axis_force_differs_from_exact_but_is_force_and_torque_free():
    # Holding (m_x, m_y) fixed in each triangle's own basis (S39) makes every
    # triangle's energy a function of its intrinsic a, b, c only, so the held force is
    # still free of net force and torque; it differs from the exact gradient by the
    # part that flows through m (the tips and the triangle orientations).
    mesh, ref = _setup("gv")
    x = _deformed(mesh, amplitude=0.1, seed=3)
    exact = mb.membrane_forces(x, ref, PARAMS, _model("gv"))
    held = mb.membrane_forces(x, ref, PARAMS, _model("gv", hold_axis=True))
    assert float(mb.membrane_energy(x, ref, PARAMS, _model("gv", hold_axis=True))) == (
        pytest.approx(float(mb.membrane_energy(x, ref, PARAMS, _model("gv"))), rel=1e-14))
    lever = float(jnp.sum(jnp.linalg.norm(x, axis=1) * jnp.linalg.norm(held, axis=1)))
    assert float(jnp.linalg.norm(jnp.cross(x, held).sum(0))) < 1e-10 * lever
    assert float(jnp.linalg.norm(held.sum(0))) < 1e-10 * lever
    # The through-m part is not small on a 10%-perturbed shell: >1% of the force.
    assert float(jnp.linalg.norm(held - exact) / jnp.linalg.norm(exact)) > 1e-2


@pytest.mark.parametrize("kind, hold_axis", [
    ("emb", False), ("gv", False), ("sheet", False), ("gv", True), ("sheet", True)])
def test_forces_against_finite_differences(kind, hold_axis):
    """-dU/dx against central differences of U, all terms on, 12 random coordinates.

    For hold_axis=True the force is the gradient at fixed m, so the finite difference
    is taken of U with m frozen at the unperturbed shape. Step h = 1e-6 (positions
    ~1-10): truncation h^2 U''' ~ 1e-10, rounding eps U / h ~ 1e-8 of |f| at worst;
    tolerance 1e-6 relative to the largest force component.
    """
    mesh, ref = _setup(kind)
    model = _model(kind, hold_axis=hold_axis)
    x = _deformed(mesh, seed=11)
    f = np.asarray(mb.membrane_forces(x, ref, PARAMS, model))
    if hold_axis:
        m_x, m_y = mb.axis_components(x, ref)

        def energy(y):
            frozen = functools.partial(_frozen_axis_energy, m_x=m_x, m_y=m_y)
            return frozen(y, ref, PARAMS, model)
    else:
        def energy(y):
            return mb.membrane_energy(y, ref, PARAMS, model)
    energy = jax.jit(energy)
    h = 1e-6
    fmax = np.abs(f).max()
    for flat in RNG.choice(x.size, size=12, replace=False):
        i, k = divmod(int(flat), 3)
        fd = (energy(x.at[i, k].add(h)) - energy(x.at[i, k].add(-h))) / (2 * h)
        assert -float(fd) == pytest.approx(f[i, k], abs=1e-6 * fmax)


def _frozen_axis_energy(y, ref, params, model, m_x, m_y):
    """Total energy with the per-triangle axis components fixed to (m_x, m_y)."""
    terms = mb.energy_terms(y, ref, params, mb.MembraneModel(
        elasticity="lim", bending=model.bending, area_penalty=model.area_penalty,
        volume_penalty=model.volume_penalty))
    a, b, c, _ = mb.deformation_gradient(y, ref)
    exx, exy, eyy = 0.5 * (a * a - 1), 0.5 * a * b, 0.5 * (b * b + c * c - 1)
    em_x, em_y = exx * m_x + exy * m_y, exy * m_x + eyy * m_y
    i3, i4 = em_x**2 + em_y**2, m_x * em_x + m_y * em_y
    aniso = jnp.sum(ref.area * (2 * (params.longitudinal_shear - params.shear_modulus) * i3
                                + 0.5 * params.anisotropic_stiffness * i4**2))
    return sum(terms.values()) + aniso


def test_small_strain_equivalence_with_cst():
    """S9 -> S8 as strain -> 0 (S11-S12): |U_S9/U_S8 - 1| = O(strain)."""
    mesh, ref = _setup("sheet")
    params = mb.MembraneParams(area_modulus=300.0, shear_modulus=80.0)
    x0 = np.asarray(mesh.vertices)
    direction = np.array([[0.8, 0.3, 0.0], [0.3, -0.5, 0.0], [0.0, 0.0, 0.0]])
    errors = []
    for strain in (1e-2, 1e-3, 1e-4):
        x = jnp.asarray(x0 @ (np.eye(3) + strain * direction).T)
        ratio = float(mb.lim_energy(x, ref, params) / mb.cst_energy(x, ref, params))
        errors.append(abs(ratio - 1.0))
    # O(strain): the error must shrink ~10x per decade and stay below 3 x strain.
    assert errors[0] < 3e-2 and errors[1] < 3e-3 and errors[2] < 3e-4
    assert errors[1] < errors[0] / 5 and errors[2] < errors[1] / 5


def test_orthotropic_reduces_to_lim_on_sheet():
    # m = e_x, mu_L = mu, c = 0: S14 is S9 exactly (the extra term vanishes identically).
    mesh, ref = _setup("sheet")
    params = PARAMS._replace(longitudinal_shear=PARAMS.shear_modulus, anisotropic_stiffness=0.0)
    x = _deformed(mesh, seed=5)
    ortho = mb.orthotropic_energy(x, ref, params)
    assert float(ortho) == pytest.approx(float(mb.lim_energy(x, ref, params)), rel=1e-14)
    f_ortho = mb.membrane_forces(x, ref, params, mb.MembraneModel("orthotropic", bending=False))
    f_lim = mb.membrane_forces(x, ref, params, mb.MembraneModel("lim", bending=False))
    np.testing.assert_allclose(f_ortho, f_lim, atol=1e-12 * float(jnp.abs(f_lim).max()))


def test_uniaxial_sheet_stretch_energy_matches_elastic_tensor():
    # A homogeneous small strain eps of the sheet along m = e_x stores
    # (1/2) eps:C:eps x area with the S13 tensor; relative O(strain) deviation.
    from dpdjax import elastic
    mesh, ref = _setup("sheet")
    params = PARAMS._replace(a3=0.0, a4=0.0, b1=0.0, b2=0.0)
    eps = np.array([[1e-4, 3e-5], [3e-5, -4e-5]])
    grad = np.eye(3)
    grad[:2, :2] += eps
    x = jnp.asarray(mesh.vertices @ grad.T)
    tensor = np.asarray(elastic.elastic_tensor(params.area_modulus, params.shear_modulus,
                                               params.longitudinal_shear,
                                               params.anisotropic_stiffness))
    expected = 0.5 * np.einsum("ij,ijkl,kl->", eps, tensor, eps) * mesh.area()
    got = float(mb.orthotropic_energy(x, ref, params))
    assert got == pytest.approx(expected, rel=2e-3)


def test_reference_can_differ_from_start_and_constant_theta0():
    mesh = _meshes()["emb"]
    ref = mb.reference_geometry(mesh)
    params = mb.MembraneParams(area_modulus=100.0, shear_modulus=30.0, bending=10.0)
    shrunk = jnp.asarray(0.97 * mesh.vertices)
    # Uniform shrink by s: alpha = s^2 - 1 on every triangle, beta = 0, angles unchanged.
    expected = 0.5 * 100.0 * (0.97**2 - 1) ** 2 * mesh.area()
    assert float(mb.lim_energy(shrunk, ref, params)) == pytest.approx(expected, rel=1e-12)
    assert abs(float(mb.kantor_energy(shrunk, ref, params))) < 1e-10
    # A constant theta0 = 0 (flat preferred shape) makes the sphere cost bending energy
    # kappa_b sum (1 - cos theta); theta0 from the mesh costs none.
    flat = mb.reference_geometry(mesh, spontaneous_angle=0.0)
    cos_t, _ = mb.dihedral_angles(jnp.asarray(mesh.vertices), jnp.asarray(mesh.dihedrals))
    assert float(mb.kantor_energy(jnp.asarray(mesh.vertices), flat, params)) == pytest.approx(
        10.0 * float(jnp.sum(1 - cos_t)), rel=1e-12)


def test_float32_path():
    # float32 inputs give float32 forces close to float64 ones: relative L2 error at
    # the level of float32 rounding amplified by cancellation in strain (eps ~ 1e-2):
    # 1e-7 / 1e-2 ~ 1e-5; bound 1e-3.
    mesh, ref = _setup("gv")
    model = _model("gv")
    x = _deformed(mesh, seed=2)
    f64 = mb.membrane_forces(x, ref, PARAMS, model)
    ref32 = jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, ref)
    params32 = mb.MembraneParams(*(jnp.float32(v) for v in PARAMS))
    f32 = mb.membrane_forces(x.astype(jnp.float32), ref32, params32, model)
    assert f32.dtype == jnp.float32
    err = float(jnp.linalg.norm(f32 - f64) / jnp.linalg.norm(f64))
    assert err < 1e-3, err


def test_parameter_gradient_flows():
    # d U / d K_a of S9 equals (1/2) sum A0 (alpha^2 + a3 alpha^3 + a4 alpha^4), linear in K_a.
    mesh, ref = _setup("emb")
    x = _deformed(mesh)
    grad = jax.grad(lambda p: mb.membrane_energy(x, ref, p, ALL_ON))(PARAMS)
    alpha, _ = mb.invariants(*mb.deformation_gradient(x, ref)[:3])
    expected = 0.5 * jnp.sum(ref.area * (alpha**2 + PARAMS.a3 * alpha**3 + PARAMS.a4 * alpha**4))
    assert float(grad.area_modulus) == pytest.approx(float(expected), rel=1e-12)


def test_bad_model_rejected():
    with pytest.raises(ValueError, match="MembraneModel.elasticity"):
        mb.MembraneModel(elasticity="neo-hookean")
    with pytest.raises(ValueError, match="tips"):
        mb.reference_geometry(_meshes()["sheet"], axis="tips")
    mesh, ref = _setup("sheet")
    with pytest.raises(ValueError, match="closed mesh"):
        mb.membrane_energy(jnp.asarray(mesh.vertices), ref, PARAMS,
                           mb.MembraneModel(volume_penalty=True))


@pytest.mark.parametrize("kind", ["emb", "gv", "sheet"])
def test_fold_angles_equal_dihedral_angles(kind):
    # The fast Kantor form (per-triangle normals, xi . xi_14 sine) is the same function
    # as the Fig. S2 definition: equal to round-off on a deformed mesh.
    mesh, ref = _setup(kind)
    x = _deformed(mesh, seed=4)
    from dpdjax.membrane.kantor import fold_angles
    fast = fold_angles(x, ref)
    plain = mb.dihedral_angles(x, ref.dihedrals)
    for a, b in zip(fast, plain):
        np.testing.assert_allclose(a, b, atol=1e-13)
