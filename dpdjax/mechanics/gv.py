"""SI S3.3, Fig. S7: stretching, torsion and compression of a gas vesicle.

Quasi-static equilibria of the Table S3 GV shell (:func:`~.shells.gv_params`: GV unit
set, D_0 = 4, H = 14.3, H_cone = 2.1 r_c), orthotropic S14 with the axis from the cone
tips (S55, exact gradient) plus Kantor bending S33. Engineering constants of the
model: E_t, E_l, nu_lt, G from S28-S31 (:func:`~.shells.orthotropic_constants`).
Strains are those of the middle half of the cylinder (|z| < H_cyl / 4, away from the
cone junctions) in the shape's own axis frame (:func:`~.measure.cylinder_strains`):
the axial eps_zz the least-squares slope - 1 of z vs z_0, the hoop eps_phiphi the mean
r / r_0 - 1.

* :func:`stretching`: total force F along +z on the top cap vertices and -z on the
  bottom cap (equal shares; the caps include the rims); E_l = F / (2 pi R_0 eps_zz)
  (S74) and nu_lt = -eps_phiphi / eps_zz (S75).
* :func:`torsion`: both caps held rigidly (every DOF prescribed) and turned by
  +-theta/2 about the axis; gamma = R_0 theta / H_cyl^0; the torque T about the axis
  is the sum of r x (support force) over the top cap; the shear stress of a thin tube
  sigma_phiz = T / (2 pi R_0^2); G = sigma / gamma (Fig. S7a).
* :func:`compression`: pressure dp; the whole-GV dV/V_0 and the volumetric strain of
  the middle of the cylinder (eps_zz + 2 eps_phiphi, as S78 assumes) against S78.
"""

from __future__ import annotations

import math

import numpy as np

from ..membrane import MembraneModel, MembraneParams
from ..mesh import gas_vesicle
from ..mesh.core import Mesh
from .loads import axial_cap_forces, make_load, rotation_displacements
from .measure import cylinder_strains, gv_strain_groups
from .problem import Problem, make_problem
from .shells import cylinder_compression_slope, gv_geometry, orthotropic_constants
from .solve import solve

__all__ = ["MODEL", "gv_mesh", "stretching", "torsion", "compression", "summary"]

MODEL = MembraneModel(elasticity="orthotropic")
"""Orthotropic S14 + Kantor S33, the axis from the cone tips (S55)."""


def gv_mesh(edge_length: float) -> Mesh:
    """The Table S3 GV (:func:`~.shells.gv_geometry`) meshed at ``edge_length``."""
    geo = gv_geometry()
    return gas_vesicle(geo["diameter"], geo["height"], geo["cone_height"],
                       edge_length=edge_length)


def _strains(mesh: Mesh, positions) -> tuple[float, float]:
    s = cylinder_strains(mesh.vertices, positions, *gv_strain_groups(mesh))
    return s["eps_zz"], s["eps_phiphi"]


def summary(rows, targets: dict) -> dict:
    """Per key of ``targets``: the measured values of the rows, their largest and their
    small-strain (first row) relative error against the target."""
    out = {}
    for key, target in targets.items():
        values = np.array([r[key] for r in rows])
        out[key] = {"target": target, "values": values.tolist(),
                    "max_rel_error": float(np.max(np.abs(values / target - 1))),
                    "small_strain_rel_error": float(abs(values[0] / target - 1))}
    return out


def stretching(mesh: Mesh, params: MembraneParams, strains,
               problem: Problem | None = None) -> dict:
    """E_l (S74) and nu_lt (S75) from axial cap forces (module docstring).

    Args:
      mesh: a GV mesh (:func:`gv_mesh`).
      params: its shell.
      strains: the target axial strains (F = eps E_l 2 pi R_0, S74 inverted).
      problem: the free GV (``make_problem(mesh, model=MODEL)``; built if None).

    Returns:
      ``{"rows", "E_l", "nu_lt"}`` (the last two from :func:`summary`).
    """
    problem = problem or make_problem(mesh, model=MODEL)
    c = orthotropic_constants(params)
    r0 = gv_geometry()["radius"]
    rows = []
    for eps in strains:
        force = eps * c["E_l"] * 2 * math.pi * r0                      # S74 inverted
        eq = solve(problem, params, make_load(problem, forces=axial_cap_forces(mesh, force)))
        ezz, epp = _strains(mesh, eq.positions)
        sigma = force / (2 * math.pi * r0)
        rows.append({"force": force, "sigma_zz": sigma, "eps_zz": ezz, "eps_phiphi": epp,
                     "E_l": sigma / ezz, "nu_lt": -epp / ezz,
                     "eps_zz_S74": sigma / c["E_l"],
                     "eps_phiphi_S75": -c["nu_lt"] * sigma / c["E_l"],
                     "pin_reaction": eq.pin_reaction})
    return {"rows": rows, **summary(rows, {"E_l": c["E_l"], "nu_lt": c["nu_lt"]})}


def torsion(mesh: Mesh, params: MembraneParams, strains) -> tuple[dict, dict]:
    """G from the torque of the held caps turned by +-theta/2 (module docstring).

    Returns:
      ``({"rows", "G"}, {f"torsion_{gamma}": [n, 3] positions})``.
    """
    c = orthotropic_constants(params)
    geo = gv_geometry()
    r0, hcyl = geo["radius"], geo["cylinder_height"]
    held = make_problem(mesh, model=MODEL, fixed={"cap_top": "xyz", "cap_bottom": "xyz"})
    X = mesh.vertices
    top, bottom = mesh.groups["cap_top"], mesh.groups["cap_bottom"]
    rows, fields = [], {}
    for gamma in strains:
        theta = gamma * hcyl / r0
        disp = (rotation_displacements(X, top, theta / 2)
                + rotation_displacements(X, bottom, -theta / 2))
        eq = solve(held, params, make_load(held, displacements=disp))
        rx = eq.positions[top]
        support = eq.reactions[top]
        torque = float(np.sum(rx[:, 0] * support[:, 1] - rx[:, 1] * support[:, 0]))
        sigma = torque / (2 * math.pi * r0**2)
        rows.append({"theta": theta, "gamma": gamma, "torque": torque, "sigma": sigma,
                     "G": sigma / gamma, "max_energy_vertex": None})
        fields[f"torsion_{gamma}"] = eq.positions
    return {"rows": rows, **summary(rows, {"G": c["G"]})}, fields


def compression(mesh: Mesh, params: MembraneParams, pressures_rel,
                problem: Problem | None = None) -> dict:
    """Whole-GV and middle-cylinder volumetric strain against S78 (module docstring).

    Args:
      pressures_rel: the pressures as fractions of the one giving |dV/V| = 0.5 % by S78.
      problem: the free GV (built if None).
    """
    problem = problem or make_problem(mesh, model=MODEL)
    c = orthotropic_constants(params)
    v0 = mesh.signed_volume()
    slope_theory = cylinder_compression_slope(gv_geometry()["radius"], c)        # S78
    rows = []
    for rel in pressures_rel:
        dp = rel * 0.005 / abs(slope_theory)                            # |dV/V| <= 0.5 %
        eq = solve(problem, params, make_load(problem, pressure=dp))
        ezz, epp = _strains(mesh, eq.positions)
        rows.append({"dp": dp, "dV_over_V0": eq.volume / v0 - 1, "S78": slope_theory * dp,
                     "cylinder_volumetric_strain": ezz + 2 * epp,
                     "whole_rel_error": (eq.volume / v0 - 1) / (slope_theory * dp) - 1,
                     "cylinder_rel_error": (ezz + 2 * epp) / (slope_theory * dp) - 1})
    return {"rows": rows, "S78_slope": slope_theory,
            "whole_small_dp_rel_error": rows[0]["whole_rel_error"],
            "cylinder_small_dp_rel_error": rows[0]["cylinder_rel_error"]}
