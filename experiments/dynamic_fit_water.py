"""K_a of a softened EMB recovered from its volume response in DPD water (issue 13).

The fit of ``configs/fit_dynamic.toml`` (`dpdjax.fit_cases.DynamicShellCase`): a
softened shell (level-2 icosphere, radius 2 r_c, K_a = 400) with gas inside and water
outside, a_ww ramped 25 -> 45 (S4.4); the observable is the shell volume averaged over
0.5-1.3 tau and an ensemble of seeds; the target is the same observable at K_a = 400
measured with other seeds (an independent "experiment" with its own thermal noise); the
fit starts 30 % off (K_a = 280) and uses the fluctuation-formula gradient of the time
average (L-BFGS-B in log K_a, `dpdjax.fit.minimize`).

The fit is repeated for ``--sets`` independent pairs of (model seeds, target seeds):
the spread of the recovered K_a over the sets is the method's statistical error at
this ensemble size; the mean's deviation from 400 is its bias.

Run::

    python experiments/dynamic_fit_water.py              # 3 sets x 4 + 4 seeds, ~15 min
    python experiments/dynamic_fit_water.py --quick      # 2 sets x 2 + 2 seeds, 1,000 steps

Writes ``out/dynamic_fit_water/result.json`` and ``fit.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRUTH = 400.0
START = 280.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sets", type=int, default=3, help="independent seed sets")
    p.add_argument("--seeds", type=int, default=4, help="model (and target) seeds per set")
    p.add_argument("--quick", action="store_true",
                   help="2 sets of 2 + 2 seeds, 1,000 steps averaged from 0.3 tau")
    p.add_argument("--max-iterations", type=int, default=5)
    p.add_argument("--out", default=str(ROOT / "out" / "dynamic_fit_water"))
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from dpdjax import fit, fit_cases
    from dpdjax.config import parse_config

    text = (ROOT / "configs" / "fit_dynamic_system.toml").read_text()
    average_from = 0.5
    if args.quick:
        args.sets, args.seeds = 2, 2
        text = text.replace("steps = 2600", "steps = 1000")
        average_from = 0.3
    config = parse_config(text, base=ROOT / "configs")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    case = None
    for k in range(args.sets):
        seeds = tuple(range(2 * k * args.seeds, (2 * k + 1) * args.seeds))
        targets = tuple(range((2 * k + 1) * args.seeds, (2 * k + 2) * args.seeds))
        if case is None:
            case = fit_cases.DynamicShellCase(config, seeds=seeds, target_seeds=targets,
                                              average_from=average_from)
        case.seeds, case.target_seeds = seeds, targets   # same start, same compiled runs
        case.set_target({"area_modulus": TRUTH})
        start_loss, _ = case.value_and_grad({"area_modulus": START})
        result = fit.minimize(case.value_and_grad, {"area_modulus": START},
                              log_space=["area_modulus"],
                              max_iterations=args.max_iterations, progress=None)
        at_fit = case.measure(result.params)
        row = {"seeds": seeds, "target_seeds": targets,
               "target_volume": case.target, "target_error":
               case.target_measurement["volume_error"],
               "start_loss": start_loss, "fitted": result.params["area_modulus"],
               "loss": result.loss, "evaluations": result.evaluations,
               "volume_at_fit": at_fit["volume"], "volume_error_at_fit": at_fit["volume_error"],
               "derivative_at_fit": at_fit["derivative"]["area_modulus"],
               "elapsed_s": time.perf_counter() - t0}
        rows.append(row)
        print(f"set {k}: model seeds {seeds}, target seeds {targets}: K_a {START:g} -> "
              f"{row['fitted']:.1f} (truth {TRUTH:g}) in {result.evaluations} evaluations; "
              f"<V>_target = {row['target_volume']:.3f} +- {row['target_error']:.3f}, "
              f"[{row['elapsed_s']:.0f} s]", flush=True)
    fitted = np.array([r["fitted"] for r in rows])
    # the statistical error of the fitted K_a from the volume errors: dK = dV / (dV/dK)
    slope = np.mean([r["derivative_at_fit"] for r in rows])
    propagated = [np.hypot(r["target_error"], r["volume_error_at_fit"]) / slope for r in rows]
    summary = {"truth": TRUTH, "start": START, "sets": rows,
               "fitted_mean": float(fitted.mean()),
               "fitted_spread": float(fitted.std(ddof=1)) if len(fitted) > 1 else None,
               "propagated_error_per_set": [float(e) for e in propagated],
               "load_average": os.getloadavg()[0],
               "wall_time_s": time.perf_counter() - t0, "quick": args.quick}
    (out / "result.json").write_text(json.dumps(summary, indent=1, default=float))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.errorbar(np.arange(len(rows)), fitted, yerr=propagated, fmt="o", label="fitted")
    ax.axhline(TRUTH, color="k", lw=0.8, label="truth")
    ax.axhline(START, color="C3", ls="--", lw=0.8, label="start")
    ax.set_xlabel("seed set")
    ax.set_ylabel(r"$K_a$ ($k_BT/r_c^2$)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fit.png", dpi=120)
    spread = summary["fitted_spread"]
    print(f"K_a recovered: {fitted.mean():.1f}"
          + (f" +- {spread:.1f} (spread over {len(rows)} sets)" if spread else "")
          + f"; truth {TRUTH:g}; wrote {out}/result.json, fit.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
