"""Eigenmodes by autodiff Hessian (dpdjax.eigenmodes)."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest

from dpdjax import eigenmodes as em, units
from dpdjax.membrane import MembraneModel, MembraneParams
from dpdjax.mesh import gas_vesicle, icosphere

EXPERIMENTS = pathlib.Path(__file__).resolve().parents[1] / "experiments"
TABLE_EMB = units.emb_parameters()
TABLE_GV = units.gv_parameters()
EMB = MembraneParams(area_modulus=TABLE_EMB["area_modulus"].model,
                     shear_modulus=TABLE_EMB["shear_modulus"].model,
                     bending=TABLE_EMB["bending"].model)
GV = MembraneParams(area_modulus=TABLE_GV["area_modulus"].model,
                    shear_modulus=TABLE_GV["shear_modulus"].model,
                    longitudinal_shear=TABLE_GV["longitudinal_shear"].model,
                    anisotropic_stiffness=TABLE_GV["anisotropic_stiffness"].model,
                    bending=TABLE_GV["bending"].model)


@pytest.fixture(scope="module")
def emb_modes():
    mesh = icosphere(4.0, 2)
    dense = em.eigenmodes(mesh, EMB, shell_density=3.31, thickness=0.06, k=12,
                          units=units.EMB_UNITS, method="dense")
    sparse = em.eigenmodes(mesh, EMB, shell_density=3.31, thickness=0.06, k=12,
                           units=units.EMB_UNITS, method="sparse")
    return mesh, dense, sparse


def test_six_rigid_modes_at_zero(emb_modes):
    """Six |omega^2| below RIGID_TOLERANCE (1e-8) of the first elastic one, and those
    six span the rigid motions (1e-6: eigenvectors of a 6-fold degenerate cluster are
    any basis of it, accurate to round-off / gap)."""
    mesh, dense, sparse = emb_modes
    for modes in (dense, sparse):
        assert modes.rigid_ratio < em.RIGID_TOLERANCE
        assert modes.omega2[6] > 0
        assert em.rigid_overlap(mesh, modes) < 1e-6


def test_dense_and_sparse_agree(emb_modes):
    """Same elastic eigenvalues from jax.hessian + eigh and from the coloured sparse
    Hessian + shift-invert Lanczos: 1e-9 relative (both exact to round-off)."""
    _, dense, sparse = emb_modes
    np.testing.assert_allclose(sparse.omega2[6:], dense.omega2[6:], rtol=1e-9)


def test_mass_and_units(emb_modes):
    """Lumped mass sums to rho_s h A; SI frequency = model frequency / tau."""
    mesh, dense, _ = emb_modes
    assert dense.mass.sum() == pytest.approx(3.31 * 0.06 * mesh.area(), rel=1e-12)
    assert dense.frequency_si[6] == pytest.approx(
        dense.frequency_model[6] / units.EMB_UNITS.time, rel=1e-12)
    assert dense.frequency_physical[6] == pytest.approx(
        dense.frequency_si[6] / np.sqrt(units.EMB_UNITS.f_scale), rel=1e-12)


def test_gv_circumferential_modes_are_softer():
    """SI S1 (after S32): circumferential bending of the GV is softer than axial. The
    lowest elastic modes are cross-section (n >= 2) modes, and the first axial mode
    (n = 0, 1 or mostly axial motion), if any among the lowest 24, comes later."""
    mesh = gas_vesicle(4.0, 14.3, 2.1, edge_length=0.8)
    modes = em.eigenmodes(mesh, GV, MembraneModel(elasticity="orthotropic"),
                          shell_density=3.97, thickness=0.057, k=24, method="dense")
    assert modes.rigid_ratio < em.RIGID_TOLERANCE
    cylinder = np.zeros(mesh.n_vertices, dtype=bool)
    cylinder[mesh.groups["cylinder"]] = True
    kinds = em.classify_cylinder_modes(mesh, modes.shapes, cylinder)
    elastic = kinds[6:]
    assert elastic[0]["kind"] == "circumferential" and elastic[0]["n"] >= 2
    first_axial = next((i for i, k in enumerate(elastic) if k["kind"] == "axial"), None)
    assert first_axial is None or first_axial > 0


@pytest.mark.slow
def test_eigenmodes_experiment_quick(tmp_path):
    spec = importlib.util.spec_from_file_location("eig", EXPERIMENTS / "eigenmodes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    res = module.run(quick=True, out_dir=tmp_path, plot=False)
    assert res["emb"]["rigid_ratio"] < em.RIGID_TOLERANCE
    assert res["gv"]["rigid_ratio"] < em.RIGID_TOLERANCE
    assert res["gv"]["circumferential_softer"]
    # the JSON holds the numbers the run returned (round trip through the file)
    saved = json.loads((tmp_path / "eigenmodes.json").read_text())
    assert saved["emb"]["rigid_ratio"] == res["emb"]["rigid_ratio"]
    assert saved["gv"]["circumferential_softer"] == res["gv"]["circumferential_softer"]
