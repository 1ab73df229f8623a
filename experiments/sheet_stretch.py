"""SI S3.1, Figs. S3-S5: stretching and shearing of an orthotropic sheet.

A flat rectangular sheet (m = e_x; E_t = 50, E_l = 250, nu_lt = 0.8, G = 5.7 k_BT0/r_c^2,
so nu_tl = nu_lt E_t / E_l = 0.16 by S23), in-plane only (every z DOF held at 0; no
bending energy: the sheet is flat). Quasi-static equilibria (dpdjax.quasistatic):

* stretch along x: uniform traction sigma_xx on the left and right sides, consistent
  nodal forces (half of each boundary edge's share to each end); E_l = sigma / eps_xx,
  nu_lt = -eps_yy / eps_xx;
* stretch along y: the same on top and bottom; E_t, nu_tl;
* shear: the affine simple shear u_x = gamma (y - L_y/2) prescribed on the whole
  boundary; sigma_xy = (sum of the x support forces on the top side) / L_x; G.
  Also the SI-like variant with only the top and bottom rows displaced (left/right
  free) for the u_x field of Fig. S5 and its *apparent* modulus.

Strain: measured in the bulk (affine fit of the interior vertices, away from the
sides, rotation removed) and from the mean positions of the sides. With consistent
edge loads the linear (CST) element passes the patch test: the uniform state is an
exact discrete equilibrium, so both agree; with equal forces per boundary vertex (the
corners overloaded) they differ near the corners and the bulk value is the right
one. Both are reported (and the equal-force variant, to show the difference).
Stress is nominal (force per reference side length), strain the Biot (stretch - 1).

Usage: ``python experiments/sheet_stretch.py [--quick] [--out out/sheet]``
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax import elastic, quasistatic as qs  # noqa: E402
from dpdjax.membrane import MembraneModel, MembraneParams  # noqa: E402
from dpdjax.mesh import sheet  # noqa: E402

YOUNG_T, YOUNG_L, POISSON_LT, SHEAR = 50.0, 250.0, 0.8, 5.7   # SI S3.1
POISSON_TL = POISSON_LT * YOUNG_T / YOUNG_L                   # S23: 0.16


def sheet_params() -> MembraneParams:
    ka, mu, mul, c = (float(v) for v in elastic.orthotropic_moduli(
        YOUNG_T, YOUNG_L, POISSON_LT, SHEAR))
    return MembraneParams(area_modulus=ka, shear_modulus=mu, longitudinal_shear=mul,
                          anisotropic_stiffness=c)


def run(quick: bool = False, out_dir: str | pathlib.Path | None = "out/sheet",
        plot: bool = True) -> dict:
    """Run the three tests; returns the JSON-able results (also written to out_dir)."""
    t0 = time.time()
    size, edge = ((10.0, 5.0), 0.5) if quick else ((20.0, 10.0), 0.4)
    strains = [1e-3, 1e-2] if quick else [1e-3, 2.5e-3, 5e-3, 7.5e-3, 1e-2]
    mesh = sheet(*size, edge)
    params = sheet_params()
    model = MembraneModel(elasticity="orthotropic", bending=False)
    # Dead tensile loads stiffen the rotations: pin translations only (qs.make_problem).
    free_sheet = qs.make_problem(mesh, model=model, axis=(1.0, 0.0, 0.0),
                                 fixed={"all": "z"}, pin_rigid="translations")
    X = mesh.vertices
    lx, ly = size
    results = {"mesh": {"vertices": mesh.n_vertices, "size": size, "edge_length": edge},
               "input": {"E_t": YOUNG_T, "E_l": YOUNG_L, "nu_lt": POISSON_LT,
                         "nu_tl": POISSON_TL, "G": SHEAR}}
    fields = {}

    def stretch(direction):
        sides = ("left", "right") if direction == "x" else ("bottom", "top")
        k = 0 if direction == "x" else 1
        modulus = YOUNG_L if direction == "x" else YOUNG_T
        rows = []
        for eps in strains:
            sigma = modulus * eps
            t = np.zeros(3)
            t[k] = sigma
            forces = (qs.edge_traction_forces(mesh, sides[1], t)
                      + qs.edge_traction_forces(mesh, sides[0], -t))
            eq = qs.solve(free_sheet, params, qs.make_load(free_sheet, forces=forces))
            s = qs.sheet_strains(mesh, eq.positions)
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
        eq = qs.solve(free_sheet, params, qs.make_load(free_sheet, forces=forces))
        s = qs.sheet_strains(mesh, eq.positions)
        equal = {"strain_bulk": s["bulk"][k, k], "strain_boundary": s["boundary"][k],
                 "modulus_bulk": modulus * strains[-1] / s["bulk"][k, k],
                 "modulus_boundary": modulus * strains[-1] / s["boundary"][k]}
        return rows, equal

    rows_x, equal_x = stretch("x")
    rows_y, equal_y = stretch("y")

    # shear: affine boundary, and top/bottom rows only
    boundary = np.zeros(mesh.n_vertices, dtype=bool)
    boundary[mesh.boundary_vertices] = True
    clamp_all = qs.dof_mask(mesh, {"all": "z"})
    clamp_all[boundary, :2] = True
    affine = qs.make_problem(mesh, model=model, axis=(1.0, 0.0, 0.0), fixed=clamp_all)
    clamp_tb = qs.dof_mask(mesh, {"all": "z", "top": "xy", "bottom": "xy"})
    top_bottom = qs.make_problem(mesh, model=model, axis=(1.0, 0.0, 0.0),
                                 fixed=clamp_tb)
    top = mesh.groups["top"]
    rows_shear = []
    for gamma in strains:
        disp = np.zeros_like(X)
        disp[:, 0] = gamma * (X[:, 1] - 0.5 * ly)
        eq = qs.solve(affine, params, qs.make_load(affine, displacements=disp))
        sigma = eq.reactions[top, 0].sum() / lx
        s = qs.sheet_strains(mesh, eq.positions)
        eq2 = qs.solve(top_bottom, params, qs.make_load(top_bottom, displacements=disp))
        sigma2 = eq2.reactions[top, 0].sum() / lx
        s2 = qs.sheet_strains(mesh, eq2.positions)
        rows_shear.append({"gamma": gamma, "sigma": sigma, "gamma_bulk": 2 * s["bulk"][0, 1],
                           "modulus": sigma / gamma,
                           "top_bottom_sigma": sigma2,
                           "top_bottom_gamma_bulk": 2 * s2["bulk"][0, 1],
                           "top_bottom_apparent_modulus": sigma2 / gamma})
        fields[f"shear_{gamma}"] = eq2.positions - X

    def summary(rows, key, target):
        values = np.array([r[key] for r in rows])
        worst = values[np.argmax(np.abs(values - target))]
        return {"target": target, "values": values.tolist(), "worst": float(worst),
                "max_rel_error": float(np.max(np.abs(values / target - 1.0))),
                "small_strain": float(values[0]),
                "small_strain_rel_error": float(abs(values[0] / target - 1.0))}

    results.update({
        "stretch_x": rows_x, "stretch_y": rows_y, "shear": rows_shear,
        "equal_force_corners": {"x": equal_x, "y": equal_y},
        "measured": {
            "E_l": summary(rows_x, "modulus", YOUNG_L),
            "nu_lt": summary(rows_x, "poisson", POISSON_LT),
            "E_t": summary(rows_y, "modulus", YOUNG_T),
            "nu_tl": summary(rows_y, "poisson", POISSON_TL),
            "G": summary(rows_shear, "modulus", SHEAR),
            "G_apparent_top_bottom_only": summary(rows_shear, "top_bottom_apparent_modulus",
                                                  SHEAR),
        },
        "bulk_vs_boundary_max_difference": float(max(
            abs(r["strain"] / r["strain_boundary"] - 1) for r in rows_x + rows_y)),
        "seconds": time.time() - t0,
    })
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "sheet_stretch.json").write_text(json.dumps(jsonable(results), indent=1))
        if plot:
            _plot(out, results, mesh, fields, strains)
    return results




def _plot(out, results, mesh, fields, strains):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    e = np.linspace(0, max(strains), 10)
    for rows, name, mod, mk in ((results["stretch_x"], r"$\sigma_{xx}$", YOUNG_L, "o"),
                                (results["stretch_y"], r"$\sigma_{yy}$", YOUNG_T, "s")):
        ax[0].plot([r["strain"] for r in rows], [r["sigma"] for r in rows], mk, label=name)
        ax[0].plot(e, mod * e, "k--", lw=0.8)
    ax[0].set(xlabel=r"strain $\varepsilon$", ylabel=r"stress [$k_BT_0/r_c^2$]",
              title="(a) stretching")
    ax[0].legend()
    for rows, name, target, mk in ((results["stretch_x"], r"$\nu_{lt}$", POISSON_LT, "o"),
                                   (results["stretch_y"], r"$\nu_{tl}$", POISSON_TL, "s")):
        ax[1].plot([r["strain"] for r in rows], [r["poisson"] for r in rows], mk, label=name)
        ax[1].axhline(target, color="k", ls="--", lw=0.8)
    ax[1].set(xlabel=r"strain $\varepsilon$", ylabel="Poisson's ratio", title="(b)",
              ylim=(0, 1))
    ax[1].legend()
    rows = results["shear"]
    ax[2].plot([r["gamma"] for r in rows], [r["sigma"] for r in rows], "o",
               label="affine boundary")
    ax[2].plot([r["gamma"] for r in rows], [r["top_bottom_sigma"] for r in rows], "^",
               label="top/bottom only (apparent)")
    ax[2].plot(e, SHEAR * e, "k--", lw=0.8, label=r"$G\gamma$")
    ax[2].set(xlabel=r"shear strain $\gamma$", ylabel=r"$\sigma_{xy}$ [$k_BT_0/r_c^2$]",
              title="(c) shear")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_s3_stress_strain.png", dpi=120)
    plt.close(fig)

    X = mesh.vertices
    for prefix, label, fname in (("x", r"$\sigma_{xx}$", "fig_s4_ux_stretch.png"),
                                 ("shear", r"$\gamma$", "fig_s5_ux_shear.png")):
        keys = [k for k in fields if k.startswith(prefix + "_")]
        keys = [keys[0], keys[len(keys) // 2], keys[-1]]
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.2))
        for a, k in zip(ax, keys):
            value = float(k.split("_")[-1])
            sc = a.tripcolor(X[:, 0], X[:, 1], mesh.triangles, fields[k][:, 0],
                             shading="gouraud", cmap="coolwarm")
            fig.colorbar(sc, ax=a, label=r"$u_x$ [$r_c$]")
            tag = (f"{label} = {YOUNG_L * value:.3g}" if prefix == "x"
                   else f"{label} = {value:g}")
            a.set(aspect="equal", xlabel=r"$x$ [$r_c$]", ylabel=r"$y$ [$r_c$]", title=tag)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=120)
        plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small, fast variant")
    parser.add_argument("--out", default="out/sheet", help="output directory")
    args = parser.parse_args(argv)
    res = run(args.quick, args.out)
    for key, m in res["measured"].items():
        print(f"{key:28s} target {m['target']:8.4g}  worst {m['worst']:9.5g}  "
              f"max rel err {m['max_rel_error']:.2e}")
    print(f"bulk vs boundary strain: max rel diff {res['bulk_vs_boundary_max_difference']:.1e}")
    print(f"wrote {args.out}/ in {res['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
