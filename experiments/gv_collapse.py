"""GV collapse pressure against Bright & Walsby's measurements (issue 19, part 1).

For GVs of several diameters (Table S3 wall: E_t, E_l, nu_lt, h, f_scale; height 500 nm
and cone height 75 nm as in Table S3), the quasi-static critical pressure
(:func:`dpdjax.mechanics.collapse.critical_pressure`: the lowest Hessian eigenvalue on
the pressurised path reaching zero, located to 1e-8), converted to MPa with the GV
unit set (r_c = 35 nm, f_scale = 0.079: p [MPa] = p_model k_BT0 / r_c^3 / f_scale / 1e6),
its mode (circumferential wave number n, axial half-waves m; the mesh edge scales
with d, so every GV has the same number of vertices around), Donnell's orthotropic
estimate (:func:`dpdjax.mechanics.shells.donnell_buckling_pressure`, L = H_cyl) and the
law p_c = 461 d^-1.53 MPa, with d p_c / d(kappa_b, Delta kappa_b) by implicit
differentiation. ``--edges`` adds a mesh-convergence series at 140 nm.

Writes ``out/gv_collapse/gv_collapse.json`` and ``.png``.

    .venv/bin/python experiments/gv_collapse.py [--quick] [--edge 0.5]
        [--diameters 85 100 140 200 250] [--edges 0.8 0.6 0.5] [--anisotropy 0]
    .venv/bin/python experiments/gv_collapse.py --replot MAIN.json [OTHER.json ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax.mechanics import collapse, gv as gv_mech, shells  # noqa: E402
from dpdjax.mechanics.problem import make_problem  # noqa: E402
from dpdjax.mesh import gas_vesicle  # noqa: E402


def one(diameter_nm: float, edge: float, anisotropy: float, log) -> dict:
    """One GV; ``edge`` is the mesh edge at 140 nm, scaled with the diameter (the same
    number of vertices around the circumference at every d)."""
    t0 = time.time()
    geo, params = collapse.gv_wall(diameter_nm, bending_anisotropy=anisotropy)
    mesh = gas_vesicle(geo["diameter"], geo["height"], geo["cone_height"],
                       edge_length=edge * diameter_nm / 140.0)
    problem = make_problem(mesh, model=gv_mech.MODEL)
    donnell = shells.donnell_buckling_pressure(params, geo["radius"], geo["cylinder_height"])
    point = collapse.critical_pressure(problem, params, donnell["pressure"], log=log)
    sens = collapse.critical_sensitivities(problem, params, point)["d_pressure_d_params"]
    mode = collapse.mode_numbers(mesh, problem, point.mode)
    phi, z, radial = collapse.radial_mode(mesh, problem, point.mode)
    row = {"diameter_nm": diameter_nm, "edge": edge, "vertices": mesh.n_vertices,
           "bending_anisotropy": anisotropy,
           "p_c_model": point.pressure, "p_c_MPa": collapse.to_mpa(point.pressure),
           "donnell_MPa": collapse.to_mpa(donnell["pressure"]),
           "donnell_n": donnell["n"], "donnell_m": donnell["m"],
           "bright_walsby_MPa": float(collapse.bright_walsby(diameter_nm)),
           "mode": mode, "dp_c_d_bending": sens.bending,
           "dp_c_d_bending_anisotropy": sens.bending_anisotropy,
           "mode_map": {"phi": phi.tolist(), "z": z.tolist(),
                        "radial": (radial / np.max(np.abs(radial))).tolist()},
           "seconds": time.time() - t0}
    log(f"d = {diameter_nm} nm, edge {edge}: p_c = {row['p_c_MPa']:.4f} MPa (Donnell "
        f"{row['donnell_MPa']:.4f}, law {row['bright_walsby_MPa']:.4f}), n = {mode['n']}, "
        f"m = {mode['m']}, {row['seconds']:.0f} s")
    return row


def plot(rows, convergence, path: Path, overlays=()) -> None:
    """p_c(d) with Donnell and the law (and ``overlays``: other runs' rows, e.g. the
    anisotropic model); the mesh convergence at 140 nm; the 140 nm buckling mode."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    d = np.array([r["diameter_nm"] for r in rows])
    grid = np.geomspace(70, 300, 50)
    ax = axes[0]
    ax.loglog(grid, collapse.bright_walsby(grid), "k-", label="Bright & Walsby 461 d^-1.53")
    ax.loglog(d, [r["p_c_MPa"] for r in rows], "o",
              label=f"quasi-static, Delta kappa_b = {rows[0]['bending_anisotropy']:g}")
    ax.loglog(d, [r["donnell_MPa"] for r in rows], "s--", mfc="none", label="Donnell")
    for extra in overlays:
        ax.loglog([r["diameter_nm"] for r in extra], [r["p_c_MPa"] for r in extra], "D",
                  label=f"quasi-static, Delta kappa_b = {extra[0]['bending_anisotropy']:g}")
    for r in rows + [r for extra in overlays for r in extra]:
        ax.annotate(f"n={r['mode']['n']}", (r["diameter_nm"], r["p_c_MPa"]), fontsize=7)
    ax.set(xlabel="diameter d (nm)", ylabel="critical pressure (MPa)")
    ax.legend(fontsize=7)
    ax = axes[1]
    if convergence:
        ax.plot([1000 / r["vertices"] for r in convergence],
                [r["p_c_MPa"] for r in convergence], "o-")
        ax.axhline(convergence[0]["donnell_MPa"], color="k", ls="--", label="Donnell")
        ax.set(xlabel="1000 / vertices", ylabel="p_c at 140 nm (MPa)", xlim=(0, None),
               title="mesh convergence")
        ax.legend(fontsize=7)
    ax = axes[2]
    # the 140 nm mode of the main series (finest mesh), else of the last overlay's
    for candidates in [rows + convergence] + [extra for extra in overlays[::-1]]:
        shown = [r for r in candidates if r.get("mode_map") and r["diameter_nm"] == 140]
        if shown:
            r = max(shown, key=lambda r: r["vertices"])
            m = r["mode_map"]
            sc = ax.scatter(m["phi"], m["z"], c=m["radial"], cmap="RdBu", s=8, vmin=-1,
                            vmax=1)
            fig.colorbar(sc, ax=ax, label="radial displacement (mode, normalised)")
            ax.set(xlabel="phi (rad)", ylabel="z (r_c)",
                   title=f"buckling mode, 140 nm, Delta kappa_b = {r['bending_anisotropy']:g}"
                         f": n = {r['mode']['n']}, m = {r['mode']['m']}")
            break
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="edge 0.8, diameters 100 140 200, no convergence series")
    ap.add_argument("--edge", type=float, default=0.5,
                    help="mesh edge (r_c) at d = 140 nm, scaled with d")
    ap.add_argument("--diameters", type=float, nargs="+", default=[85, 100, 140, 200, 250])
    ap.add_argument("--edges", type=float, nargs="*", default=[0.8, 0.6, 0.5],
                    help="the mesh-convergence series at 140 nm")
    ap.add_argument("--anisotropy", type=float, default=0.0, help="Delta kappa_b (k_BT0)")
    ap.add_argument("--out", default="out/gv_collapse")
    ap.add_argument("--replot", nargs="+", metavar="JSON",
                    help="no runs: plot these reports (the first the main series, the "
                         "others overlaid)")
    args = ap.parse_args(argv)
    if args.replot:
        reports = [json.loads(Path(p).read_text()) for p in args.replot]
        rows = reports[0]["rows"]
        convergence = [r for rep in reports for r in rep["convergence"] + rep["rows"]
                       if r["diameter_nm"] == 140]
        convergence = sorted({r["vertices"]: r for r in convergence
                              if r["bending_anisotropy"] == rows[0]["bending_anisotropy"]}
                             .values(), key=lambda r: r["vertices"])
        Path(args.out).mkdir(parents=True, exist_ok=True)
        plot(rows, convergence, Path(args.out) / "gv_collapse.png",
             [rep["rows"] for rep in reports[1:]     # same wall: convergence points only
              if rep["rows"][0]["bending_anisotropy"] != rows[0]["bending_anisotropy"]])
        return
    if args.quick:
        args.edge, args.diameters, args.edges = 0.8, [100, 140, 200], []
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [one(d, args.edge, args.anisotropy, print) for d in args.diameters]
    convergence = [r for r in rows if r["diameter_nm"] == 140]
    convergence += [one(140, e, args.anisotropy, print) for e in args.edges
                    if not any(r["edge"] == e for r in convergence)]
    convergence.sort(key=lambda r: r["vertices"])
    d = np.log([r["diameter_nm"] for r in rows])
    fit = np.polyfit(d, np.log([r["p_c_MPa"] for r in rows]), 1) if len(rows) > 1 else None
    report = {"rows": rows, "convergence": convergence,
              "exponent": None if fit is None else float(fit[0]),
              "law": {"prefactor_MPa": collapse.BRIGHT_WALSBY[0],
                      "exponent": collapse.BRIGHT_WALSBY[1]},
              "conversion": "p [MPa] = p_model x k_BT0 / r_c^3 / f_scale / 1e6 (GV set: "
                            "r_c = 35 nm, f_scale = 0.079)"}
    (out / "gv_collapse.json").write_text(json.dumps(jsonable(report), indent=1))
    plot(rows, convergence, out / "gv_collapse.png")
    print("| d (nm) | vertices | p_c (MPa) | Donnell | law | n, m |")
    print("|---|---|---|---|---|---|")
    for r in rows + [c for c in convergence if c not in rows]:
        print(f"| {r['diameter_nm']:.0f} | {r['vertices']} | {r['p_c_MPa']:.4f} | "
              f"{r['donnell_MPa']:.4f} | {r['bright_walsby_MPa']:.4f} | "
              f"{r['mode']['n']}, {r['mode']['m']} |")
    if fit is not None:
        print(f"exponent of d: {fit[0]:.3f} (law {collapse.BRIGHT_WALSBY[1]})")


if __name__ == "__main__":
    main()
