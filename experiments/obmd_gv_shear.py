"""Fig. S10: a gas vesicle in shear flow through an open box (S4.5, Table S2; issue 18).

Two `dpdjax run`s of the same water (the GV unit set's viscosity-matched a_ww = 25 water,
`dpdjax.viscosity.phase_frictions("gv")`) in an open box with Table S2 buffers (x_B =
7.5, alpha_B = 0.6, tau_B = 10 dt) and the shear stress P_yx = eta gamma_dot of S4.5 on
them (+e_y right, -e_y left), gamma_dot = ``--shear-rate`` (Fig. S10: ~0.035 / tau):

1. pure water;
2. the same box with the Table S3 GV (axis along z, the vorticity direction of this
   flow; ``--edge`` sets the mesh) at its centre, gas inside, multiple time stepping
   (dt = ``--dt``, ``--substeps``; the shell's inner step dt / n).

Measured: v_y(x) of the water in the region of interest of each run (Fig. S10: "the GV
does not significantly disrupt the shear flow"), the shear rate of each against the
imposed one; for the GV from its unwrapped vertex frames, the orientation of its long
axis (the gyration tensor's principal axis: polar angle from z, azimuth in x-y), its
spin about z (the mean angular velocity of the vertices about the centre, against the
fluid's gamma_dot / 2 for a body spinning with the vorticity), its centre's drift, and
its deformation (length along the axis and the two cross-section widths, relative to
the start); the leak counts.

The Table S2 box (50 x 25 x 25) at the GV's dt (a 100 tau run is 1e5 outer steps of
~1e5 beads) is far beyond a 2-core CPU; the default here is a 30 x 12 x 18 box, 120 tau
(1.2e5 steps: ~15 min for the water, ~1 h for the GV on 2 cores; momentum crosses the
open region in (L / pi)^2 / nu = 25 tau) with v_y(x) averaged after 60 tau, and
``--quick`` a smoke run of the pipeline (quick GV mesh, 20 x 7 x 17, 1,000 steps: the
flow has not developed and nothing is converged). Writes ``out/obmd_gv_shear/``
(HDF5 of each run, JSON, PNG).
"""

from __future__ import annotations

import argparse
import json
import pathlib

import h5py
import numpy as np

from dpdjax.plotting import save_figure
from obmd_water import ROOT, read, roi_bins, run_text

OUT = ROOT / "out" / "obmd_gv_shear"
GV_SHELL = """[shell]
diameter = 4.0
height = 14.3
cone_height = 2.1
edge_length = {edge}
"""


def water_viscosity() -> tuple[float, float]:
    """``(gamma_ww, eta)`` of the GV unit set's water (`dpdjax.viscosity`)."""
    from dpdjax import viscosity

    water = viscosity.phase_frictions("gv")[0]
    return float(water.gamma), float(water.eta_model)


def config(h5: pathlib.Path, args, with_gv: bool, gamma: float, p_yx: float) -> str:
    box = ", ".join(f"{float(b)}" for b in args.box)
    lines = [f'[system]\nshell = "{"gv" if with_gv else "none"}"\nbox = [{box}]\n'
             f"seed = {args.seed}\n"]
    if with_gv:
        lines.append(GV_SHELL.format(edge=args.edge))
    lines.append(f"[dpd.dissipative]\nwater_water = {gamma}\n")
    substeps = args.substeps if with_gv else 1
    lines.append(f"[run]\nsteps = {args.steps}\ndt = {args.dt}\nsubsteps = {substeps}\n"
                 f'dtype = "float32"\nsample_every = {args.sample_every}\n'
                 f"frame_every = {args.frame_every}\ncheckpoint_every = {args.steps}\n"
                 f"leak_every = {args.frame_every}\n")
    lines.append(f'[boundary]\ntype = "obmd"\nbuffer = {args.buffer}\np_yx = {p_yx}\n')
    lines.append(f'[output]\npath = "{h5}"\nplot = false\n')
    return "\n".join(lines)


def flow_profile(data: dict, skip: float) -> dict:
    obs, cfg = data["obs"], data["config"]
    keep = obs["time"] > skip
    x, roi = roi_bins(cfg)
    v = obs["profile_velocity_y"][keep].mean(0)
    slope, intercept = np.polyfit(x[roi], v[roi], 1)
    return {"x": x.tolist(), "v_y": v.tolist(), "roi": roi.tolist(),
            "shear_rate": float(slope), "intercept": float(intercept),
            "samples": int(keep.sum())}


def shape_series(h5: pathlib.Path) -> dict:
    """Orientation, spin, centre and size of the GV per frame (unwrapped vertices)."""
    with h5py.File(h5, "r") as f:
        t = f["frames/time"][()]
        shell = f["frames/shell_positions"][()].astype(float)      # [F, n_v, 3]
        leaks = {k: f["leaks"][k][()].tolist() for k in f["leaks"]} if "leaks" in f else {}
    centre = shell.mean(1)
    rel = shell - centre[:, None]
    gyration = np.einsum("fia,fib->fab", rel, rel) / shell.shape[1]
    _, vectors = np.linalg.eigh(gyration)
    axis = vectors[..., -1]                                         # largest: long axis
    axis *= np.sign(axis[:, 2:3] + 1e-300)                          # +z hemisphere
    polar = np.degrees(np.arccos(np.clip(axis[:, 2], -1, 1)))
    azimuth = np.degrees(np.arctan2(axis[:, 1], axis[:, 0]))
    extent = np.einsum("fia,fab->fib", rel, vectors)                # principal frame
    size = extent.max(1) - extent.min(1)                            # [F, 3]: w1, w2, L
    # spin about z: the vertex angle about the centre, unwrapped, averaged
    angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=0).mean(1)
    spin = np.polyfit(t, angle, 1)[0] if len(t) > 2 else float("nan")
    return {"time": t.tolist(), "polar_deg": polar.tolist(), "azimuth_deg": azimuth.tolist(),
            "centre": centre.tolist(), "length": size[:, 2].tolist(),
            "width_1": size[:, 0].tolist(), "width_2": size[:, 1].tolist(),
            "spin_z": float(spin),
            "length_change": float(size[-1, 2] / size[0, 2] - 1),
            "width_change": float(size[-1, :2].mean() / size[0, :2].mean() - 1),
            "centre_drift": (centre[-1] - centre[0]).tolist(), "leaks": leaks}


def plot(result: dict, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    ax = axes[0]
    for name, colour in (("water", "C0"), ("gv", "C3")):
        prof = result[name]["flow"]
        x, v, roi = (np.asarray(prof[k]) for k in ("x", "v_y", "roi"))
        ax.plot(x, v, "o", ms=3, color=colour,
                label=f"{'pure water' if name == 'water' else 'with the GV'}: "
                      f"$\\dot\\gamma$ = {prof['shear_rate']:.4f}")
        ax.plot(x[roi], prof["shear_rate"] * x[roi] + prof["intercept"], "-", color=colour,
                lw=0.8)
    ax.set_xlabel(r"$x$ ($r_c$)")
    ax.set_ylabel(r"$v_y$ ($r_c/\tau$)")
    ax.set_title(f"imposed $\\dot\\gamma$ = {result['shear_rate_target']:g} "
                 f"($P_{{yx}}$ = {result['p_yx']:.4g})", fontsize=9)
    ax.legend(fontsize=7)
    s = result["gv"]["shape"]
    t = np.asarray(s["time"])
    axes[1].plot(t, s["polar_deg"], label="polar angle of the axis from z")
    axes[1].plot(t, s["azimuth_deg"], label="azimuth in x-y")
    axes[1].set_xlabel(r"time ($\tau$)")
    axes[1].set_ylabel("degrees")
    axes[1].legend(fontsize=7)
    for key in ("length", "width_1", "width_2"):
        values = np.asarray(s[key])
        axes[2].plot(t, values / values[0] - 1, label=key)
    axes[2].set_xlabel(r"time ($\tau$)")
    axes[2].set_ylabel("relative change")
    axes[2].legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--box", type=float, nargs=3, default=[30.0, 12.0, 18.0])
    p.add_argument("--buffer", type=float, default=7.5)
    p.add_argument("--edge", type=float, default=0.4, help="GV mesh edge length (r_c)")
    p.add_argument("--shear-rate", type=float, default=0.035)
    p.add_argument("--steps", type=int, default=120000)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--substeps", type=int, default=10)
    p.add_argument("--sample-every", type=int, default=100)
    p.add_argument("--frame-every", type=int, default=2000)
    p.add_argument("--skip", type=float, default=60.0, help="tau left out of v_y(x)")
    p.add_argument("--seed", type=int, default=3)
    args = p.parse_args(argv)
    if args.quick:
        args.box, args.edge, args.buffer = [20.0, 7.0, 17.0], 0.8, 5.0
        args.steps, args.frame_every, args.sample_every, args.skip = 1000, 100, 20, 0.0
    gamma, eta = water_viscosity()
    p_yx = eta * args.shear_rate
    result = {"settings": {k: v for k, v in vars(args).items()}, "gamma_ww": gamma,
              "eta_water": eta, "p_yx": p_yx, "shear_rate_target": args.shear_rate}
    for name, with_gv in (("water", False), ("gv", True)):
        h5 = run_text(name, lambda h5: config(h5, args, with_gv, gamma, p_yx), args.steps,
                      OUT)
        result[name] = {"flow": flow_profile(read(h5), args.skip)}
        if with_gv:
            result[name]["shape"] = shape_series(h5)
    (OUT / "obmd_gv_shear.json").write_text(json.dumps(result, indent=1))
    plot(result, OUT / "obmd_gv_shear.png")
    brief = {k: result[k]["flow"]["shear_rate"] for k in ("water", "gv")}
    shape = result["gv"]["shape"]
    print(json.dumps({"shear_rate": brief, "target": args.shear_rate,
                      "spin_z": shape["spin_z"], "vorticity_half": args.shear_rate / 2,
                      "length_change": shape["length_change"],
                      "width_change": shape["width_change"],
                      "polar_deg_last": shape["polar_deg"][-1],
                      "leaks": shape["leaks"]}, indent=1))


if __name__ == "__main__":
    main()
