"""Vibration eigenmodes of the EMB and GV shells (autodiff Hessian, lumped shell mass).

Lowest modes of the free Table S3 shells at their stress-free state
(dpdjax.eigenmodes): frequencies in model units (1/tau) and in Hz for the scaled
shell (the unit set's tau) and the unscaled one (/ sqrt(f_scale)); the six rigid-body
modes at zero; for the GV, each mode classified as circumferential (cross-section
deforms, azimuthal harmonic n >= 2) or axial (n = 0, 1 or mostly u_z): the SI (S1,
after S32) states circumferential bending is softer, since E_t < E_l.

Usage: ``python experiments/eigenmodes.py [--quick] [--out out/eigenmodes]``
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

from dpdjax import eigenmodes as em, units  # noqa: E402
from dpdjax.membrane import MembraneModel, MembraneParams  # noqa: E402
from dpdjax.mesh import gas_vesicle, icosphere  # noqa: E402


def emb(level: int, k: int) -> tuple:
    t = units.emb_parameters()
    params = MembraneParams(area_modulus=t["area_modulus"].model,
                            shear_modulus=t["shear_modulus"].model, bending=t["bending"].model)
    mesh = icosphere(t["radius"].model, level)
    modes = em.eigenmodes(mesh, params, shell_density=t["shell_density"].model,
                          thickness=t["thickness"].model, k=k, units=units.EMB_UNITS)
    return mesh, modes


def gv(edge: float, k: int, isotropic: bool = False) -> tuple:
    t = units.gv_parameters()
    params = MembraneParams(
        area_modulus=t["area_modulus"].model, shear_modulus=t["shear_modulus"].model,
        longitudinal_shear=t["longitudinal_shear"].model,
        anisotropic_stiffness=t["anisotropic_stiffness"].model, bending=t["bending"].model)
    mesh = gas_vesicle(t["diameter"].model, t["height"].model, t["cone_height"].model,
                       edge_length=edge)
    modes = em.eigenmodes(mesh, params, MembraneModel(elasticity="orthotropic"),
                          shell_density=t["shell_density"].model,
                          thickness=t["thickness"].model, k=k, units=units.GV_UNITS)
    return mesh, modes


def _describe(modes, n_show):
    return [{"index": i, "omega2": float(modes.omega2[i]),
             "f_model_per_tau": float(modes.frequency_model[i]),
             "f_Hz_scaled": float(modes.frequency_si[i]),
             "f_Hz_physical": float(modes.frequency_physical[i])} for i in range(n_show)]


def run(quick: bool = False, out_dir="out/eigenmodes", plot: bool = True) -> dict:
    t0 = time.time()
    k = 16 if quick else 30
    res = {"quick": quick}
    mesh_e, modes_e = emb(2 if quick else 4, k)
    res["emb"] = {"vertices": mesh_e.n_vertices, "method": modes_e.method,
                  "rigid_ratio": modes_e.rigid_ratio,
                  "rigid_outside_span": em.rigid_overlap(mesh_e, modes_e),
                  "shell_mass": float(modes_e.mass.sum()), "modes": _describe(modes_e, k)}
    mesh_g, modes_g = gv(0.8 if quick else 0.4, k)
    cylinder = np.zeros(mesh_g.n_vertices, dtype=bool)
    cylinder[mesh_g.groups["cylinder"]] = True
    kinds = em.classify_cylinder_modes(mesh_g, modes_g.shapes, cylinder)
    elastic = list(range(6, k))
    circ = [i for i in elastic if kinds[i]["kind"] == "circumferential"]
    axial = [i for i in elastic if kinds[i]["kind"] == "axial"]
    res["gv"] = {"vertices": mesh_g.n_vertices, "method": modes_g.method,
                 "rigid_ratio": modes_g.rigid_ratio,
                 "rigid_outside_span": em.rigid_overlap(mesh_g, modes_g),
                 "shell_mass": float(modes_g.mass.sum()),
                 "modes": [{**d, **kinds[d["index"]]} for d in _describe(modes_g, k)],
                 "lowest_circumferential": None if not circ else {
                     "index": circ[0], "f_model": float(modes_g.frequency_model[circ[0]]),
                     "n": kinds[circ[0]]["n"]},
                 "lowest_axial": None if not axial else {
                     "index": axial[0], "f_model": float(modes_g.frequency_model[axial[0]]),
                     "n": kinds[axial[0]]["n"]},
                 # no axial mode among the k lowest: all axial ones are stiffer still
                 "circumferential_softer": bool(circ and (not axial or circ[0] < axial[0])),
                 "elastic_modes_computed": len(elastic), "circumferential_count": len(circ)}
    res["tolerance_rigid"] = em.RIGID_TOLERANCE
    res["seconds"] = time.time() - t0
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "eigenmodes.json").write_text(json.dumps(res, indent=1))
        if plot:
            _plot(out, mesh_e, modes_e, mesh_g, modes_g, kinds)
    return res


def _plot(out, mesh_e, modes_e, mesh_g, modes_g, kinds):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(14, 7))
    for row, (mesh, modes, name) in enumerate(((mesh_e, modes_e, "EMB"),
                                               (mesh_g, modes_g, "GV"))):
        size = np.ptp(mesh.vertices, axis=0).max()
        for col, i in enumerate(range(6, 10)):
            ax = fig.add_subplot(2, 4, 4 * row + col + 1, projection="3d")
            u = modes.shapes[i]
            x = mesh.vertices + 0.15 * size * u / np.abs(u).max()
            amp = np.linalg.norm(u, axis=1)
            ax.plot_trisurf(x[:, 0], x[:, 1], x[:, 2], triangles=mesh.triangles,
                            cmap="viridis", linewidth=0, antialiased=False,
                            array=amp[mesh.triangles].mean(axis=1))
            tag = f" ({kinds[i]['kind']}, n={kinds[i]['n']})" if name == "GV" else ""
            ax.set_title(f"{name} mode {i}: {modes.frequency_si[i] / 1e6:.3g} MHz{tag}",
                         fontsize=8)
            ax.set_box_aspect(np.ptp(x, axis=0))
            ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(out / "mode_shapes.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for modes, name, mk in ((modes_e, "EMB", "o"), (modes_g, "GV", "s")):
        ax.semilogy(np.arange(6, len(modes.omega2)), modes.frequency_si[6:], mk, label=name)
    ax.set(xlabel="mode index", ylabel="frequency (scaled shell) [Hz]",
           title="lowest elastic modes")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "frequencies.png", dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="out/eigenmodes")
    args = parser.parse_args(argv)
    res = run(args.quick, args.out)
    for name in ("emb", "gv"):
        r = res[name]
        print(f"{name}: {r['vertices']} vertices ({r['method']}), rigid |w^2| ratio "
              f"{r['rigid_ratio']:.1e}, first elastic f = {r['modes'][6]['f_Hz_scaled']:.4g} Hz "
              f"(scaled), {r['modes'][6]['f_Hz_physical']:.4g} Hz (physical)")
    g = res["gv"]
    print(f"gv: lowest circumferential {g['lowest_circumferential']}, lowest axial "
          f"{g['lowest_axial']}, circumferential softer: {g['circumferential_softer']}")
    print(f"wrote {args.out}/ in {res['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
