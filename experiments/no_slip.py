"""No-slip at a shell-like wall: planar Couette flow of DPD water (issue 5, "no-slip").

SI S4.3 says the water-shell pair parameters are chosen to give "the no-slip boundary
condition between the shell surface and the phases"; `dpdjax.config` takes
``a_ws = 100, gamma_ws = 50`` with the S80 kernel power ``k_ws = 1/4`` for it (water
``k = 1``). This script measures the slip length at those parameters and at other
``gamma_ws`` and ``k_ws`` (``--kernel-power-ws``; ``--kernel-power`` is the water's).
The set-up, the run and its analysis are `dpdjax.couette`; this script runs the
``gamma_ws`` values, pools the viscosity, and writes the JSON and the plot.

Set-up
------
A periodic box holds two flat walls of wall beads on a periodic triangular lattice whose
edge is the mean edge of the EMB mesh (level-4 icosphere of radius 4,
`dpdjax.mesh.icosphere`: 0.302 r_c, 12.7 beads / r_c^2, the vertex density behind the
impermeability barrier of `dpdjax.config`). The walls lie in the planes ``z_A = L_z / 4``
and ``z_B = 3 L_z / 4``; the box holds two channels of width ``H = L_z / 2``, the
**wall-to-wall distance, measured between the planes of the wall-bead centres**. Wall A
moves at ``+U e_x``, wall B at ``-U e_x``, so the flow of one channel mirrors the other's.
Wall beads are DPD beads of their own species with the EMB's water pair parameters
(``a_ws = 100``, ``gamma_ws`` scanned, kernel power ``k_ws`` of S80) and no interaction among
themselves (``a_ss = gamma_ss = 0``, as in `dpdjax.config`). Their mass (1e8) makes them
move ballistically under the modified velocity-Verlet integrator (S81-S84,
`dpdjax.simulate.Simulator`, no engine change); the largest drift of a wall bead's
velocity from ``+-U`` and of its height from its plane are reported. Water (``a_ww = 25``,
``gamma_ww`` by default the EMB run's viscosity-matched 108.2 of `dpdjax.viscosity`,
``--gamma-ww 4.5`` for Groot-Warren's; k_BT = 1, Eqs. 1-3 with S79, S80; at 108.2 the
step must be <= 0.0044, which ``--dt``'s default takes) is placed at number density 3 in the
volume farther than 0.8 r_c from the wall planes, as `dpdjax.system` places it around a
shell.

Schedule: ``--thermalize`` with the water at rest (the random start relaxes); a
``--pilot`` that estimates the wall friction (below) and hence a slip length ``b_0`` from
the kinetic-theory viscosity; the water's mean velocity is then reset to the steady
Couette profile with slip ``b_0`` (thermal fluctuations kept). With a large slip the
channel's shear mode relaxes slowly (rate ~ ``2 nu / (b H)``, ~100 tau at b ~ 50), so
this initial condition, not a long wait, removes most of the start-up transient; the
residue is checked by comparing the two halves of the production.
``--equilibrate``, then ``--production`` sampled every ``--sample-dt``.

Measurements
------------
* ``v_x(z)`` of the water in bins; in the bulk of each channel (farther than
  ``--fit-margin`` from both planes) a line ``v(z) = v_line(z_w) + s (z - z_w)``. The
  **slip length** of a wall face is the distance beyond the wall plane (away from the
  fluid) at which the line reaches the wall's velocity, ``b = n (v_line(z_w) - U_w) /
  s`` with ``n = +1`` for a wall below the fluid, ``-1`` above: ``b = 0`` is no-slip at
  the bead plane, ``b > 0`` slip, ``b < 0`` a fluid that sticks to a plane inside it.
* **Wall friction** (Navier): the fluid's x force on a wall (from ``state.forces``:
  conservative, dissipative and random pair forces) over the area of its two faces and
  the slip velocity at its plane, ``lambda = -F_x / (A sum_faces (U_w - v_line(z_w)))``;
  then ``b_navier = eta / lambda``. This is local (the interfacial layer relaxes in ~1
  tau), so it converges long before the profile when the slip is large.
* **Viscosity**: shear stress ``sigma = |F_x| / (2 A)`` over the bulk shear rate ``|s|``.
  It is a bulk property, so the report's ``viscosity_pooled`` is the error-weighted mean
  over the runs; ``b_navier`` uses it.
* **Temperature** of the water only: ``m <v_y^2 + v_z^2> / 2`` (no mean flow along y, z),
  also per bin, and the x part about the local mean velocity in the bulk bins.
* **Impermeability**: a water bead's channel is ``floor((z_0 + dz - z_A) / H)`` with its
  unwrapped displacement ``dz``; the number of water beads whose channel differs from the
  start (every sample) is the crossing count.
* Uncertainties: each quantity is a function of time averages; its standard error is the
  `dpdjax.observables.block_average` error of its linearised per-sample series (delta
  method). Block averaging underestimates the error of a series whose correlation time
  approaches a block (production / 8): the profile slope at large slip is such a series,
  which is why ``b_navier`` is the number to quote there.

Usage::

    python experiments/no_slip.py           # gamma_ws = 0, 4.5, 20, 50, 200 (~2 h, 2 cores)
    python experiments/no_slip.py --quick   # config gamma_ws, small box, short (test's run)

Writes ``out/no_slip/no_slip.json`` and ``out/no_slip/no_slip.png``.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from dpdjax import couette, viscosity  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402

OUT = Path("out/no_slip")
FULL_GAMMAS = (0.0, 4.5, 20.0, 50.0, 200.0)


def plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = report["runs"]
    lz = report["box"][2]
    width = lz / 2
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in runs:
        p = r["profile"]
        z = np.mod(np.asarray(p["z"]) - lz / 4, lz)
        order = np.argsort(z)
        line, = axes[0].plot(
            z[order], np.asarray(p["v_x"])[order], ".", ms=4,
            label=f"gamma_ws = {r['gamma_ws']:g}: b_profile = {r['b_profile']:.1f} +- "
                  f"{r['b_profile_error']:.1f}, b_navier = {r['b_navier']:.1f} +- "
                  f"{r['b_navier_error']:.1f}")
        for c, ch in enumerate(r["channels"]):
            zz = np.linspace(0, width, 20)
            axes[0].plot(zz + c * width, ch["v_at_lower_plane"] + ch["slope"] * zz, "-",
                         color=line.get_color(), lw=0.8)
        axes[1].plot(z[order], np.asarray(p["density"])[order], "-", color=line.get_color(),
                     label=f"gamma_ws = {r['gamma_ws']:g}")
    u = report["wall_speed"]
    for ax in axes:
        for zw in (0, width, lz):
            ax.axvline(zw, color="k", lw=0.5)
    axes[0].plot([0, width, lz], [u, -u, u], "ks", label="wall velocity")
    axes[0].set(xlabel="z - z_A (r_c)", ylabel="water v_x",
                title=f"Couette flow between EMB-spaced walls, U = {u:g} (lines: bulk fits)")
    axes[0].legend(fontsize=7)
    axes[1].set(xlabel="z - z_A (r_c)", ylabel="water number density",
                title="density (walls at the vertical lines)")
    axes[1].legend(fontsize=7)
    save_figure(fig, path, dpi=120)


def main(argv=None):
    full, quick = couette.CouetteSpec(), couette.QUICK
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="dpdjax.config's gamma_ws only, 5 x 3 r_c walls, short stages")
    ap.add_argument("--gammas", type=float, nargs="+", default=None,
                    help="gamma_ws values (default: 0 4.5 20 50 200; quick: dpdjax.config's)")
    ap.add_argument("--a-ws", type=float, default=full.a_ws,
                    help="water-wall a (dpdjax.config)")
    ap.add_argument("--gamma-ww", type=float, default=None,
                    help="water friction (default: the EMB's viscosity-matched gamma_ww, "
                         "dpdjax.viscosity; 4.5 is Groot-Warren's)")
    ap.add_argument("--kernel-power", type=float, default=full.kernel_power,
                    help="k of S80 between water beads (dpdjax.config)")
    ap.add_argument("--kernel-power-ws", type=float, default=full.kernel_power_ws,
                    help="k of S80 between water and wall beads (dpdjax.config)")
    ap.add_argument("--u", type=float, default=full.u, help="wall speed U (r_c / tau)")
    ap.add_argument("--lx", type=float, default=None,
                    help=f"target box x ({full.lx:g}; quick {quick.lx:g})")
    ap.add_argument("--ly", type=float, default=None,
                    help=f"target box y ({full.ly:g}; quick {quick.ly:g})")
    ap.add_argument("--lz", type=float, default=full.lz, help="box z = 2 H (r_c)")
    ap.add_argument("--dt", type=float, default=None,
                    help=f"time step (default: {full.dt:g}, or less where the water's "
                         "friction needs it: dpdjax.viscosity.stable_dt)")
    for stage in ("thermalize", "pilot", "equilibrate", "production"):
        ap.add_argument(f"--{stage}", type=float, default=None,
                        help=f"tau ({getattr(full, stage):g}; quick "
                             f"{getattr(quick, stage):g})")
    ap.add_argument("--sample-dt", type=float, default=full.sample_dt)
    ap.add_argument("--bin-width", type=float, default=full.bin_width)
    ap.add_argument("--fit-margin", type=float, default=full.fit_margin,
                    help="bins closer than this to a wall plane are left out of the fits")
    ap.add_argument("--initial-slip", type=float, default=None,
                    help="start the equilibration from the Couette profile of this slip "
                         "length (default: the pilot's estimate)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    preset = quick if args.quick else full
    if args.gamma_ww is None:
        args.gamma_ww = round(viscosity.phase_frictions("emb")[0].gamma, 4)
    if args.dt is None:
        args.dt = min(preset.dt, viscosity.stable_dt(args.gamma_ww, args.kernel_power))
    spec = preset.replace(**{
        name: getattr(args, name) for name in
        ("a_ws", "gamma_ww", "kernel_power", "kernel_power_ws", "u", "lx", "ly", "lz", "dt",
         "thermalize", "pilot", "equilibrate", "production", "sample_dt", "bin_width",
         "fit_margin", "initial_slip") if getattr(args, name) is not None})
    gammas = args.gammas or ([couette.GAMMA_WS] if args.quick else list(FULL_GAMMAS))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = []
    for k, g in enumerate(gammas):
        result, setup = couette.run_couette(g, spec, args.seed + 10 * k,
                                            log=functools.partial(print, flush=True))
        runs.append(result)
    eta, eta_err, eta_source = couette.pooled_viscosity(runs, spec.kernel_power,
                                                        spec.gamma_ww)
    couette.navier_slip_lengths(runs, eta, eta_err)
    friction_fit = couette.friction_vs_gamma(runs, eta) if len(runs) > 1 else None
    report = {
        "friction_vs_gamma_ws": friction_fit,
        "quick": args.quick, "box": setup.box.tolist(), "wall_speed": spec.u,
        "wall_to_wall_distance": setup.width,
        "wall_to_wall_definition": "distance between the planes of the wall-bead centres",
        "wall_edge": setup.edge,
        "wall_edge_source": f"mean edge of dpdjax.mesh.icosphere({couette.EMB_RADIUS}, "
                            f"{couette.EMB_LEVEL})",
        "wall_bead_area_density": setup.n_wall / setup.area,
        "wall_mass": couette.WALL_MASS, "a_ww": couette.A_WW, "gamma_ww": spec.gamma_ww,
        "a_ws": spec.a_ws, "kernel_power": spec.kernel_power,
        "kernel_power_ws": spec.kernel_power_ws,
        "water_density_at_placement": couette.WATER_DENSITY, "exclusion": couette.EXCLUSION,
        "dt": spec.dt, "thermalize": spec.thermalize, "pilot": spec.pilot,
        "initial_slip_prescribed": spec.initial_slip,
        "equilibrate": spec.equilibrate, "production": spec.production,
        "sample_dt": spec.sample_dt, "bin_width": spec.bin_width,
        "fit_margin": spec.fit_margin, "seed": args.seed,
        "viscosity_pooled": eta, "viscosity_pooled_error": eta_err,
        "viscosity_pooled_source": eta_source,
        "viscosity_kinetic_theory": couette.kinetic_theory_viscosity(spec.gamma_ww,
                                                                     k=spec.kernel_power),
        "runs": runs, "wall_s": time.perf_counter() - t0,
    }
    (out / "no_slip.json").write_text(json.dumps(report, indent=1))
    plot(report, out / "no_slip.png")
    print(f"viscosity (pooled) {eta:.3f} +- {eta_err:.3f}; wrote {out / 'no_slip.json'} "
          f"and no_slip.png in {report['wall_s']:.0f} s")
    return report


if __name__ == "__main__":
    main()
