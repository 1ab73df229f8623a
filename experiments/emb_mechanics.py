"""SI S3.2, Fig. S6: stretching, compression and buckling of an encapsulated microbubble.

Quasi-static equilibria (dpdjax.quasistatic) of the Table S3 EMB shell in the EMB unit
set: R_0 = 4 r_c, K_a = 4.42e5, mu = 1.47e5 k_BT0/r_c^2, kappa_b = 204.3 k_BT0 (Lim S9
+ Kantor S33), on an icosphere. No fluid: the gas is not modelled (dp is the pressure
difference across the shell).

* Stretching: opposite axial forces F/2... no: total F on each of two polar caps (the
  vertices within CAP_ANGLE of each pole, sharing F equally, like the two silica beads);
  the equatorial diameter D (mean of 2 sqrt(x^2 + y^2) over the vertices within
  +-EQUATOR_BAND of the equator, relative to the same vertices at rest) against S65,
  D = D_0 - F / (2 pi mu).
  Forces stay below 0.75 % diameter change: the equator is in hoop compression
  (sigma_phiphi = -F / (2 pi R), S64) and at ~1.5 % it reaches the compressive
  buckling stress of the shell, 2 sqrt(kappa E) / R, and wrinkles (the solver then
  stops converging, as it should).
* Compression: dV/V vs dp against S71, dV/V = -3 R dp / (4 K_a). For the discrete
  shell R is taken as R_eff = 3 V_0 / A_0 of the polyhedron: under uniform scaling
  the S9 energy gives exactly dV/V = -(9 V_0 / (4 K_a A_0)) dp, which is S71 with that
  R (the vertex radius R_0 differs by the inscribed-polyhedron error, ~0.5 % at level
  4). Orthotropic variant: the GV shell material of Table S3 (E_l/E_t = 4, nu_lt = 0.3)
  on the same sphere with m = e_z (meridional), against S72 as printed and against the
  membrane-theory result (3/2)(eps_l + eps_t) (see _orthotropic_theory).
* Buckling: dp stepped up for several radii (same shell: K_a, mu, kappa_b); the
  critical pressure is where the lowest eigenvalue of the Hessian of U + dp V (free
  DOFs, rigid modes pinned) crosses zero, located by bisection; then the shell is
  pushed along the unstable mode onto the buckled branch (volume jump). Fit of S73,
  dp_c = C 2 E^3D / sqrt(3 (1 - nu^2)) (h / R)^2 = C 4 sqrt(kappa E) / R^2, with the
  2D E = 4 K_a mu / (K_a + mu) (S20), nu (S21), the Kantor rigidity kappa =
  (sqrt 3 / 2) kappa_b (S33), and h_eff = sqrt(12 (1 - nu^2) kappa / E),
  E^3D = E / h_eff (S6, S7); here h_eff = 0.060 r_c, Table S3's h.
  Pressure control cannot follow the snap-through (past dp_c there is no equilibrium
  near the sphere), so the path stops at dp_c.
* Post-buckled branch (Fig. S6a): the enclosed volume is prescribed instead
  (qs.volume_continuation: augmented Lagrangian and bordered Newton, dp = the
  multiplier) and stepped down from V_0 past the buckling volume (VOLUME_STEPS); the
  spherical state loses stability under volume control where the lowest eigenvalue of
  the constrained Hessian crosses zero (bisected); from the mirror-buckled sphere
  (Pogorelov's dimple, where the unstable mode is largest) or, failing that, pushed
  along the unstable mode, Newton reaches the buckled state at that volume, and dp
  drops. The largest dp of the volume-controlled branch is the buckling pressure
  again: compared with the eigenvalue dp_c above.

Usage: ``python experiments/emb_mechanics.py [--quick] [--out out/emb]
[--parts stretch,compress,buckle] [--buckling-level 4] [--buckling-radii 3,4]
[--no-volume-control]``
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax import elastic, quasistatic as qs, units  # noqa: E402
from dpdjax.membrane import MembraneModel, MembraneParams  # noqa: E402
from dpdjax.mesh import icosphere  # noqa: E402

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


def emb_params() -> MembraneParams:
    table = units.emb_parameters()
    return MembraneParams(area_modulus=table["area_modulus"].model,
                          shear_modulus=table["shear_modulus"].model,
                          bending=table["bending"].model)


def gv_material_params() -> MembraneParams:
    table = units.gv_parameters()
    return MembraneParams(
        area_modulus=table["area_modulus"].model, shear_modulus=table["shear_modulus"].model,
        longitudinal_shear=table["longitudinal_shear"].model,
        anisotropic_stiffness=table["anisotropic_stiffness"].model,
        bending=table["bending"].model)


def shell_constants(params: MembraneParams) -> dict:
    """2D E, nu, Kantor kappa, h_eff, E^3D of an isotropic shell (module docstring)."""
    young, poisson = (float(v) for v in elastic.isotropic_constants(
        params.area_modulus, params.shear_modulus))
    kappa = math.sqrt(3.0) / 2.0 * params.bending
    h = math.sqrt(12.0 * (1.0 - poisson**2) * kappa / young)
    return {"E_2d": young, "nu": poisson, "kappa": kappa, "h_eff": h, "E_3d": young / h}


def classical_buckling_pressure(params: MembraneParams, radius: float) -> float:
    """S73 with C = 1: 2 E^3D / sqrt(3 (1 - nu^2)) (h / R)^2 = 4 sqrt(kappa E) / R^2."""
    c = shell_constants(params)
    return 2.0 * c["E_3d"] / math.sqrt(3.0 * (1.0 - c["nu"]**2)) * (c["h_eff"] / radius)**2


def _orthotropic_theory(params: MembraneParams, radius_eff: float) -> dict:
    """dV/V per unit dp of an orthotropic sphere, two ways.

    Membrane equilibrium of a closed sphere under pressure is statically determinate:
    sigma_tt = sigma_ll = sigma = -R dp / 2 (S66) whatever the material. Then
    eps_l = (1 - nu_lt) sigma / E_l, eps_t = (1/E_t - nu_lt/E_l) sigma (S22), and the
    axisymmetric membrane displacement (meridional v ~ sin(th) ln tan(th/2)) gives
    dV/V = (3/2)(eps_l + eps_t) exactly: the areal strain, as in S70 ("membrane").
    S72 as printed, (1/E_l)(1 - 3 nu_lt + 2 E_l/E_t) sigma, is eps_l + 2 eps_t: the
    cylinder's volume strain (compare S78); the two agree when E_l = E_t.
    """
    et, el, nu, _ = (float(v) for v in elastic.orthotropic_constants(
        params.area_modulus, params.shear_modulus, params.longitudinal_shear,
        params.anisotropic_stiffness))
    sigma = -radius_eff / 2.0
    eps_l = (1.0 - nu) * sigma / el
    eps_t = (1.0 / et - nu / el) * sigma
    return {"E_t": et, "E_l": el, "nu_lt": nu, "membrane": 1.5 * (eps_l + eps_t),
            "S72_printed": (1.0 - 3.0 * nu + 2.0 * el / et) * sigma / el}


def stretching(level: int, forces_rel) -> dict:
    params = emb_params()
    radius = 4.0
    mesh = icosphere(radius, level)
    X = mesh.vertices
    polar = np.arccos(np.clip(X[:, 2] / radius, -1, 1))
    north, south = np.flatnonzero(polar < CAP_ANGLE), np.flatnonzero(polar > math.pi - CAP_ANGLE)
    equator = np.flatnonzero(np.abs(X[:, 2]) < EQUATOR_BAND * radius)
    # 3-2-1 pins on the stretch axis: the poles and an equator vertex (qs.make_problem)
    problem = qs.make_problem(mesh, pin_vertices=(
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
        eq = qs.solve(problem, params, qs.make_load(problem, forces=f), previous,
                      max_iter=200)
        previous = eq.free
        x = eq.positions
        ratio = float(np.mean(np.hypot(x[equator, 0], x[equator, 1]) / rho0))
        length = float(x[north, 2].mean() - x[south, 2].mean()) / float(
            X[north, 2].mean() - X[south, 2].mean())
        theory = d0 - force / (2.0 * math.pi * params.shear_modulus)          # S65
        rows.append({"force": force, "diameter": d0 * ratio, "diameter_S65": theory,
                     "diameter_change": d0 * (ratio - 1.0), "diameter_change_S65": theory - d0,
                     "rel_error_of_change": (d0 * (ratio - 1)) / (theory - d0) - 1.0,
                     "axial_stretch": length, "pin_reaction": eq.pin_reaction})
    return {"vertices": mesh.n_vertices, "cap_vertices": len(north),
            "equator_vertices": len(equator), "rows": rows}


def compression(level: int, pressures_rel) -> dict:
    out = {}
    radius = 4.0
    mesh = icosphere(radius, level)
    v0, a0 = mesh.signed_volume(), mesh.area()
    r_eff = 3.0 * v0 / a0
    for name, params, model, kw in (
            ("isotropic", emb_params(), MembraneModel(), {}),
            ("orthotropic", gv_material_params(), MembraneModel(elasticity="orthotropic"),
             {"axis": (0.0, 0.0, 1.0)})):
        problem = qs.make_problem(mesh, model=model, **kw)
        if name == "isotropic":
            slope_theory = -3.0 * r_eff / (4.0 * params.area_modulus)         # S71
            theory = {"S71": slope_theory,
                      "S71_vertex_radius": -3.0 * radius / (4.0 * params.area_modulus)}
        else:
            t = _orthotropic_theory(params, r_eff)
            slope_theory = t["membrane"]
            theory = t
        scale = abs(0.01 / slope_theory)   # dp giving |dV/V| = 1 %
        rows = []
        for rel in pressures_rel:
            dp = rel * scale
            eq = qs.solve(problem, params, qs.make_load(problem, pressure=dp))
            dvv = eq.volume / v0 - 1.0
            rows.append({"dp": dp, "dV_over_V": dvv, "theory": slope_theory * dp,
                         "rel_error": dvv / (slope_theory * dp) - 1.0})
        slope, err = qs.fit_proportional([r["dp"] for r in rows], [r["dV_over_V"] for r in rows])
        out[name] = {"rows": rows, "theory": theory, "slope": slope, "slope_stderr": err,
                     "slope_rel_error": slope / slope_theory - 1.0,
                     "small_dp_rel_error": rows[0]["rel_error"]}
    out.update(vertices=mesh.n_vertices, R_eff=r_eff, R_vertex=radius)
    return out


def buckling(level: int, radii, steps: int, bisections: int = 5,
             post_buckling: bool = False, volume_steps=VOLUME_STEPS,
             volume_radii=None) -> dict:
    """Pressure-controlled buckling (eigenvalue dp_c) and the volume-controlled branch.

    ``post_buckling`` is the pressure path's old kick onto a buckled state at dp > dp_c
    (off by default: without self-contact there is no equilibrium there; the
    volume-controlled branch is the post-buckled answer). ``volume_radii``: the radii
    that get the volume-controlled branch (default all).
    """
    params = emb_params()
    per_radius = []
    for radius in radii:
        t0 = time.time()
        mesh = icosphere(radius, level)
        problem = qs.make_problem(mesh)
        p_classical = classical_buckling_pressure(params, radius)
        values = np.linspace(0.5, 1.3, steps) * p_classical
        path = qs.continuation(problem, params, lambda p: qs.make_load(problem, pressure=p),
                               values, stop_after_buckling=2, bisections=bisections,
                               post_buckling=post_buckling, progress=lambda v, s, lam: print(
                                   f"    dp = {v:9.2f}  V/V0 = {s.volume / mesh.signed_volume():.5f}"
                                   f"  lowest eigenvalue {lam:10.3e}  {s.iterations} it"
                                   f"  ({time.time() - t0:.0f} s)", flush=True))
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
            "seconds_pressure": time.time() - t0}
        if (volume_radii is None or radius in volume_radii) and path.critical is not None:
            row["volume_control"] = _volume_branch(problem, params, path, v0, volume_steps,
                                                   bisections, t0)
        row["seconds"] = time.time() - t0
        per_radius.append(row)
        vc = row.get("volume_control", {})
        print(f"  R = {radius}: dp_c = {path.critical}, C = {row['C_single']}, volume-control "
              f"peak {vc.get('peak_dp')} ({vc.get('peak_vs_dp_c')}), {row['seconds']:.0f} s",
              flush=True)
    found = [r for r in per_radius if r["dp_c"] is not None]
    fit = {}
    if len(found) >= 2:
        x = np.array([r["dp_classical"] for r in found])
        y = np.array([r["dp_c"] for r in found])
        c, c_err = qs.fit_proportional(x, y)
        exponent, _, exponent_err = qs.fit_line(np.log([r["R"] for r in found]), np.log(y))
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


def _dimple_start(problem, positions, volume, mode):
    """The stress-free sphere mirror-buckled (qs.mirror_buckled) to ``volume``: the
    whole volume change in a dimple (an isometry but for the rim), placed where the
    unstable mode of the compressed ``positions`` moves the shell most along the
    radius. Newton finishes the snap from it in ~15 steps, from a push along the mode
    in ~50."""
    rel = positions - positions.mean(axis=0)
    radial = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    if mode is None:     # the branch folded: dimple where the shell is already flattest
        k = int(np.argmin(np.linalg.norm(rel, axis=1)))
    else:
        k = int(np.argmax(np.abs(np.sum(mode * radial, axis=1))))
    return qs.mirror_buckled(problem.reference_positions, problem.ref.triangles, radial[k],
                             volume)


def _volume_branch(problem, params, path, v0, volume_steps, bisections, t0) -> dict:
    """The volume-controlled branch through buckling (module docstring)."""
    stable = np.flatnonzero(path.stable)
    if len(stable) < 2:
        raise ValueError("the pressure path needs two stable steps before dp_c")
    dp_s, v_s = path.values[stable[-2:]], path.volumes[stable[-2:]]
    # V at dp_c on the (nearly linear) spherical branch, from the last two stable steps
    v_c = v_s[-1] + (v_s[-1] - v_s[0]) / (dp_s[-1] - dp_s[0]) * (path.critical - dp_s[-1])
    change = 1.0 - v_c / v0
    fractions = np.concatenate([volume_steps["pre"], volume_steps["post"]])
    targets = v0 * (1.0 - change * fractions)
    vpath = qs.volume_continuation(
        problem, params, targets, bisections=bisections, on_failure="warn",
        post_buckling_starts=lambda x, target, mode: [_dimple_start(problem, x, target, mode)],
        progress=lambda v, s, lam: print(
            f"    V/V0 = {v / v0:.5f}  dp = {s.pressure:9.2f}  lowest eigenvalue "
            f"{lam:10.3e}  ({time.time() - t0:.0f} s)", flush=True))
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


def run(quick: bool = False, out_dir="out/emb", plot: bool = True, parts=("stretch",
        "compress", "buckle"), buckling_level: int | None = None,
        buckling_radii=None, volume_control: bool = True) -> dict:
    t0 = time.time()
    res = {"params": emb_params()._asdict(), "quick": quick}
    if "stretch" in parts:
        res["stretching"] = stretching(2 if quick else 4, [0.002, 0.01] if quick
                                       else [0.001, 0.0025, 0.005, 0.0075])
    if "compress" in parts:
        res["compression"] = compression(2 if quick else 4, [0.1, 1.0] if quick
                                         else [0.05, 0.2, 0.5, 1.0])
    if "buckle" in parts:
        level = buckling_level or (2 if quick else 3)
        radii = buckling_radii or ([3.0, 4.0] if quick else [3.0, 4.0, 5.0, 6.0])
        res["buckling"] = buckling(level, radii, 5 if quick else 9,
                                   bisections=3 if quick else 5,
                                   volume_steps=VOLUME_STEPS_QUICK if quick else VOLUME_STEPS,
                                   volume_radii=([] if not volume_control
                                                 else [4.0] if quick else None))
    res["seconds"] = time.time() - t0
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "emb_mechanics.json").write_text(json.dumps(jsonable(res), indent=1))
        if plot:
            _plot(out, res)
    return res




def _plot(out, res):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    if "stretching" in res:
        rows = res["stretching"]["rows"]
        f = np.array([r["force"] for r in rows])
        ax[0].plot(f, [r["diameter"] for r in rows], "o", label="quasi-static")
        ff = np.linspace(0, f.max(), 10)
        ax[0].plot(ff, 8.0 - ff / (2 * math.pi * res["params"]["shear_modulus"]), "k--",
                   label="S65")
        ax[0].set(xlabel=r"$F_{tot}$ [$k_BT_0/r_c$]", ylabel=r"$D$ [$r_c$]",
                  title="EMB stretching")
        ax[0].legend()
    if "compression" in res:
        for name, mk in (("isotropic", "o"), ("orthotropic", "s")):
            c = res["compression"][name]
            dp = np.array([r["dp"] for r in c["rows"]])
            ax[1].plot(dp, [r["dV_over_V"] for r in c["rows"]], mk, label=f"{name}")
            ax[1].plot(dp, [r["theory"] for r in c["rows"]], "k--", lw=0.8)
        ax[1].set(xlabel=r"$\Delta p$ [$k_BT_0/r_c^3$]", ylabel=r"$\Delta V/V$",
                  title="EMB compression (dashed: S71, membrane S72)")
        ax[1].legend()
    fig.tight_layout()
    fig.savefig(out / "emb_stretch_compress.png", dpi=120)
    plt.close(fig)

    if "buckling" in res:
        b = res["buckling"]
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
        for r in b["radii"]:
            line, = ax[0].plot(r["dp"], r["V_over_V0"], "o", ms=3, label=f"R = {r['R']:g}")
            vc = r.get("volume_control")
            if vc:
                # the spherical branch up to its last stable (bisected) state, the snap
                # from there to the first buckled state (dashed), the post-buckled branch
                dp, vol = np.array(vc["dp"]), np.array(vc["V_over_V0"])
                first = vc["kicked"].index(True) if True in vc["kicked"] else len(dp)
                pre_dp, pre_v = list(dp[:first]), list(vol[:first])
                if vc["peak_bracket"] is not None:
                    pre_dp.append(vc["peak_bracket"][0])
                    pre_v.append(vc["critical_V_over_V0"][0])
                ax[0].plot(pre_dp, pre_v, "-", color=line.get_color(), lw=1)
                if first < len(dp):
                    ax[0].plot([pre_dp[-1], dp[first]], [pre_v[-1], vol[first]], "--",
                               color=line.get_color(), lw=0.8)
                    ax[0].plot(dp[first:], vol[first:], "-", color=line.get_color(), lw=1)
            if r["dp_c"] is not None:
                ax[0].axvline(r["dp_c"], color=line.get_color(), ls=":", lw=0.8)
        ax[0].set(xlabel=r"$\Delta p$ [$k_BT_0/r_c^3$]", ylabel=r"$V/V_0$",
                  title="(a) dots: dp control, lines: V control (dashed: snap)")
        ax[0].legend()
        found = [r for r in b["radii"] if r["dp_c"] is not None]
        if found:
            rr = np.array([r["R"] for r in found])
            ax[1].plot(rr, [r["dp_c"] for r in found], "o", label="measured")
            if b["fit"]:
                grid = np.linspace(rr.min() * 0.9, rr.max() * 1.1, 50)
                pc = np.array([classical_buckling_pressure(emb_params(), g) for g in grid])
                ax[1].plot(grid, b["fit"]["C"] * pc, "r--",
                           label=f"S73, C = {b['fit']['C']:.3f} ± {b['fit']['C_stderr']:.3f}")
        ax[1].set(xlabel=r"$R$ [$r_c$]", ylabel=r"$\Delta p_c$ [$k_BT_0/r_c^3$]", title="(b)")
        ax[1].legend()
        fig.tight_layout()
        fig.savefig(out / "fig_s6_buckling.png", dpi=120)
        plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small, fast variant")
    parser.add_argument("--out", default="out/emb", help="output directory")
    parser.add_argument("--parts", default="stretch,compress,buckle")
    parser.add_argument("--buckling-level", type=int, default=None,
                        help="icosphere level for buckling (default 3; quick 2)")
    parser.add_argument("--buckling-radii", default=None,
                        help="comma-separated radii (default 3,4,5,6; quick 3,4)")
    parser.add_argument("--no-volume-control", action="store_true",
                        help="buckling: pressure control only (dp_c and the C fit)")
    args = parser.parse_args(argv)
    res = run(args.quick, args.out, parts=tuple(args.parts.split(",")),
              buckling_level=args.buckling_level, volume_control=not args.no_volume_control,
              buckling_radii=None if args.buckling_radii is None
              else [float(r) for r in args.buckling_radii.split(",")])
    if "stretching" in res:
        for r in res["stretching"]["rows"]:
            print(f"stretch F = {r['force']:.4g}: D = {r['diameter']:.5f}, S65 "
                  f"{r['diameter_S65']:.5f}, error of the change {r['rel_error_of_change']:+.3f}")
    if "compression" in res:
        for name in ("isotropic", "orthotropic"):
            c = res["compression"][name]
            print(f"compression {name}: slope rel. error {c['slope_rel_error']:+.4f}, "
                  f"small dp {c['small_dp_rel_error']:+.4f}")
    if "buckling" in res and res["buckling"]["fit"]:
        f = res["buckling"]["fit"]
        print(f"buckling: C = {f['C']:.4f} +- {f['C_stderr']:.4f} (paper 0.52 +- 0.01), "
              f"exponent {f['exponent']:.3f} +- {f['exponent_stderr']:.3f}")
        for r in res["buckling"]["radii"]:
            vc = r.get("volume_control")
            if vc and vc["peak_dp"] is not None:
                print(f"  R = {r['R']:g}: volume-controlled peak dp {vc['peak_dp']:.2f} vs "
                      f"eigenvalue dp_c {r['dp_c']:.2f} ({vc['peak_vs_dp_c']:+.2e}); snap "
                      f"dp {vc['snap_dp'][0]:.1f} -> {vc['snap_dp'][1]:.1f}")
    print(f"wrote {args.out}/ in {res['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
