"""SI S3.1, Figs. S3-S5: stretching and shearing of an orthotropic sheet.

The tests are :func:`dpdjax.mechanics.sheet.moduli` (its module docstring says how
each one loads and measures the sheet: m = e_x; E_t = 50, E_l = 250, nu_lt = 0.8,
G = 5.7 k_BT0/r_c^2, nu_tl = 0.16 by S23): stretch along x (E_l, nu_lt), along y
(E_t, nu_tl), simple shear (G), strains in the bulk and from the sides. This script
picks the sheet (``--quick``: 10 x 5 at edge 0.5 instead of 20 x 10 at 0.4) and the
strains, writes the JSON and draws Figs. S3-S5.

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
from dpdjax.mechanics.sheet import (POISSON_LT, POISSON_TL, SHEAR, YOUNG_L,  # noqa: E402
                                    YOUNG_T, moduli)
from dpdjax.plotting import save_figure  # noqa: E402


def run(quick: bool = False, out_dir: str | pathlib.Path | None = "out/sheet",
        plot: bool = True) -> dict:
    """Run the three tests; returns the JSON-able results (also written to out_dir)."""
    t0 = time.time()
    size, edge = ((10.0, 5.0), 0.5) if quick else ((20.0, 10.0), 0.4)
    strains = [1e-3, 1e-2] if quick else [1e-3, 2.5e-3, 5e-3, 7.5e-3, 1e-2]
    results, mesh, fields = moduli(size, edge, strains)
    results["seconds"] = time.time() - t0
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
    save_figure(fig, out / "fig_s3_stress_strain.png", dpi=120)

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
        save_figure(fig, out / fname, dpi=120)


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
