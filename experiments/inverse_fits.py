"""All inverse-fitting cases (configs/fit_*.toml) in one go, with a summary table.

Each case is ``dpdjax fit CONFIG`` (``dpdjax.commands.fit.run_fit``), writing
``out/fit_<case>/{result.json,best.json,fit.png}``; this script prints start, target,
result, iterations and wall time per case, as a markdown table.

    python experiments/inverse_fits.py [--cases sheet gv nonlinear dynamic]
"""

from __future__ import annotations

import argparse
import json

from dpdjax.commands.fit import run_fit

CONFIGS = {"sheet": "configs/fit_sheet.toml", "gv": "configs/fit_gv.toml",
           "nonlinear": "configs/fit_nonlinear.toml", "dynamic": "configs/fit_dynamic.toml"}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    args = parser.parse_args(argv)
    rows = []
    for name in args.cases:
        summary = run_fit(CONFIGS[name], quiet=True, force=True)
        rows.append((name, summary))
        print(f"{name}: {json.dumps(summary['fitted'])} ({summary['message']})", flush=True)
    print("\n| case | parameter | start | fitted | reference | fitted/reference - 1 "
          "| iterations | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, s in rows:
        reference = s.get("continuum_moduli_of_targets") or s["targets"]
        for key, value in s["fitted"].items():
            ref = reference.get(key) if isinstance(reference, dict) else None
            rel = f"{value / ref - 1:+.2e}" if ref else "-"
            print(f"| {name} | {key} | {s['start'][key]:.6g} | {value:.6g} | "
                  f"{ref if ref is None else f'{ref:.6g}'} | {rel} | {s['iterations']} "
                  f"| {s['wall_time_s']:.1f} |")


if __name__ == "__main__":
    main()
