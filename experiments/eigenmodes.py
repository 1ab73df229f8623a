"""Vibration eigenmodes of the EMB and GV shells (autodiff Hessian, lumped shell mass).

Lowest modes of the free Table S3 shells at their stress-free state
(dpdjax.eigenmodes.shell_modes): frequencies in model units (1/tau) and in Hz for the
scaled shell (the unit set's tau) and the unscaled one (/ sqrt(f_scale)); the six rigid-body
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

from dpdjax import eigenmodes as em  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402


def run(quick: bool = False, out_dir="out/eigenmodes", plot: bool = True) -> dict:
    t0 = time.time()
    res, data = em.shell_modes(2 if quick else 4, 0.8 if quick else 0.4, 16 if quick else 30)
    res = {"quick": quick, **res, "seconds": time.time() - t0}
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "eigenmodes.json").write_text(json.dumps(res, indent=1))
        if plot:
            _plot(out, *data["emb"], *data["gv"], data["gv_kinds"])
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
    save_figure(fig, out / "mode_shapes.png", dpi=110)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for modes, name, mk in ((modes_e, "EMB", "o"), (modes_g, "GV", "s")):
        ax.semilogy(np.arange(6, len(modes.omega2)), modes.frequency_si[6:], mk, label=name)
    ax.set(xlabel="mode index", ylabel="frequency (scaled shell) [Hz]",
           title="lowest elastic modes")
    ax.legend()
    save_figure(fig, out / "frequencies.png", dpi=120)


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
