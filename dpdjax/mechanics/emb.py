"""SI S3.2, Fig. S6: stretching, compression and buckling of an encapsulated microbubble.

Quasi-static equilibria of the Table S3 EMB shell (:func:`~.shells.emb_params`: EMB
unit set, R_0 = 4 r_c, Lim S9 + Kantor S33) on an icosphere. No fluid: the gas is
not modelled (dp is the pressure difference across the shell). Each function is one
measurement and returns JSON-able numbers next to the theory of :mod:`.shells`.

* :func:`stretching`: total force F on each of two polar caps (the vertices within
  :data:`CAP_ANGLE` of each pole, sharing F equally, like the two silica beads); the
  equatorial diameter D (mean of 2 sqrt(x^2 + y^2) over the vertices within
  +-:data:`EQUATOR_BAND` of the equator, relative to the same vertices at rest)
  against S65, D = D_0 - F / (2 pi mu). Forces stay below 0.75 % diameter change: the
  equator is in hoop compression (sigma_phiphi = -F / (2 pi R), S64) and at ~1.5 % it
  reaches the compressive buckling stress of the shell, 2 sqrt(kappa E) / R, and
  wrinkles (the solver then stops converging, as it should).
* :func:`compression`: dV/V vs dp against S71, dV/V = -3 R dp / (4 K_a). For the
  discrete shell R is taken as R_eff = 3 V_0 / A_0 of the polyhedron: under uniform
  scaling the S9 energy gives exactly dV/V = -(9 V_0 / (4 K_a A_0)) dp, which is S71
  with that R (the vertex radius R_0 differs by the inscribed-polyhedron error, ~0.5 %
  at level 4). Orthotropic variant: the GV shell material of Table S3 (E_l/E_t = 4,
  nu_lt = 0.3) on the same sphere with m = e_z (meridional), against S72 as printed
  and against the membrane-theory result (3/2)(eps_l + eps_t)
  (:func:`~.shells.orthotropic_sphere_compression`).
* :func:`buckling`: dp stepped up for several radii (same shell: K_a, mu, kappa_b);
  the critical pressure is where the lowest eigenvalue of the Hessian of U + dp V
  (free DOFs, rigid modes pinned) crosses zero, located by bisection. Fit of S73,
  dp_c = C 2 E^3D / sqrt(3 (1 - nu^2)) (h / R)^2 = C 4 sqrt(kappa E) / R^2 (constants
  of :func:`~.shells.shell_constants`: S20, S21, S33, S6, S7; h_eff = 0.060 r_c, Table
  S3's h). Pressure control cannot follow the snap-through (past dp_c there is no
  equilibrium near the sphere), so the path stops at dp_c.
* Post-buckled branch (Fig. S6a, :func:`volume_branch`): the enclosed volume is
  prescribed instead (augmented Lagrangian and bordered Newton, dp = the multiplier,
  :func:`~.volume_path.volume_continuation`) and stepped down from V_0 past the
  buckling volume (:data:`VOLUME_STEPS`); the spherical state loses stability under
  volume control where the lowest eigenvalue of the constrained Hessian crosses zero
  (bisected); from the mirror-buckled sphere (Pogorelov's dimple,
  :func:`dimple_start`) or, failing that, pushed along the unstable mode, Newton
  reaches the buckled state at that volume, and dp drops. The largest dp of the
  volume-controlled branch is the buckling pressure again: compared with the
  eigenvalue dp_c.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..membrane import MembraneModel, dihedral_angles
from ..mesh import icosphere
from .continuation import continuation
from .loads import make_load
from .measure import fit_line, fit_proportional, mirror_buckled
from .problem import make_problem
from .shells import (classical_buckling_pressure, emb_params, gv_params,
                     orthotropic_sphere_compression, shell_constants,
                     sphere_compression_slope, stretched_diameter)
from .solve import solve
from .volume_path import volume_continuation

__all__ = ["CAP_ANGLE", "EQUATOR_BAND", "RADIUS", "VOLUME_STEPS", "VOLUME_STEPS_QUICK",
           "stretching", "compression", "buckling", "volume_branch", "dimple_start",
           "mean_fold_angle"]

RADIUS = 4.0
"""R_0 of Table S3 in the EMB unit set (r_c): the stretching and compression sphere."""
CAP_ANGLE = math.radians(15.0)
"""Half-angle of the polar caps that carry the stretching force (bead contact)."""
EQUATOR_BAND = 0.1
"""Vertices with |z| < 0.1 R_0 define the equatorial diameter."""
VOLUME_STEPS = {"pre": (0.5, 0.8, 0.95), "post": np.arange(1.05, 2.51, 0.1)}
"""Volume-controlled targets, as fractions of the buckling volume change 1 - V_c/V_0
(V_c from the pressure-controlled path at dp_c): a few on the (linear) spherical
branch, the critical volume bisected between 0.95 and 1.05, then the post-buckled
branch to 2.5 x (the dimple deepens; steps of 0.1 keep Newton on the branch)."""
VOLUME_STEPS_QUICK = {"pre": (0.6, 0.95), "post": (1.05, 1.4)}
"""The same, two steps either side of buckling (the fast variant and its test)."""

Log = Callable[[str], None]


def _silent(message: str) -> None:
    pass


def stretching(level: int, forces_rel) -> dict:
    """Optical-tweezers stretching of the EMB against S65 (module docstring).

    Args:
      level: icosphere level.
      forces_rel: the forces as the relative diameter changes S65 gives for them.

    Returns:
      ``{"vertices", "cap_vertices", "equator_vertices", "rows"}``, a row per force.
    """
    params = emb_params()
    radius = RADIUS
    mesh = icosphere(radius, level)
    X = mesh.vertices
    polar = np.arccos(np.clip(X[:, 2] / radius, -1, 1))
    north, south = np.flatnonzero(polar < CAP_ANGLE), np.flatnonzero(polar > math.pi - CAP_ANGLE)
    equator = np.flatnonzero(np.abs(X[:, 2]) < EQUATOR_BAND * radius)
    # 3-2-1 pins on the stretch axis: the poles and an equator vertex (make_problem)
    problem = make_problem(mesh, pin_vertices=(
        mesh.groups["north"][0], mesh.groups["south"][0], equator[0]))
    rho0 = np.hypot(X[equator, 0], X[equator, 1])
    d0 = 2.0 * radius
    rows, previous = [], None
    for rel in forces_rel:
        force = rel * 2.0 * math.pi * params.shear_modulus * d0   # D/D0 = 1 - rel in S65
        f = np.zeros_like(X)
        f[north, 2] = force / len(north)
        f[south, 2] = -force / len(south)
        # load continuation: start from the previous (smaller-force) shape
        eq = solve(problem, params, make_load(problem, forces=f), previous, max_iter=200)
        previous = eq.free
        x = eq.positions
        ratio = float(np.mean(np.hypot(x[equator, 0], x[equator, 1]) / rho0))
        length = float(x[north, 2].mean() - x[south, 2].mean()) / float(
            X[north, 2].mean() - X[south, 2].mean())
        theory = stretched_diameter(d0, force, params.shear_modulus)          # S65
        rows.append({"force": force, "diameter": d0 * ratio, "diameter_S65": theory,
                     "diameter_change": d0 * (ratio - 1.0), "diameter_change_S65": theory - d0,
                     "rel_error_of_change": (d0 * (ratio - 1)) / (theory - d0) - 1.0,
                     "axial_stretch": length, "pin_reaction": eq.pin_reaction})
    return {"vertices": mesh.n_vertices, "cap_vertices": len(north),
            "equator_vertices": len(equator), "rows": rows}


def compression(level: int, pressures_rel) -> dict:
    """dV/V vs dp of the isotropic (S71) and the orthotropic sphere (module docstring).

    Args:
      level: icosphere level.
      pressures_rel: the pressures as fractions of the one giving |dV/V| = 1 %.

    Returns:
      per material (``"isotropic"``, ``"orthotropic"``) the rows, the theory, the fitted
      slope and its relative error; the sphere's ``vertices``, ``R_eff``, ``R_vertex``.
    """
    out = {}
    radius = RADIUS
    mesh = icosphere(radius, level)
    v0, a0 = mesh.signed_volume(), mesh.area()
    r_eff = 3.0 * v0 / a0
    for name, params, model, kw in (
            ("isotropic", emb_params(), MembraneModel(), {}),
            ("orthotropic", gv_params(), MembraneModel(elasticity="orthotropic"),
             {"axis": (0.0, 0.0, 1.0)})):
        problem = make_problem(mesh, model=model, **kw)
        if name == "isotropic":
            slope_theory = sphere_compression_slope(r_eff, params.area_modulus)   # S71
            theory = {"S71": slope_theory,
                      "S71_vertex_radius": sphere_compression_slope(radius,
                                                                    params.area_modulus)}
        else:
            theory = orthotropic_sphere_compression(params, r_eff)
            slope_theory = theory["membrane"]
        scale = abs(0.01 / slope_theory)   # dp giving |dV/V| = 1 %
        rows = []
        for rel in pressures_rel:
            dp = rel * scale
            eq = solve(problem, params, make_load(problem, pressure=dp))
            dvv = eq.volume / v0 - 1.0
            rows.append({"dp": dp, "dV_over_V": dvv, "theory": slope_theory * dp,
                         "rel_error": dvv / (slope_theory * dp) - 1.0})
        slope, err = fit_proportional([r["dp"] for r in rows], [r["dV_over_V"] for r in rows])
        out[name] = {"rows": rows, "theory": theory, "slope": slope, "slope_stderr": err,
                     "slope_rel_error": slope / slope_theory - 1.0,
                     "small_dp_rel_error": rows[0]["rel_error"]}
    out.update(vertices=mesh.n_vertices, R_eff=r_eff, R_vertex=radius)
    return out


def buckling(level: int, radii, steps: int, bisections: int = 5,
             post_buckling: bool = False, volume_steps=VOLUME_STEPS,
             volume_radii=None, log: Log | None = None,
             spontaneous_angle: float | str | None = None) -> dict:
    """Pressure-controlled buckling (eigenvalue dp_c, S73 fit) and the volume-controlled
    branch (module docstring).

    Args:
      level: icosphere level.
      radii: the sphere radii (same shell).
      steps: pressure steps from 0.5 to 1.3 x the classical S73 value.
      bisections: of the critical load (pressure and volume control).
      post_buckling: the pressure path's kick onto a buckled state at dp > dp_c (off
        by default: without self-contact there is no equilibrium there; the
        volume-controlled branch is the post-buckled answer).
      volume_steps: targets of :func:`volume_branch`.
      volume_radii: the radii that get the volume-controlled branch (None: all).
      log: receives a line per step (None: silent).
      spontaneous_angle: theta0 of S33: None takes each pair's from the mesh (the
        sphere is stress-free); a number is one theta0 for every pair, as Mirheo's
        Kantor term takes it (``"mean"``: the mesh's mean fold angle). With a constant
        theta0 the sphere is not stress-free: the path starts from its zero-pressure
        equilibrium, whose V/V0 and radius spread are reported (``"zero_pressure"``).

    Returns:
      ``{"shell", "radii" (a dict per radius), "fit" (C and the exponent of R; empty
      for fewer than two critical pressures), "detection", "volume_control"}``.
    """
    log = log or _silent
    params = emb_params()
    per_radius = []
    for radius in radii:
        t0 = time.time()
        mesh = icosphere(radius, level)
        theta0 = spontaneous_angle
        if isinstance(theta0, str):
            if theta0 != "mean":
                raise ValueError(f"spontaneous_angle = {theta0!r}; allowed: None, a "
                                 "number (rad) or 'mean'")
            theta0 = mean_fold_angle(mesh)
        problem = make_problem(mesh, spontaneous_angle=theta0)
        p_classical = classical_buckling_pressure(params, radius)
        values = np.linspace(0.5, 1.3, steps) * p_classical
        initial, zero_pressure = None, None
        if theta0 is not None:
            rest = solve(problem, params, make_load(problem))
            r = np.linalg.norm(rest.positions - rest.positions.mean(0), axis=1)
            initial = rest.free
            zero_pressure = {"theta0": float(theta0),
                             "V_over_V0": rest.volume / mesh.signed_volume(),
                             "radius_mean_over_R": float(r.mean() / radius),
                             "radius_spread_over_R": float(r.std() / radius)}
        path = continuation(problem, params, lambda p: make_load(problem, pressure=p),
                            values, initial=initial, stop_after_buckling=2,
                            bisections=bisections,
                            post_buckling=post_buckling, progress=lambda v, s, lam: log(
                                f"    dp = {v:9.2f}  V/V0 = {s.volume / mesh.signed_volume():.5f}"
                                f"  lowest eigenvalue {lam:10.3e}  {s.iterations} it"
                                f"  ({time.time() - t0:.0f} s)"))
        v0 = mesh.signed_volume()
        ok = np.array([s.converged for s in path.states])   # the post-buckling try may fail
        row = {
            "R": radius, "vertices": mesh.n_vertices, "edge": problem.mean_edge,
            "dp_classical": p_classical, "dp": path.values[ok].tolist(),
            "V_over_V0": (path.volumes[ok] / v0).tolist(),
            "lowest_eigenvalue": path.lowest_eigenvalue[ok].tolist(),
            "post_buckling_converged": bool(path.critical is not None and ok[-1]
                                            and len(ok) > int(np.sum(path.stable))),
            "dp_c": path.critical, "bracket": path.critical_bracket,
            "C_single": None if path.critical is None else path.critical / p_classical,
            "jump_V_over_V0": None if path.jump is None else [j / v0 for j in path.jump],
            "zero_pressure": zero_pressure,
            "seconds_pressure": time.time() - t0}
        if (volume_radii is None or radius in volume_radii) and path.critical is not None:
            row["volume_control"] = volume_branch(problem, params, path, v0, volume_steps,
                                                  bisections, log=lambda m: log(
                                                      f"{m}  ({time.time() - t0:.0f} s)"))
        row["seconds"] = time.time() - t0
        per_radius.append(row)
        vc = row.get("volume_control", {})
        log(f"  R = {radius}: dp_c = {path.critical}, C = {row['C_single']}, volume-control "
            f"peak {vc.get('peak_dp')} ({vc.get('peak_vs_dp_c')}), {row['seconds']:.0f} s")
    found = [r for r in per_radius if r["dp_c"] is not None]
    fit = {}
    if len(found) >= 2:
        x = np.array([r["dp_classical"] for r in found])
        y = np.array([r["dp_c"] for r in found])
        c, c_err = fit_proportional(x, y)
        exponent, _, exponent_err = fit_line(np.log([r["R"] for r in found]), np.log(y))
        half_bracket = max((r["bracket"][1] - r["bracket"][0]) / 2 / r["dp_classical"]
                           for r in found)
        fit = {"C": c, "C_stderr": c_err, "C_bisection_resolution": half_bracket,
               "C_paper": 0.52, "C_paper_err": 0.01, "exponent": exponent,
               "exponent_stderr": exponent_err}
    return {"shell": shell_constants(params), "radii": per_radius, "fit": fit,
            "detection": "lowest eigenvalue of the Hessian of U + dp V on the free DOFs "
                         "(rigid modes pinned) crossing zero; bisection between the last "
                         "stable and first unstable step",
            "volume_control": "V prescribed (augmented Lagrangian, dp = multiplier), "
                              "stepped down past buckling; instability where the lowest "
                              "eigenvalue of the augmented Hessian crosses zero "
                              "(bisected); kick along the unstable mode onto the "
                              "post-buckled branch"}


def mean_fold_angle(mesh) -> float:
    """The mean signed fold angle theta of the mesh's pairs (S33's theta0 if constant)."""
    cos_t, sin_t = (np.asarray(a) for a in dihedral_angles(mesh.vertices, mesh.dihedrals))
    return float(np.mean(np.arctan2(sin_t, cos_t)))


def dimple_start(problem, positions, volume, mode):
    """The stress-free sphere mirror-buckled (:func:`~.measure.mirror_buckled`) to
    ``volume``: the whole volume change in a dimple (an isometry but for the rim),
    placed where the unstable ``mode`` of the compressed ``positions`` moves the shell
    most along the radius (None: where the shell is flattest). Newton finishes the
    snap from it in ~15 steps, from a push along the mode in ~50."""
    rel = positions - positions.mean(axis=0)
    radial = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    if mode is None:     # the branch folded: dimple where the shell is already flattest
        k = int(np.argmin(np.linalg.norm(rel, axis=1)))
    else:
        k = int(np.argmax(np.abs(np.sum(mode * radial, axis=1))))
    return mirror_buckled(problem.reference_positions, problem.ref.triangles, radial[k],
                          volume)


def volume_branch(problem, params, path, v0, volume_steps=VOLUME_STEPS, bisections=5,
                  log: Log | None = None) -> dict:
    """The volume-controlled branch through buckling (module docstring).

    Args:
      problem, params: the sphere of the pressure-controlled ``path``.
      path: its :class:`~.continuation.Continuation` (with a critical pressure and two
        stable steps before it).
      v0: the stress-free volume.
      volume_steps: ``{"pre", "post"}`` targets as fractions of the buckling volume
        change (:data:`VOLUME_STEPS`).
      bisections: of the critical volume.
      log: receives a line per step (None: silent).
    """
    log = log or _silent
    stable = np.flatnonzero(path.stable)
    if len(stable) < 2:
        raise ValueError("the pressure path needs two stable steps before dp_c")
    dp_s, v_s = path.values[stable[-2:]], path.volumes[stable[-2:]]
    # V at dp_c on the (nearly linear) spherical branch, from the last two stable steps
    v_c = v_s[-1] + (v_s[-1] - v_s[0]) / (dp_s[-1] - dp_s[0]) * (path.critical - dp_s[-1])
    change = 1.0 - v_c / v0
    fractions = np.concatenate([volume_steps["pre"], volume_steps["post"]])
    targets = v0 * (1.0 - change * fractions)
    vpath = volume_continuation(
        problem, params, targets, bisections=bisections, on_failure="warn",
        post_buckling_starts=lambda x, target, mode: [dimple_start(problem, x, target, mode)],
        progress=lambda v, s, lam: log(
            f"    V/V0 = {v / v0:.5f}  dp = {s.pressure:9.2f}  lowest eigenvalue "
            f"{lam:10.3e}"))
    dp, vol = vpath.pressures, vpath.volumes / v0
    after = np.flatnonzero(vpath.kicked)
    # The pressure-controlled snap at dp_c lands where the post-buckled branch gets back
    # to dp_c (if it does within the volumes computed).
    landing = None
    if len(after):
        post_dp, post_v = dp[after[0]:], vol[after[0]:]
        back = np.flatnonzero(post_dp >= path.critical)
        if len(back):
            k = back[0]
            landing = (float(post_v[k]) if k == 0 else float(np.interp(
                path.critical, post_dp[k - 1:k + 1], post_v[k - 1:k + 1])))
    peak = vpath.peak_pressure
    return {"targets_over_dV_c": fractions[:len(dp)].tolist(), "V_over_V0": vol.tolist(),
            "dp": dp.tolist(), "lowest_eigenvalue": vpath.lowest_eigenvalue.tolist(),
            "kicked": vpath.kicked.tolist(), "predicted_dp": vpath.predicted.tolist(),
            "critical_V_over_V0": None if vpath.critical_bracket is None
            else [v / v0 for v in vpath.critical_bracket],
            "peak_bracket": vpath.peak_bracket, "peak_dp": peak,
            "peak_vs_dp_c": None if peak is None else peak / path.critical - 1.0,
            "peak_half_width_rel": None if peak is None
            else (vpath.peak_bracket[1] - vpath.peak_bracket[0]) / 2 / path.critical,
            "snap_dp": vpath.snap,
            "snap_drop_rel": None if vpath.snap is None
            else 1.0 - vpath.snap[1] / vpath.snap[0],
            "V_c_over_V0_pressure": v_c / v0,
            "pressure_jump_lands_at_V_over_V0": landing,
            "converged": vpath.converged, "message": vpath.message}
