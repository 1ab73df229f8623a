"""Speed of multiple time stepping against the single step (issue 14, item 4).

The Table S3 EMB box (``configs/emb.toml``: level-4 shell, 2,562 vertices, gas inside,
25^3 box of water, ~48,500 beads, float64), built and relaxed once; then, in one process
and interleaved round by round (so that a change of machine load hits every setting
alike), chunks of each ``dt:n`` setting: the single step at the Table S2 dt = 1e-4 and the
impulse scheme at larger outer steps. Prints a table of physical time per wall second
(tau/s, median over rounds, after a compile chunk) and the speed-up over the single step,
with the load average. Writes ``--out`` (JSON).

Usage::

    python experiments/bench_multiple_time_step.py
    python experiments/bench_multiple_time_step.py --settings 1e-4:1 2e-3:20 --rounds 5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax.config import load_config  # noqa: E402
from dpdjax.runner import Job  # noqa: E402
from dpdjax.system import build_system  # noqa: E402

ROOT = pathlib.Path(__file__).parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "emb.toml"))
    parser.add_argument("--settings", nargs="+",
                        default=["1e-4:1", "2e-3:20", "2e-3:20:0.3", "5e-3:50:0.3"],
                        help="outer dt : substeps [: neighbor-list skin]")
    parser.add_argument("--chunk-time", type=float, default=0.01,
                        help="physical time per timed chunk (tau)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--dtype", default=None, choices=["float32", "float64"])
    parser.add_argument("--out", default="out/bench_multiple_time_step.json")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    if args.dtype:
        config = config.replace_run(dtype=args.dtype)
    system, x, v = build_system(config)
    x = Job(system).relax_fluid(x)
    jobs = {}
    for text in args.settings:
        dt, n, skin = (text.split(":") + ["", ""])[:3]
        dt, n = float(dt), int(n or 1)
        steps = max(1, int(round(args.chunk_time / dt)))
        sys_at = system
        if skin:           # the list's skin: the rebuild rate depends on the outer step
            from dpdjax.config import parse_config

            text_cfg = system.config.source.replace(
                f"\nskin = {system.config.dpd.skin:g}", f"\nskin = {float(skin):g}")
            sys_at = dataclasses.replace(system, config=parse_config(text_cfg))
            assert sys_at.config.dpd.skin == float(skin), text
        cfg = sys_at.config.replace_run(dt=dt, substeps=n, chunk_steps=steps,
                                        sample_every=steps, equilibrate_steps=0,
                                        frame_every=steps, checkpoint_every=steps,
                                        leak_every=steps)
        job = Job(dataclasses.replace(sys_at, config=cfg))
        state = job.start(x, v)
        state, _ = job.driver.run(job.params, state, steps)          # compile
        jobs[text] = [job, state, steps, dt, n, []]
    loads = []
    for _ in range(args.rounds):
        loads.append(os.getloadavg()[0])
        for entry in jobs.values():
            job, state, steps, dt, n, times = entry
            t0 = time.perf_counter()
            state, _ = job.driver.run(job.params, state, steps)
            times.append(time.perf_counter() - t0)
            entry[1] = state
    base = None
    rows = []
    print(f"{'setting':>14} {'h':>9} {'tau/s':>9} {'speed-up':>9} {'ms/outer step':>14} "
          f"{'rebuilds/step':>14}")
    for text, (job, state, steps, dt, n, times) in jobs.items():
        rate = steps * dt / float(np.median(times))
        base = rate if base is None else base
        rows.append({"setting": text, "dt": dt, "substeps": n, "tau_per_s": rate,
                     "speedup": rate / base, "ms_per_step": 1e3 * np.median(times) / steps,
                     "times": times, "rebuilds": job.driver.stats.rebuilds,
                     "steps": job.driver.stats.steps})
        print(f"{text:>14} {dt / n:9.2e} {rate:9.4f} {rate / base:9.2f} "
              f"{1e3 * np.median(times) / steps:14.1f} "
              f"{job.driver.stats.rebuilds / max(1, job.driver.stats.steps):14.2f}")
    loads.append(os.getloadavg()[0])
    print(f"load average during the rounds: {', '.join(f'{a:.1f}' for a in loads)}")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"config": args.config, "n_beads": int(system.n_beads),
                               "dtype": str(system.dtype), "load_average": loads,
                               "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
