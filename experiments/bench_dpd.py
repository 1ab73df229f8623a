"""Benchmark of the DPD engine (issue 4, item 8): particle-steps per second.

Pure DPD water, rho = 3, a = 25, gamma = 4.5, k_BT = 1, r_c = 1, at dt = 0.01 and at the
paper's dt = 1e-4 (Table S2), float32 and float64; N = 24,000 (and 3,000; 192,000 with
--large). Each throughput is the median over --repeats timed runs of --steps steps on an
equilibrated box. The time is split into neighbor-list work (measured cost of one jax-md
rebuild x the number of rebuilds the run did) and force evaluation (measured cost of one
DPD force evaluation x steps); the rest is integrator, list checks and host overhead.

With --lammps (default on) the same box runs in LAMMPS (pair_style dpd, 2 OpenMP
threads, neighbor skin 0.3, velocity-Verlet) in the same benchmark run, and the ratio
jax / LAMMPS is printed. --tune measures the jax-md neighbor-list settings (skin,
capacity multiplier, rebuild rule, format) at N = 24,000.

Usage: python experiments/bench_dpd.py [--quick] [--large] [--tune] [--no-lammps]
Writes out/bench_dpd.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from dpdjax.dpd import dpd_forces, water_parameters  # noqa: E402
from dpdjax.dpd import neighbors as nbmod  # noqa: E402
from dpdjax.dpd.run import DPDSimulation, random_fluid  # noqa: E402

DENSITY = 3.0
OUT = Path("out")


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def equilibrated(n, dtype, settings, seed=0, steps=200):
    """An equilibrated water box of n beads (dt = 0.01 warm-up) and its simulation."""
    params = water_parameters()
    side = (n / DENSITY) ** (1 / 3)
    box = np.full(3, side)
    sim = DPDSimulation(params, box, dt=0.01, chunk_steps=steps, neighbor_settings=settings)
    x, v = random_fluid(jax.random.key(seed), n, box, params, dtype=dtype)
    state, nbrs = sim.init(x, v, seed=seed)
    state, nbrs, _ = sim.run(state, nbrs, steps)
    return params, box, state


def measure(n, dtype, dt, steps, repeats, settings=nbmod.NeighborSettings(), noise="gaussian",
            warm=None):
    """Throughput and time split of one configuration."""
    params, box, state = warm or equilibrated(n, dtype, settings)
    sim = DPDSimulation(params, box, dt=dt, chunk_steps=steps, neighbor_settings=settings,
                        noise=noise)
    nbrs = sim.allocate(state.positions)
    s, nb, _ = sim.run(state, nbrs, steps)          # compile + warm
    jax.block_until_ready(s.positions)
    rebuilds0 = sim.stats.rebuilds
    realloc0 = sim.stats.reallocations
    t_run = _median_time(lambda: sim.run(state, nbrs, steps)[0].positions, repeats)
    rebuilds = (sim.stats.rebuilds - rebuilds0) / repeats
    pp = params.astype(dtype)
    force = jax.jit(lambda x, v, idx: dpd_forces(x, v, None, idx, pp, box, 1, 3,
                                                 jnp.asarray(dt, dtype), noise))
    jax.block_until_ready(force(state.positions, state.velocities, nbrs.idx))
    t_force = _median_time(lambda: force(state.positions, state.velocities, nbrs.idx),
                           max(repeats, 5))
    update = jax.jit(nbmod.update)
    moved = jnp.mod(state.positions + settings.skin, jnp.asarray(box, dtype))  # forces a rebuild
    jax.block_until_ready(update(nbrs, moved).idx)
    t_rebuild = _median_time(lambda: update(nbrs, moved).idx, 3)
    return {
        "n": n, "dtype": jnp.dtype(dtype).name, "dt": dt, "steps": steps,
        "skin": settings.skin, "capacity_multiplier": settings.capacity_multiplier,
        "noise": noise,
        "seconds": t_run, "particle_steps_per_s": n * steps / t_run,
        "rebuilds": rebuilds, "reallocations": sim.stats.reallocations - realloc0,
        "rebuild_s": t_rebuild, "force_s": t_force,
        "neighbor_fraction": rebuilds * t_rebuild / t_run,
        "force_fraction": steps * t_force / t_run,
        "list_slots": int(nbrs.idx.shape[1]), "cell_capacity": nbrs.cell_list_capacity,
    }


LAMMPS_SCRIPT = """
units lj
atom_style atomic
comm_modify vel yes
region box block 0 {side} 0 {side} 0 {side}
create_box 1 box
create_atoms 1 random {n} 4928 box
mass 1 1.0
pair_style dpd 1.0 1.0 34387
pair_coeff 1 1 25.0 4.5 1.0
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
velocity all create 1.0 87287 loop geom
timestep {dt}
fix 1 all nve
thermo 0
"""

_LAMMPS_CHILD = r"""
import ctypes, glob, json, os, sys, time
lib = os.path.join(sys.prefix, "lib")
for name in ("libmpi.so.12", "libmpi.so"):
    p = os.path.join(lib, name)
    if os.path.exists(p):
        ctypes.CDLL(p, mode=ctypes.RTLD_GLOBAL)
        break
from lammps import lammps
cfg = json.loads(sys.argv[1])
lmp = lammps(cmdargs=["-screen", "none", "-log", "none", "-sf", "omp", "-pk", "omp",
                      str(cfg["threads"])])
lmp.commands_string(cfg["script"].replace("timestep " + str(cfg["dt"]), "timestep 0.01"))
lmp.command("run 200")
lmp.command("timestep " + str(cfg["dt"]))
times = []
for _ in range(cfg["repeats"]):
    t0 = time.perf_counter()
    lmp.command("run %d" % cfg["steps"])
    times.append(time.perf_counter() - t0)
times.sort()
print(json.dumps({"seconds": times[len(times) // 2]}))
"""


def lammps(n, dt, steps, repeats, threads=2):
    """LAMMPS pair_style dpd on the same box; None if LAMMPS cannot run here."""
    side = (n / DENSITY) ** (1 / 3)
    cfg = {"script": LAMMPS_SCRIPT.format(side=side, n=n, dt=dt), "dt": dt, "steps": steps,
           "repeats": repeats, "threads": threads}
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    try:
        out = subprocess.run([sys.executable, "-c", _LAMMPS_CHILD, json.dumps(cfg)],
                             capture_output=True, text=True, env=env, timeout=1800)
        seconds = json.loads(out.stdout.strip().splitlines()[-1])["seconds"]
    except Exception as exc:  # noqa: BLE001 - report and go on without LAMMPS
        print(f"LAMMPS not measured: {exc!r}", file=sys.stderr)
        return None
    return {"n": n, "dt": dt, "steps": steps, "threads": threads, "seconds": seconds,
            "particle_steps_per_s": n * steps / seconds}


def _row(r, lmp=None):
    ratio = f"{r['particle_steps_per_s'] / lmp['particle_steps_per_s']:.2f}" if lmp else "-"
    lps = f"{lmp['particle_steps_per_s']:.3g}" if lmp else "-"
    return (f"| {r['n']:>7} | {r['dtype']:>7} | {r['dt']:<6g} | {r['particle_steps_per_s']:9.3g} "
            f"| {r['rebuilds'] / r['steps']:.3f} | {1e3 * r['rebuild_s']:7.1f} | "
            f"{1e3 * r['force_s']:6.1f} | {100 * r['neighbor_fraction']:4.0f}% | "
            f"{100 * r['force_fraction']:4.0f}% | {lps} | {ratio} |")


HEADER = ("| N | dtype | dt | particle-steps/s | rebuilds/step | rebuild ms | force ms | "
          "nbr share | force share | LAMMPS p-steps/s | jax/LAMMPS |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 3,000 and 24,000 float32 only")
    ap.add_argument("--large", action="store_true", help="add N = 192,000")
    ap.add_argument("--tune", action="store_true", help="neighbor-list tuning table")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    print(f"jax {jax.__version__}, {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    steps = {0.01: 100, 1e-4: 200}
    configs = []
    sizes = [3_000, 24_000] + ([192_000] if args.large else [])
    dtypes = [jnp.float32] if args.quick else [jnp.float32, jnp.float64]
    for n in sizes:
        for dtype in dtypes:
            for dt in (0.01, 1e-4):
                if n != 24_000 and dt != 0.01 and args.quick:
                    continue
                configs.append((n, dtype, dt))
    results, lammps_results = [], {}
    warm = {}
    for n, dtype, dt in configs:
        key = (n, jnp.dtype(dtype).name)
        if key not in warm:
            warm[key] = equilibrated(n, dtype, nbmod.NeighborSettings())
        s = steps[dt] if n < 192_000 else steps[dt] // 5
        r = measure(n, dtype, dt, s, args.repeats, warm=warm[key])
        if not args.no_lammps and (n, dt) not in lammps_results:
            lammps_results[(n, dt)] = lammps(n, dt, s, args.repeats)
        results.append(r)
        print(_row(r, lammps_results.get((n, dt))), flush=True)
    print("\n" + HEADER)
    for r in results:
        print(_row(r, lammps_results.get((r["n"], r["dt"]))))
    report = {"load_average": os.getloadavg(), "results": results,
              "lammps": [v for v in lammps_results.values() if v]}
    if args.tune:
        report["tuning"] = tune(args.repeats)
    (OUT / "bench_dpd.json").write_text(json.dumps(report, indent=1))


def tune(repeats, n=24_000):
    """Neighbor-list settings at N = 24,000, float32, dt = 0.01."""
    print("\nTuning at N = 24,000, float32, dt = 0.01 (50 steps)")
    print("| setting | particle-steps/s | rebuilds/step | rebuild ms | force ms | slots |")
    print("|---|---|---|---|---|---|")
    rows = []
    variants = [("skin 0.3, x1.25, ordered_sparse (default)", nbmod.NeighborSettings(),
                 "gaussian")]
    variants += [("no skin, rebuild every step", nbmod.NeighborSettings(skin=0.0), "gaussian")]
    variants += [(f"skin {s}", nbmod.NeighborSettings(skin=s), "gaussian")
                 for s in (0.15, 0.5, 0.8)]
    variants += [(f"capacity x{c}", nbmod.NeighborSettings(capacity_multiplier=c), "gaussian")
                 for c in (1.1, 1.5)]
    variants += [("dense jax-md search", nbmod.NeighborSettings(format="dense"), "gaussian")]
    variants += [("uniform noise", nbmod.NeighborSettings(), "uniform")]
    warm = equilibrated(n, jnp.float32, nbmod.NeighborSettings())
    for name, settings, noise in variants:
        r = measure(n, jnp.float32, 0.01, 50, repeats, settings, noise, warm=warm)
        r["setting"] = name
        rows.append(r)
        print(f"| {name} | {r['particle_steps_per_s']:.3g} | {r['rebuilds'] / 50:.3f} | "
              f"{1e3 * r['rebuild_s']:.0f} | {1e3 * r['force_s']:.1f} | {r['list_slots']} |",
              flush=True)
    rows.append(_format_costs(n, repeats))
    return rows


def _format_costs(n, repeats):
    """One rebuild in each jax-md format (and without the canonical sort), float32."""
    from jax_md import partition, space

    params, box, state = equilibrated(n, jnp.float32, nbmod.NeighborSettings())
    displacement, _ = space.periodic(box)
    moved = jnp.mod(state.positions + 0.3, jnp.asarray(box, jnp.float32))
    out = {"setting": "formats (rebuild ms)"}
    for fmt in ("Dense", "Sparse", "OrderedSparse"):
        fns = partition.neighbor_list(displacement, box, 1.0, dr_threshold=0.3,
                                      format=getattr(partition.NeighborListFormat, fmt))
        nb = fns.allocate(state.positions)
        upd = jax.jit(lambda nb, x: nb.update(x))
        jax.block_until_ready(upd(nb, moved).idx)
        out[fmt] = 1e3 * _median_time(lambda: upd(nb, moved).idx, repeats)
    idx = nbmod.allocate(nbmod.neighbor_list_fns(box, 1.0, nbmod.NeighborSettings()),
                         state.positions).idx
    sort = jax.jit(nbmod.canonical_order)
    jax.block_until_ready(sort(idx))
    out["canonical_sort"] = 1e3 * _median_time(lambda: sort(idx), repeats)
    print("rebuild ms by format: " + ", ".join(f"{k} {v:.0f}" for k, v in out.items()
                                                if k != "setting"))
    return out


if __name__ == "__main__":
    main()
