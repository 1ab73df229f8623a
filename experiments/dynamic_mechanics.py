"""Issue 6: EMB compression and GV stretching run dynamically in DPD water (S3.2, S3.3).

The quasi-static experiments (``emb_mechanics.py``, ``gv_mechanics.py``) load a bare
shell. Here the same loads act through the coupled simulator (`dpdjax.runner.Job`:
shell + gas inside + DPD water outside, modified velocity-Verlet S81-S84), and the
time-averaged response is compared with the quasi-static solver on the same mesh and
with the analytic line.

* **EMB compression** (S71, S4.4). The water pressure is raised by stepping ``a_ww``
  through ``EMB_LEVELS`` (each change a linear ramp, then a hold); at each level the
  volume V and the pressure difference felt by the shell, dp = p_out - p_in (the wall
  pressures: the water's and the gas's pair forces on the vertices, projected on the
  vertex normals, `dpdjax.shell_observables.wall_pressures`), are averaged over the
  hold after a settling time. The slope of dV/V_0 vs dp (V_0 the stress-free mesh
  volume; straight-line fit with errors in both, from block averages) is compared with
  S71, dV/V = -3 R dp / (4 K_a) with R_eff = 3 V_0 / A_0 (see ``emb_mechanics.py``), and
  with `dpdjax.quasistatic` solved at each measured dp. Two shells:
  ``configs/dynamic_emb.toml`` (Table S3: S71 gives dV/V ~ 5e-4 over the whole range, a
  few times the breathing amplitude) and ``configs/dynamic_emb_soft.toml`` (K_a and mu /
  30, dV/V ~ 2e-2, where the comparison is sharp).
* **GV stretching** (S74, S75). ``configs/dynamic_gv.toml`` (Table S3 GV, coarse mesh):
  tweezers forces +-F along the axis on the cap groups (equal shares), F taken through
  0 and ``GV_STRAINS`` x (2 pi R_0 E_l) in one run by smooth ramps
  (`dpdjax.protocols.ScheduledLoad`; a step would ring in the axial mode and heat the
  fluid), each level held and averaged. The axial and hoop strains of the middle half of the cylinder (frames every
  chunk, the estimator of ``gv_mechanics.py`` in the GV's own principal-axis frame),
  taken as changes from the F = 0 level, give per force the secant E_l = sigma /
  d eps_zz (S74, sigma = F / (2 pi R_0)) and nu_lt = -d eps_phiphi / d eps_zz (S75),
  compared with the quasi-static solution for the same forces on the same mesh and with
  the input E_l (S28-S31, `dpdjax.elastic`); the cap-to-cap strain likewise.

What the fluctuating shells show (full run, numbers in the JSON and the README): at
zero load the mean shape lies below the stress-free one (EMB: dV/V = -5e-4 for the
Table S3 shell, -1e-3 for the softened one; GV: eps_zz = -2e-3, eps_phiphi = -5e-3),
while the membrane's own normal force on the instantaneous shapes (``p_membrane``, per
EMB level) balances the measured wall pressure: thermal undulations store area and
length that the mean shape gives up. The EMB slope is unaffected (S71 to its error);
the GV's secant E_l is ~10 % below the quasi-static one and rises with the force, as
undulations are pulled out (entropic elasticity, absent from the athermal solver;
``--parts gv_cold`` repeats it at k_BT = 0.25). The fluid is not equilibrated in the
short windows (its own relaxation takes ~1 tau; a_ww ramps heat it to k_BT = 1.1-1.3);
dp and V are measured together, so the EMB pairs stay consistent, and each level's
temperatures are in the JSON.

Integrator: the configs run the multiple-time-step scheme (`dpdjax.simulate`, issue 14:
EMB 2e-3 x 20, softened EMB 2e-3 x 4, GV 1e-3 x 10); the plans are physical times, so
``--integrator PART=DT:N`` runs a part at another step (``emb=1e-4:1`` is the Table S2
single step) with the same schedule, and ``--measure-factor F`` makes every averaging
window F times longer.

The runs and their analysis are `dpdjax.dynamic` (`emb_compression`, `gv_stretching`);
the EMB stages are chained by `dpdjax.runner.run_stages` (checkpoint, then `Job.restore`
under the next stage's config). This script picks the cases, runs them, writes the JSON
and plots.

Usage::

    python experiments/dynamic_mechanics.py            # all three, ~10 min on 2 loaded cores
    python experiments/dynamic_mechanics.py --quick    # GV, one force (the test's run)
    python experiments/dynamic_mechanics.py --parts gv # re-runs one part, keeps the others

Writes ``OUT/dynamic_mechanics.json`` and ``OUT/dynamic_mechanics.png`` (default OUT:
``out/dynamic_mechanics``; ``--quick``: ``out/dynamic_mechanics/quick``).
"""


from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax import dynamic  # noqa: E402
from dpdjax.config import load_config  # noqa: E402
from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / "configs"
CASES = {"emb": "dynamic_emb.toml", "emb_soft": "dynamic_emb_soft.toml",
         "gv": "dynamic_gv.toml", "gv_quick": "dynamic_gv_quick.toml",
         "gv_cold": "dynamic_gv_cold.toml"}
PARTS = ("emb", "emb_soft", "gv", "gv_cold")


def run_case(case: str, work: pathlib.Path, log=print, integrator=None,
             measure_factor: int = 1, strains=dynamic.GV_STRAINS) -> dict:
    """One case of `CASES` at its plan (`dpdjax.dynamic.PLANS`), windows
    ``measure_factor`` times longer; ``integrator``: ``"dt:n"`` instead of the config's
    step (`dpdjax.dynamic.with_integrator`)."""
    path = CONFIGS / CASES[case]
    base = dynamic.with_integrator(load_config(path), integrator)
    plan = dynamic.PLANS[case]
    plan = dataclasses.replace(plan, measure=plan.measure * measure_factor)
    if case.startswith("gv"):
        out = dynamic.gv_stretching(base, plan, strains=strains, log=log)
    else:
        out = dynamic.emb_compression(base, plan, work, log=log)
    return {"config": str(path), **out}


# ------------------------------------------------------------------ output
def _plot(path: pathlib.Path, res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 8.5))
    for col, (case, title) in enumerate((("emb", "EMB, Table S3 shell"),
                                         ("emb_soft", "EMB, K_a and mu / 30"))):
        a, b = ax[0, col], ax[1, col]
        if case not in res:
            a.axis("off")
            b.axis("off")
            continue
        r = res[case]
        lv = r["levels"]
        dp = np.array([x["dp"] for x in lv])
        a.errorbar(dp, [x["dV_over_V"] for x in lv], xerr=[x["dp_stderr"] for x in lv],
                   yerr=[x["dV_over_V_stderr"] for x in lv], fmt="o", capsize=3,
                   label="DPD (block errors)")
        line = np.linspace(0.0, dp.max() * 1.05, 20)
        a.plot(line, r["S71_slope"] * line, "k--", lw=1, label=r"S71, $R_{eff}=3V_0/A_0$")
        a.plot(dp, r["quasi_static"]["dV_over_V"], "s", mfc="none", label="quasi-static")
        f = r["fit"]
        a.plot(line, f["slope"] * line + f["intercept"], "C0-", lw=0.8,
               label=f"fit: slope {f['slope'] / r['S71_slope']:.2f} x S71")
        for x in lv:
            a.annotate(f"{x['a_ww']:g}", (x["dp"], x["dV_over_V"]), fontsize=7,
                       textcoords="offset points", xytext=(4, 4))
        a.set(xlabel=r"$\Delta p = p_{out} - p_{in}$ (wall) [$k_BT/r_c^3$]",
              ylabel=r"$\Delta V/V_0$", title=f"{title}: compression (labels: a_ww)")
        a.legend(fontsize=7)
        s = r["series"]
        t = np.array(s["step"]) * r["dt"]
        b.plot(t, np.array(s["volume"]) / r["V0"] - 1.0, lw=0.5, label=r"$\Delta V/V_0$")
        for w in r["windows"]:
            b.axvspan(w[0] * r["dt"], w[1] * r["dt"], color="0.9")
        b.set(xlabel=r"$t$ [$\tau$]", ylabel=r"$\Delta V/V_0$",
              title="volume vs time (grey: averaging windows)")
        b2 = b.twinx()
        b2.plot(t, s["a_ww"], "C3", lw=1)
        b2.set_ylabel(r"$a_{ww}$", color="C3")
    a, b = ax[0, 2], ax[1, 2]
    if "gv" in res:
        r = res["gv"]
        lv = r["levels"][1:]
        qrows = r["quasi_static"]["rows"]
        sigma = np.array([0.0] + [x["sigma_zz"] for x in lv])
        for key, qkey, fmt, name in (
                ("eps_zz", "eps_zz", "o", r"$\varepsilon_{zz}$ mid cylinder"),
                ("pole_strain", "pole", "^", "cap-to-cap")):
            a.errorbar(sigma, [0.0] + [x[f"d_{key}"] for x in lv],
                       yerr=[0.0] + [x[f"d_{key}_stderr"] for x in lv], fmt=fmt, capsize=3,
                       label=f"DPD {name}")
            a.plot(sigma, [0.0] + [q[qkey] for q in qrows], fmt, mfc="none", color="k",
                   label=f"quasi-static {name}")
        line = np.linspace(0, sigma.max() * 1.05, 10)
        a.plot(line, line / r["input"]["E_l"], "k--", lw=1, label=r"S74, input $E_l$")
        a.set(xlabel=r"$\sigma_{zz} = F/(2\pi R_0)$ [$k_BT/r_c^2$]",
              ylabel=r"strain change from $F = 0$",
              title=f"GV: E_l = {r['E_l']:.4g} +- {r['E_l_stderr']:.2g} at 1 %, "
                    f"{r['E_l_rel_error_vs_quasi_static']:+.1%} vs quasi-static")
        a.legend(fontsize=7)
        s = r["series"]
        b.plot(np.array(s["step"]) * r["dt"], s["pole_strain"], lw=0.5, label="cap-to-cap")
        fr = r["frames"]
        b.plot(np.array(fr["step"]) * r["dt"], fr["eps_zz"], ".", ms=2,
               label=r"$\varepsilon_{zz}$ mid cylinder")
        for w in r["windows"]:
            b.axvspan(w[0] * r["dt"], w[1] * r["dt"], color="0.9")
        b.set(xlabel=r"$t$ [$\tau$]", ylabel="strain",
              title="GV strain vs time (grey: averaging windows)")
        b.legend(fontsize=7)
    else:
        a.axis("off")
        b.axis("off")
    save_figure(fig, path, dpi=110)


def run(parts=("emb", "emb_soft", "gv"), quick: bool = False, out_dir=None,
        plot: bool = True, log=print, integrators=None, measure_factor: int = 1) -> dict:
    out = pathlib.Path(out_dir or ("out/dynamic_mechanics/quick" if quick
                                   else "out/dynamic_mechanics"))
    out.mkdir(parents=True, exist_ok=True)
    integrators = integrators or {}
    t0 = time.perf_counter()
    res = {"quick": quick, "device": str(jax.devices()[0])}
    if quick:
        log("gv (quick)")
        res["gv"] = run_case("gv_quick", out, log, integrators.get("gv"), measure_factor,
                             strains=dynamic.GV_STRAINS[-1:])
    else:
        for part in parts:
            log(part)
            res[part] = run_case(part, out, log, integrators.get(part), measure_factor)
    res["wall_s"] = time.perf_counter() - t0
    path = out / "dynamic_mechanics.json"
    if not quick and path.exists():
        # a run of some parts keeps the other parts of an earlier full run
        earlier = json.loads(path.read_text())
        if not earlier.get("quick"):
            for part in PARTS:
                if part not in res and part in earlier:
                    res[part] = earlier[part]
    res["parts_this_run"] = ["gv"] if quick else list(parts)
    path.write_text(json.dumps(jsonable(res), indent=1))
    if plot:
        _plot(out / "dynamic_mechanics.png", res)
    log(f"wrote {path} in {res['wall_s']:.0f} s")
    return res


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="GV only, coarse mesh, one force level (< 90 s)")
    parser.add_argument("--parts", default="emb,emb_soft,gv")
    parser.add_argument("--out", default=None, help="output folder (default "
                        "out/dynamic_mechanics, --quick: out/dynamic_mechanics/quick)")
    parser.add_argument("--integrator", action="append", default=[],
                        metavar="PART=DT:N", help="outer step and substeps of a part "
                        "instead of its config's (e.g. emb=2e-3:20), times kept")
    parser.add_argument("--measure-factor", type=int, default=1,
                        help="averaging windows this many times longer (error bars / "
                        "sqrt of it)")
    args = parser.parse_args(argv)
    integrators = dict(item.split("=", 1) for item in args.integrator)
    parts = tuple(p for p in args.parts.split(",") if p)
    unknown = set(parts) - set(PARTS)
    if unknown:
        parser.error(f"--parts: unknown {sorted(unknown)}; allowed: {', '.join(PARTS)}")
    return run(parts, args.quick, args.out, integrators=integrators,
               measure_factor=args.measure_factor)


if __name__ == "__main__":
    main()
    sys.exit(0)
