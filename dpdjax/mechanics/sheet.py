"""SI S3.1, Figs. S3-S5: stretching and shearing of an orthotropic sheet.

A flat rectangular sheet (m = e_x; :data:`SHEET_MODULI`: E_t = 50, E_l = 250,
nu_lt = 0.8, G = 5.7 k_BT0/r_c^2, so nu_tl = nu_lt E_t / E_l = 0.16 by S23), in-plane
only (every z DOF held at 0; no bending energy: the sheet is flat). :func:`moduli`
runs three tests of quasi-static equilibria:

* stretch along x: uniform traction sigma_xx on the left and right sides, consistent
  nodal forces (half of each boundary edge's share to each end); E_l = sigma / eps_xx,
  nu_lt = -eps_yy / eps_xx;
* stretch along y: the same on top and bottom; E_t, nu_tl;
* shear: the affine simple shear u_x = gamma (y - L_y/2) prescribed on the whole
  boundary; sigma_xy = (sum of the x support forces on the top side) / L_x; G.
  Also the SI-like variant with only the top and bottom rows displaced (left/right
  free) for the u_x field of Fig. S5 and its *apparent* modulus.

Strain: measured in the bulk (affine fit of the interior vertices, away from the
sides, rotation removed) and from the mean positions of the sides
(:func:`~.measure.sheet_strains`). With consistent edge loads the linear (CST) element
passes the patch test: the uniform state is an exact discrete equilibrium, so both
agree; with equal forces per boundary vertex (the corners overloaded) they differ
near the corners and the bulk value is the right one. Both are reported (and the
equal-force variant, to show the difference). Stress is nominal (force per reference
side length), strain the Biot (stretch - 1).
"""

from __future__ import annotations

import numpy as np

from .. import elastic
from ..membrane import MembraneModel, MembraneParams
from ..mesh import sheet
from ..mesh.core import Mesh
from .loads import dof_mask, edge_traction_forces, make_load
from .measure import sheet_strains
from .problem import make_problem
from .solve import solve

__all__ = ["YOUNG_T", "YOUNG_L", "POISSON_LT", "POISSON_TL", "SHEAR", "SHEET_MODULI",
           "sheet_params", "moduli"]

YOUNG_T, YOUNG_L, POISSON_LT, SHEAR = 50.0, 250.0, 0.8, 5.7   # SI S3.1
POISSON_TL = POISSON_LT * YOUNG_T / YOUNG_L                   # S23: 0.16
SHEET_MODULI = {"E_t": YOUNG_T, "E_l": YOUNG_L, "nu_lt": POISSON_LT, "nu_tl": POISSON_TL,
                "G": SHEAR}
"""The engineering constants of SI S3.1 (k_BT0/r_c^2)."""

MODEL = MembraneModel(elasticity="orthotropic", bending=False)


def sheet_params() -> MembraneParams:
    """K_a, mu, mu_L, c of the S14 sheet with the :data:`SHEET_MODULI` (S28-S31 inverted)."""
    ka, mu, mul, c = (float(v) for v in elastic.orthotropic_moduli(
        YOUNG_T, YOUNG_L, POISSON_LT, SHEAR))
    return MembraneParams(area_modulus=ka, shear_modulus=mu, longitudinal_shear=mul,
                          anisotropic_stiffness=c)


def _summary(rows, key, target):
    values = np.array([r[key] for r in rows])
    worst = values[np.argmax(np.abs(values - target))]
    return {"target": target, "values": values.tolist(), "worst": float(worst),
            "max_rel_error": float(np.max(np.abs(values / target - 1.0))),
            "small_strain": float(values[0]),
            "small_strain_rel_error": float(abs(values[0] / target - 1.0))}


def moduli(size: tuple[float, float], edge_length: float, strains) -> tuple[dict, Mesh, dict]:
    """The three tests of the module docstring on a ``size`` sheet.

    Args:
      size: ``(L_x, L_y)``.
      edge_length: of the sheet mesh.
      strains: the target strains (stretch) and shears.

    Returns:
      ``(results, mesh, fields)``: the JSON-able results (rows per test; ``"measured"``:
      per constant its target, values and relative errors); the mesh; the displacement
      fields ``{f"x_{eps}", f"y_{eps}", f"shear_{gamma}": [n, 3]}`` (the shear ones of
      the top/bottom-only variant).
    """
    mesh = sheet(*size, edge_length)
    params = sheet_params()
    target = SHEET_MODULI
    # Dead tensile loads stiffen the rotations: pin translations only (make_problem).
    free_sheet = make_problem(mesh, model=MODEL, axis=(1.0, 0.0, 0.0),
                              fixed={"all": "z"}, pin_rigid="translations")
    X = mesh.vertices
    lx, ly = size
    fields = {}

    def stretch(direction):
        sides = ("left", "right") if direction == "x" else ("bottom", "top")
        k = 0 if direction == "x" else 1
        modulus = target["E_l"] if direction == "x" else target["E_t"]
        rows = []
        for eps in strains:
            sigma = modulus * eps
            t = np.zeros(3)
            t[k] = sigma
            forces = (edge_traction_forces(mesh, sides[1], t)
                      + edge_traction_forces(mesh, sides[0], -t))
            eq = solve(free_sheet, params, make_load(free_sheet, forces=forces))
            s = sheet_strains(mesh, eq.positions)
            along, across = s["bulk"][k, k], s["bulk"][1 - k, 1 - k]
            b_along, b_across = s["boundary"][k], s["boundary"][1 - k]
            rows.append({"sigma": sigma, "strain": along, "strain_across": across,
                         "strain_boundary": b_along, "strain_across_boundary": b_across,
                         "shear_strain_bulk": 2 * s["bulk"][0, 1],
                         "modulus": sigma / along, "poisson": -across / along,
                         "residual": eq.residual, "iterations": eq.iterations})
            fields[f"{direction}_{eps}"] = eq.positions - X
        # the same largest load as equal forces per side vertex (corners overloaded)
        n_side = [len(mesh.groups[sd]) for sd in sides]
        side_length = ly if direction == "x" else lx
        forces = np.zeros_like(X)
        for sd, sign, count in zip(sides, (-1.0, 1.0), n_side):
            forces[mesh.groups[sd], k] += sign * modulus * strains[-1] * side_length / count
        eq = solve(free_sheet, params, make_load(free_sheet, forces=forces))
        s = sheet_strains(mesh, eq.positions)
        equal = {"strain_bulk": s["bulk"][k, k], "strain_boundary": s["boundary"][k],
                 "modulus_bulk": modulus * strains[-1] / s["bulk"][k, k],
                 "modulus_boundary": modulus * strains[-1] / s["boundary"][k]}
        return rows, equal

    rows_x, equal_x = stretch("x")
    rows_y, equal_y = stretch("y")

    # shear: affine boundary, and top/bottom rows only
    boundary = np.zeros(mesh.n_vertices, dtype=bool)
    boundary[mesh.boundary_vertices] = True
    clamp_all = dof_mask(mesh, {"all": "z"})
    clamp_all[boundary, :2] = True
    affine = make_problem(mesh, model=MODEL, axis=(1.0, 0.0, 0.0), fixed=clamp_all)
    clamp_tb = dof_mask(mesh, {"all": "z", "top": "xy", "bottom": "xy"})
    top_bottom = make_problem(mesh, model=MODEL, axis=(1.0, 0.0, 0.0), fixed=clamp_tb)
    top = mesh.groups["top"]
    rows_shear = []
    for gamma in strains:
        disp = np.zeros_like(X)
        disp[:, 0] = gamma * (X[:, 1] - 0.5 * ly)
        eq = solve(affine, params, make_load(affine, displacements=disp))
        sigma = eq.reactions[top, 0].sum() / lx
        s = sheet_strains(mesh, eq.positions)
        eq2 = solve(top_bottom, params, make_load(top_bottom, displacements=disp))
        sigma2 = eq2.reactions[top, 0].sum() / lx
        s2 = sheet_strains(mesh, eq2.positions)
        rows_shear.append({"gamma": gamma, "sigma": sigma, "gamma_bulk": 2 * s["bulk"][0, 1],
                           "modulus": sigma / gamma,
                           "top_bottom_sigma": sigma2,
                           "top_bottom_gamma_bulk": 2 * s2["bulk"][0, 1],
                           "top_bottom_apparent_modulus": sigma2 / gamma})
        fields[f"shear_{gamma}"] = eq2.positions - X

    results = {
        "mesh": {"vertices": mesh.n_vertices, "size": size, "edge_length": edge_length},
        "input": dict(target),
        "stretch_x": rows_x, "stretch_y": rows_y, "shear": rows_shear,
        "equal_force_corners": {"x": equal_x, "y": equal_y},
        "measured": {
            "E_l": _summary(rows_x, "modulus", target["E_l"]),
            "nu_lt": _summary(rows_x, "poisson", target["nu_lt"]),
            "E_t": _summary(rows_y, "modulus", target["E_t"]),
            "nu_tl": _summary(rows_y, "poisson", target["nu_tl"]),
            "G": _summary(rows_shear, "modulus", target["G"]),
            "G_apparent_top_bottom_only": _summary(rows_shear,
                                                   "top_bottom_apparent_modulus",
                                                   target["G"]),
        },
        "bulk_vs_boundary_max_difference": float(max(
            abs(r["strain"] / r["strain_boundary"] - 1) for r in rows_x + rows_y)),
    }
    return results, mesh, fields
