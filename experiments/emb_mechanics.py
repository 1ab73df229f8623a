"""SI S3.2, Fig. S6: stretching, compression and buckling of an encapsulated microbubble.

The measurements are :mod:`dpdjax.mechanics.emb` (whose docstring says what each one
does and compares with: S64, S65, S71, S72, S73) on the Table S3 EMB shell; this
script picks their sizes (``--quick``: level-2 spheres, fewer steps), writes the JSON
and draws Fig. S6 and the stretching and compression plots.

* Stretching: two polar caps pulled apart, the equatorial diameter against S65.
* Compression: dV/V vs dp against S71 (isotropic, R_eff = 3 V_0 / A_0) and the
  orthotropic sphere against the membrane result and S72 as printed.
* Buckling: the eigenvalue critical pressure for several radii and the S73 fit
  (C, exponent of R); the post-buckled branch by volume control (Fig. S6a).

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
from dpdjax.mechanics import emb  # noqa: E402
from dpdjax.mechanics.shells import classical_buckling_pressure, emb_params  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402


def run(quick: bool = False, out_dir="out/emb", plot: bool = True, parts=("stretch",
        "compress", "buckle"), buckling_level: int | None = None,
        buckling_radii=None, volume_control: bool = True) -> dict:
    t0 = time.time()
    res = {"params": emb_params()._asdict(), "quick": quick}
    if "stretch" in parts:
        res["stretching"] = emb.stretching(2 if quick else 4, [0.002, 0.01] if quick
                                           else [0.001, 0.0025, 0.005, 0.0075])
    if "compress" in parts:
        res["compression"] = emb.compression(2 if quick else 4, [0.1, 1.0] if quick
                                             else [0.05, 0.2, 0.5, 1.0])
    if "buckle" in parts:
        level = buckling_level or (2 if quick else 3)
        radii = buckling_radii or ([3.0, 4.0] if quick else [3.0, 4.0, 5.0, 6.0])
        res["buckling"] = emb.buckling(
            level, radii, 5 if quick else 9, bisections=3 if quick else 5,
            volume_steps=emb.VOLUME_STEPS_QUICK if quick else emb.VOLUME_STEPS,
            volume_radii=[] if not volume_control else [4.0] if quick else None,
            log=lambda message: print(message, flush=True))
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
    save_figure(fig, out / "emb_stretch_compress.png", dpi=120)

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
        save_figure(fig, out / "fig_s6_buckling.png", dpi=120)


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
