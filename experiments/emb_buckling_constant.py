"""The EMB buckling constant C of S73 for each choice of the Kantor theta0 (issue 19,
part 3a-b).

Pressure-controlled buckling of the Table S3 EMB shell (quasi-static,
:func:`dpdjax.mechanics.emb.buckling`: lowest Hessian eigenvalue crossing zero,
bisected) at R = 3, 4, 5, 6 r_c, and C from dp_c = C x 4 sqrt(kappa E) / R^2 fitted
through the origin, for theta0 from the mesh (the stress-free sphere; levels 3 and 4)
and one constant theta0 for every pair as Mirheo's Kantor term takes it (theta0 = 0
and the mesh's mean fold angle; level 3), with the zero-pressure shape each leaves.
The paper's C = 0.52 +- 0.01 (Fig. S6).

Writes ``out/emb_buckling_constant/emb_buckling_constant.json`` and prints a table.

    .venv/bin/python experiments/emb_buckling_constant.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax.mechanics import emb  # noqa: E402

VARIANTS = [("mesh", 3, None), ("zero", 3, 0.0), ("mean", 3, "mean"), ("mesh", 4, None)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="level 2, R = 3 and 4")
    ap.add_argument("--out", default="out/emb_buckling_constant")
    args = ap.parse_args(argv)
    radii = [3.0, 4.0] if args.quick else [3.0, 4.0, 5.0, 6.0]
    variants = ([(name, 2, theta0) for name, _, theta0 in VARIANTS[:3]] if args.quick
                else VARIANTS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, level, theta0 in variants:
        t0 = time.time()
        res = emb.buckling(level, radii, 9, bisections=6, volume_radii=[],
                           spontaneous_angle=theta0, log=lambda m: print(m, flush=True))
        fit = res["fit"]
        rows.append({"theta0": name, "level": level, "C": fit.get("C"),
                     "C_stderr": fit.get("C_stderr"),
                     "C_bisection_resolution": fit.get("C_bisection_resolution"),
                     "exponent": fit.get("exponent"),
                     "per_radius": [{"R": r["R"], "C_single": r["C_single"],
                                     "zero_pressure": r["zero_pressure"]}
                                    for r in res["radii"]],
                     "seconds": time.time() - t0})
        (out / "emb_buckling_constant.json").write_text(json.dumps(jsonable(rows), indent=1))
        print(rows[-1], flush=True)
    print("| theta0 | level | C | stderr | bisection +- | exponent of R | V/V0 at dp = 0 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        zp = r["per_radius"][1]["zero_pressure"]
        print(f"| {r['theta0']} | {r['level']} | {r['C']:.3f} | {r['C_stderr']:.3f} | "
              f"{r['C_bisection_resolution']:.3f} | {r['exponent']:.2f} | "
              f"{'1 (stress-free)' if zp is None else format(zp['V_over_V0'], '.4f')} |")


if __name__ == "__main__":
    main()
