"""SI S3.3, Fig. S7: stretching, torsion and compression of a gas vesicle.

Quasi-static equilibria (dpdjax.quasistatic) of the Table S3 GV shell in the GV unit
set (D_0 = 4, H = 14.3, H_cone = 2.1 r_c; K_a = 3.11e4, mu = mu_L = 1.67e4,
c = 1.43e5 k_BT0/r_c^2, kappa_b = 16.14 k_BT0), orthotropic S14 with the axis from the
cone tips (S55, exact gradient) plus Kantor bending S33. Engineering constants of the
model: E_t, E_l, nu_lt, G from S28-S31 (S30 corrected, dpdjax.elastic).

* Stretching: total force F along +z on the top cap vertices and -z on the bottom cap
  (equal shares; the caps include the rims). In the middle half of the cylinder
  (|z| < H_cyl / 4, away from the cone junctions) the axial strain is the slope of a
  least-squares fit z = (1 + eps_zz) z_0 + c and the hoop strain the mean r / r_0 - 1;
  then E_l = F / (2 pi R_0 eps_zz) (S74) and nu_lt = -eps_phiphi / eps_zz (S75).
* Torsion: both caps held rigidly (every DOF prescribed) and turned by +-theta/2 about
  the axis; gamma = R_0 theta / H_cyl^0; the torque T about the axis is the sum of
  r x (support force) over the top cap; the shear stress of a thin tube
  sigma_phiz = T / (2 pi R_0^2); G = sigma / gamma (Fig. S7a).
* Compression: pressure dp; the whole-GV dV/V_0 and the volumetric strain of the
  middle of the cylinder (eps_zz + 2 eps_phiphi, as S78 assumes) against S78.

Usage: ``python experiments/gv_mechanics.py [--quick] [--out out/gv]``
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
from dpdjax.mesh import gas_vesicle  # noqa: E402

MODEL = MembraneModel(elasticity="orthotropic")


def gv_params() -> MembraneParams:
    t = units.gv_parameters()
    return MembraneParams(area_modulus=t["area_modulus"].model,
                          shear_modulus=t["shear_modulus"].model,
                          longitudinal_shear=t["longitudinal_shear"].model,
                          anisotropic_stiffness=t["anisotropic_stiffness"].model,
                          bending=t["bending"].model)


def gv_geometry() -> dict:
    t = units.gv_parameters()
    d, h, hc = t["diameter"].model, t["height"].model, t["cone_height"].model
    return {"diameter": d, "height": h, "cone_height": hc, "radius": d / 2,
            "cylinder_height": h - 2 * hc}


def constants(params: MembraneParams) -> dict:
    et, el, nu, g = (float(v) for v in elastic.orthotropic_constants(
        params.area_modulus, params.shear_modulus, params.longitudinal_shear,
        params.anisotropic_stiffness))
    return {"E_t": et, "E_l": el, "nu_lt": nu, "G": g}


def _cylinder_strains(X, x, middle):
    """(eps_zz, eps_phiphi) of the middle of the cylinder (module docstring)."""
    slope = np.polyfit(X[middle, 2], x[middle, 2], 1)[0]
    r0 = np.hypot(X[middle, 0], X[middle, 1])
    r = np.hypot(x[middle, 0], x[middle, 1])
    return slope - 1.0, float(np.mean(r / r0) - 1.0)


def run(quick: bool = False, out_dir="out/gv", plot: bool = True,
        parts=("stretch", "torsion", "compress")) -> dict:
    t0 = time.time()
    geo = gv_geometry()
    params = gv_params()
    c = constants(params)
    edge = 0.8 if quick else 0.4
    mesh = gas_vesicle(geo["diameter"], geo["height"], geo["cone_height"], edge_length=edge)
    X = mesh.vertices
    r0, hcyl = geo["radius"], geo["cylinder_height"]
    cyl = np.zeros(mesh.n_vertices, dtype=bool)
    cyl[mesh.groups["cylinder"]] = True
    middle = cyl & (np.abs(X[:, 2]) < hcyl / 4)
    strains = [1e-3, 1e-2] if quick else [1e-3, 2.5e-3, 5e-3, 1e-2]
    res = {"quick": quick, "mesh": {"vertices": mesh.n_vertices, "edge_length": edge,
                                    "middle_vertices": int(middle.sum())},
           "geometry": geo, "params": params._asdict(), "theory": c}
    fields = {}
    free = None
    if "stretch" in parts or "compress" in parts:
        free = qs.make_problem(mesh, model=MODEL)
    if "stretch" in parts:
        rows = []
        for eps in strains:
            force = eps * c["E_l"] * 2 * math.pi * r0                      # S74 inverted
            f = qs.axial_cap_forces(mesh, force)
            eq = qs.solve(free, params, qs.make_load(free, forces=f))
            ezz, epp = _cylinder_strains(X, eq.positions, middle)
            sigma = force / (2 * math.pi * r0)
            rows.append({"force": force, "sigma_zz": sigma, "eps_zz": ezz, "eps_phiphi": epp,
                         "E_l": sigma / ezz, "nu_lt": -epp / ezz,
                         "eps_zz_S74": sigma / c["E_l"],
                         "eps_phiphi_S75": -c["nu_lt"] * sigma / c["E_l"],
                         "pin_reaction": eq.pin_reaction})
        res["stretching"] = {"rows": rows, **_summary(rows, {"E_l": c["E_l"],
                                                             "nu_lt": c["nu_lt"]})}
    if "torsion" in parts:
        held = qs.make_problem(mesh, model=MODEL,
                               fixed={"cap_top": "xyz", "cap_bottom": "xyz"})
        top, bottom = mesh.groups["cap_top"], mesh.groups["cap_bottom"]
        rows = []
        for gamma in strains:
            theta = gamma * hcyl / r0
            disp = (qs.rotation_displacements(X, top, theta / 2)
                    + qs.rotation_displacements(X, bottom, -theta / 2))
            eq = qs.solve(held, params, qs.make_load(held, displacements=disp))
            rx = eq.positions[top]
            support = eq.reactions[top]
            torque = float(np.sum(rx[:, 0] * support[:, 1] - rx[:, 1] * support[:, 0]))
            sigma = torque / (2 * math.pi * r0**2)
            rows.append({"theta": theta, "gamma": gamma, "torque": torque, "sigma": sigma,
                         "G": sigma / gamma, "max_energy_vertex": None})
            fields[f"torsion_{gamma}"] = eq.positions
        res["torsion"] = {"rows": rows, **_summary(rows, {"G": c["G"]})}
    if "compress" in parts:
        v0 = mesh.signed_volume()
        slope_theory = -r0 / (2 * c["E_l"]) * (1 - 4 * c["nu_lt"] + 4 * c["E_l"] / c["E_t"])
        rows = []
        for rel in ([0.2, 1.0] if quick else [0.1, 0.25, 0.5, 1.0]):
            dp = rel * 0.005 / abs(slope_theory)                            # |dV/V| <= 0.5 %
            eq = qs.solve(free, params, qs.make_load(free, pressure=dp))
            ezz, epp = _cylinder_strains(X, eq.positions, middle)
            rows.append({"dp": dp, "dV_over_V0": eq.volume / v0 - 1, "S78": slope_theory * dp,
                         "cylinder_volumetric_strain": ezz + 2 * epp,
                         "whole_rel_error": (eq.volume / v0 - 1) / (slope_theory * dp) - 1,
                         "cylinder_rel_error": (ezz + 2 * epp) / (slope_theory * dp) - 1})
        res["compression"] = {"rows": rows, "S78_slope": slope_theory,
                              "whole_small_dp_rel_error": rows[0]["whole_rel_error"],
                              "cylinder_small_dp_rel_error": rows[0]["cylinder_rel_error"]}
    res["seconds"] = time.time() - t0
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "gv_mechanics.json").write_text(json.dumps(jsonable(res), indent=1))
        if plot:
            _plot(out, res, mesh, fields, params)
    return res


def _summary(rows, targets):
    out = {}
    for key, target in targets.items():
        values = np.array([r[key] for r in rows])
        out[key] = {"target": target, "values": values.tolist(),
                    "max_rel_error": float(np.max(np.abs(values / target - 1))),
                    "small_strain_rel_error": float(abs(values[0] / target - 1))}
    return out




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
    fig.tight_layout()
    fig.savefig(out / "fig_s7_gv.png", dpi=120)
    plt.close(fig)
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
        fig.tight_layout()
        fig.savefig(out / "gv_compression.png", dpi=120)
        plt.close(fig)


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
                          f"{np.round(m['values'], 4).tolist()}, max rel err {m['max_rel_error']:.3e}")
    if "compression" in res:
        c = res["compression"]
        print(f"compression: whole GV vs S78 {c['whole_small_dp_rel_error']:+.3f}, "
              f"cylinder middle vs S78 {c['cylinder_small_dp_rel_error']:+.3f}")
    print(f"wrote {args.out}/ in {res['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
