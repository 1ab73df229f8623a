"""Ensemble throughput: replica-steps per second vs replicas and devices (issue 13).

An ensemble is R runs batched by ``jax.vmap`` over the pure chunk of `dpdjax.simulate`
(one neighbor-list capacity, `dpdjax.driver.Driver` with ``replicas=R``), its replica
axis sharded over the devices given (``jax.sharding.NamedSharding`` on a one-axis
mesh). For each device count d (1, 2, 4, ... up to the devices present) and replica
count R (a multiple of d) the script times whole chunks after a warm-up chunk (the
compilation) and prints a table of replica-steps/s, particle-steps/s and the speed-up
over one replica on one device, with the load average.

System: the coupled quick box (``configs/emb_level3.toml``: level-3 EMB, 4,984 beads, dt =
1e-4) or, with ``--water N``, N water beads at rho = 3 (dt = 0.01).

Run::

    python experiments/bench_replicas.py                  # default devices (a GPU if any)
    python experiments/bench_replicas.py --water 3000 --replicas 1 2 4
    XLA_FLAGS=--xla_force_host_platform_device_count=4 \\
        python experiments/bench_replicas.py --water 3000  # 4 CPU "devices"

On a CPU the forced host devices share the same cores, so their d > 1 rows show the
sharding works, not a speed-up; on a multi-GPU host they are the scaling. Writes
``out/bench_replicas.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _water(n: int):
    import jax
    import numpy as np

    from dpdjax.dpd import random_fluid, water_parameters
    from dpdjax.simulate import Params, Simulator

    box = (n / 3.0) ** (1.0 / 3.0)
    dpd = water_parameters()
    x, v = random_fluid(jax.random.PRNGKey(0), n, np.full(3, box), dpd)
    sim = Simulator(dpd, box)
    return sim, Params(dpd=dpd, dt=0.01), np.asarray(x), np.asarray(v)


def _quick():
    import numpy as np

    from dpdjax.config import load_config
    from dpdjax.runner import build, Job
    from dpdjax.system import build_system

    config = load_config(ROOT / "configs" / "emb_level3.toml")
    system, x, v = build_system(config)
    x = Job(system).relax_fluid(x)
    sim, params = build(system, sample=None)
    return sim, params, np.asarray(x, system.dtype), np.asarray(v, system.dtype)


def measure(sim, params, x, v, replicas: int, devices, chunk: int, repeats: int) -> dict:
    import jax
    import numpy as np

    from dpdjax.driver import Driver, broadcast

    driver = Driver(sim, chunk, replicas=replicas, devices=devices)
    batched = broadcast(params, replicas)
    state = driver.init(batched, np.stack([x] * replicas), np.stack([v] * replicas),
                        seed=np.arange(replicas))
    state, _ = driver.run(batched, state, chunk)                 # compile + warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, _ = driver.run(batched, state, chunk)
        jax.block_until_ready(state.positions)
        times.append(time.perf_counter() - t0)
    t = statistics.median(times)
    return {"replicas": replicas, "devices": len(devices), "chunk_steps": chunk,
            "seconds_per_chunk": t, "replica_steps_per_second": replicas * chunk / t,
            "particle_steps_per_second": replicas * chunk * x.shape[0] / t,
            "reallocations": driver.stats.reallocations}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--water", type=int, default=None, metavar="N",
                   help="N water beads instead of the quick EMB box")
    p.add_argument("--replicas", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--chunk", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(ROOT / "out" / "bench_replicas.json"))
    args = p.parse_args(argv)
    import jax

    devices = jax.devices()
    counts = [d for d in (1, 2, 4, 8, 16) if d <= len(devices)]
    sim, params, x, v = _water(args.water) if args.water else _quick()
    load = os.getloadavg()[0]
    print(f"{x.shape[0]} beads on {devices[0].platform} ({len(devices)} devices), "
          f"load average {load:.2f}")
    rows = []
    for d in counts:
        for r in args.replicas:
            if r % d:
                continue
            row = measure(sim, params, x, v, r, devices[:d], args.chunk, args.repeats)
            rows.append(row)
            print(f"devices {d:2d}  replicas {r:3d}  {row['replica_steps_per_second']:9.1f} "
                  f"replica-steps/s  {row['particle_steps_per_second']:9.3g} particle-steps/s",
                  flush=True)
    base = rows[0]["replica_steps_per_second"]
    print("\n| devices | replicas | replica-steps/s | particle-steps/s | vs 1 replica |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['devices']} | {row['replicas']} | {row['replica_steps_per_second']:.1f} "
              f"| {row['particle_steps_per_second']:.3g} | "
              f"{row['replica_steps_per_second'] / base:.2f} |")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"platform": devices[0].platform, "n_beads": int(x.shape[0]),
                               "load_average_start": load,
                               "load_average_end": os.getloadavg()[0], "rows": rows},
                              indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
