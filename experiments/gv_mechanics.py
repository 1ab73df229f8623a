"""SI S3.3, Fig. S7: stretching, torsion and compression of a gas vesicle.

The measurements are :mod:`dpdjax.mechanics.gv` (whose docstring says what each one
does and compares with: S74, S75, G of Fig. S7a, S78) on the Table S3 GV shell; this
script picks the mesh (``--quick``: edge 0.8 instead of 0.4) and the strains, writes
the JSON and draws Fig. S7 and the compression plot.

* Stretching: axial cap forces; E_l (S74) and nu_lt (S75) from the middle cylinder.
* Torsion: both caps held and turned by +-theta/2; G from the torque.
* Compression: pressure dp; the whole-GV and the middle-cylinder volumetric strain
  against S78.

Usage: ``python experiments/gv_mechanics.py [--quick] [--out out/gv]``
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
from dpdjax.mechanics import gv  # noqa: E402
from dpdjax.mechanics.measure import gv_strain_groups  # noqa: E402
from dpdjax.mechanics.problem import make_problem  # noqa: E402
from dpdjax.mechanics.shells import gv_geometry, gv_params, orthotropic_constants  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402


def run(quick: bool = False, out_dir="out/gv", plot: bool = True,
        parts=("stretch", "torsion", "compress")) -> dict:
    t0 = time.time()
    params = gv_params()
    edge = 0.8 if quick else 0.4
    mesh = gv.gv_mesh(edge)
    strains = [1e-3, 1e-2] if quick else [1e-3, 2.5e-3, 5e-3, 1e-2]
    res = {"quick": quick, "mesh": {"vertices": mesh.n_vertices, "edge_length": edge,
                                    "middle_vertices": len(gv_strain_groups(mesh)[0])},
           "geometry": gv_geometry(), "params": params._asdict(),
           "theory": orthotropic_constants(params)}
    fields = {}
    # one free GV for both (each Problem costs a compilation)
    free = (make_problem(mesh, model=gv.MODEL) if "stretch" in parts or "compress" in parts
            else None)
    if "stretch" in parts:
        res["stretching"] = gv.stretching(mesh, params, strains, problem=free)
    if "torsion" in parts:
        res["torsion"], fields = gv.torsion(mesh, params, strains)
    if "compress" in parts:
        res["compression"] = gv.compression(
            mesh, params, [0.2, 1.0] if quick else [0.1, 0.25, 0.5, 1.0], problem=free)
    res["seconds"] = time.time() - t0
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "gv_mechanics.json").write_text(json.dumps(jsonable(res), indent=1))
        if plot:
            _plot(out, res, mesh, fields, params)
    return res


def _plot(out, res, mesh, fields, params):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import jax.numpy as jnp
    from dpdjax.membrane import reference_geometry

    fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
    if "stretching" in res:
        rows = res["stretching"]["rows"]
        ax[0].plot([r["eps_zz"] for r in rows], [r["sigma_zz"] for r in rows], "o",
                   label=r"$\sigma_{zz}$ vs $\varepsilon_{zz}$")
        e = np.linspace(0, max(r["eps_zz"] for r in rows), 10)
        ax[0].plot(e, res["theory"]["E_l"] * e, "k--", lw=0.8, label=r"$E_l$ (S74)")
        ax[0].plot([r["eps_zz"] for r in rows], [r["nu_lt"] * r["sigma_zz"] for r in rows],
                   "s", label=r"$\nu_{lt}\,\sigma_{zz}$ measured")
        ax[0].plot(e, res["theory"]["nu_lt"] * res["theory"]["E_l"] * e, "k:", lw=0.8)
        ax[0].set(xlabel=r"$\varepsilon_{zz}$", ylabel=r"[$k_BT_0/r_c^2$]",
                  title="GV stretching")
        ax[0].legend(fontsize=8)
    if "torsion" in res:
        rows = res["torsion"]["rows"]
        g = np.array([r["gamma"] for r in rows])
        ax[1].plot(g, [r["sigma"] for r in rows], "o", label="quasi-static")
        ax[1].plot(g, res["theory"]["G"] * g, "k--", lw=0.8, label=r"$G\gamma$")
        ax[1].set(xlabel=r"$\gamma = R\theta/H_{cyl}^0$",
                  ylabel=r"$\sigma_{\varphi r}$ [$k_BT_0/r_c^2$]", title="(a) GV torsion")
        ax[1].legend()
        key = sorted(fields)[-1]
        ref = reference_geometry(mesh)
        x = fields[key]
        # per-vertex elastic energy: a third of each triangle's, by autodiff-free split
        from dpdjax.membrane.lim import deformation_gradient, invariants
        a, b, cc, _ = deformation_gradient(jnp.asarray(x), ref)
        alpha, beta = invariants(a, b, cc)
        e_tri = np.asarray(ref.area * (0.5 * params.area_modulus * alpha**2
                                       + params.shear_modulus * beta))
        e_v = np.zeros(mesh.n_vertices)
        for k in range(3):
            np.add.at(e_v, mesh.triangles[:, k], e_tri / 3)
        ax2 = ax[2]
        sc = ax2.scatter(x[:, 2], x[:, 0], c=e_v, s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax2, label="isotropic elastic energy per vertex")
        ax2.set(xlabel=r"$z$ [$r_c$]", ylabel=r"$x$ [$r_c$]", aspect="equal",
                title=f"(b) side view, {key.replace('torsion_', 'γ = ')}")
    if "compression" in res:
        pass
    save_figure(fig, out / "fig_s7_gv.png", dpi=120)
    if "compression" in res:
        fig, ax = plt.subplots(figsize=(5, 3.8))
        rows = res["compression"]["rows"]
        dp = [r["dp"] for r in rows]
        ax.plot(dp, [r["dV_over_V0"] for r in rows], "o", label="whole GV")
        ax.plot(dp, [r["cylinder_volumetric_strain"] for r in rows], "s",
                label=r"cylinder middle $\varepsilon_{zz}+2\varepsilon_{\varphi\varphi}$")
        ax.plot(dp, [r["S78"] for r in rows], "k--", label="S78")
        ax.set(xlabel=r"$\Delta p$ [$k_BT_0/r_c^3$]", ylabel=r"$\Delta V/V_0$",
               title="GV compression")
        ax.legend(fontsize=8)
        save_figure(fig, out / "gv_compression.png", dpi=120)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small, fast variant")
    parser.add_argument("--out", default="out/gv", help="output directory")
    parser.add_argument("--parts", default="stretch,torsion,compress")
    args = parser.parse_args(argv)
    res = run(args.quick, args.out, parts=tuple(args.parts.split(",")))
    print("theory:", {k: round(v, 2) for k, v in res["theory"].items()})
    for part in ("stretching", "torsion"):
        if part in res:
            for key, m in res[part].items():
                if key != "rows":
                    print(f"{part} {key}: target {m['target']:.5g}, values "
                          f"{np.round(m['values'], 4).tolist()}, "
                          f"max rel err {m['max_rel_error']:.3e}")
    if "compression" in res:
        c = res["compression"]
        print(f"compression: whole GV vs S78 {c['whole_small_dp_rel_error']:+.3f}, "
              f"cylinder middle vs S78 {c['cylinder_small_dp_rel_error']:+.3f}")
    print(f"wrote {args.out}/ in {res['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
