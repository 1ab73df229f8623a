"""Benchmark of the DPD engine (issues 4 and 12): particle-steps per second vs LAMMPS.

Pure DPD water, rho = 3, a = 25, gamma = 4.5, k_BT = 1, r_c = 1, at dt = 0.01 and at the
paper's dt = 1e-4 (Table S2), float32 and float64; N = 3,000, 24,000 and 192,000. Each
throughput is the median over --repeats timed runs of --steps steps on an equilibrated
box, with the engine's defaults (the "cells" neighbor builder, skin 0.3, MurmurHash3
Gaussian pair noise). The time is split into neighbor-list work (the measured cost of
one rebuild x the number of rebuilds the run did), force evaluation (the measured cost
of one DPD force evaluation x steps) and the rest (integrator, list checks, host).

With LAMMPS installed (``pip install '.[bench]'``) the same box runs in LAMMPS
(``pair_style dpd``, 2 OpenMP threads, neighbor skin 0.3, velocity-Verlet) in the same
benchmark run, and the ratio dpdjax / LAMMPS is printed.

--variants: at N = 24,000, float32, the builders (cells, jax-md) and the noise kinds
(hash and Threefry, Gaussian and uniform) and skins, one at a time from the defaults.
--emb: the Table S3 EMB coupled box (configs/emb.toml: level-4 shell, gas, water, 48,446
beads) in float32 and float64, steps/s of the compiled coupled step.
--gpu: the GPU section, for one prepared command on a GPU machine: N from 24,000 to
1,536,000 (float32, dt = 0.01 and 1e-4), particle-steps/s per N; no LAMMPS.

Usage: python experiments/bench_dpd.py [--quick] [--variants] [--emb] [--gpu]
       [--no-lammps] [--repeats R]
Writes out/bench_dpd.json.
"""

from __future__ import annotations

import argparse
import dataclasses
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

from dpdjax.dpd import dpd_forces, random_fluid, water_parameters  # noqa: E402
from dpdjax.dpd import neighbors as nbmod  # noqa: E402
from dpdjax.driver import Driver  # noqa: E402
from dpdjax.simulate import Params, Simulator  # noqa: E402

DENSITY = 3.0
OUT = Path("out")
STEPS = {0.01: 100, 1e-4: 200}


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def equilibrated(n, dtype, seed=0, steps=200):
    """An equilibrated water box of n beads (dt = 0.01 warm-up): (params, box, state)."""
    params = water_parameters()
    side = (n / DENSITY) ** (1 / 3)
    box = np.full(3, side)
    driver = Driver(Simulator(params, box), chunk_steps=steps)
    run_params = Params(dpd=params, dt=jnp.asarray(0.01, dtype))
    x, v = random_fluid(jax.random.key(seed), n, box, params, dtype=dtype)
    state = driver.init(run_params, x, v, seed=seed)
    state, _ = driver.run(run_params, state, steps)
    return params, box, state


def measure(warm, dt, steps, repeats, settings=nbmod.NeighborSettings(), noise="gaussian"):
    """Throughput and time split of one configuration on an equilibrated box."""
    params, box, state = warm
    n = state.positions.shape[0]
    dtype = state.positions.dtype
    driver = Driver(Simulator(params, box, neighbor_settings=settings, noise=noise),
                    chunk_steps=steps)
    run_params = Params(dpd=params, dt=jnp.asarray(dt, dtype))
    state = dataclasses.replace(state, pairs=driver.allocate(state.positions))
    pairs = state.pairs
    s, _ = driver.run(run_params, state, steps)          # compile + warm
    jax.block_until_ready(s.positions)
    stats = driver.stats
    rebuilds0, realloc0 = stats.rebuilds, stats.reallocations
    t_run = _median_time(lambda: driver.run(run_params, state, steps)[0].positions, repeats)
    rebuilds = (stats.rebuilds - rebuilds0) / repeats
    pp = params.astype(dtype)
    force = jax.jit(lambda x, v, idx: dpd_forces(x, v, None, idx, pp, box, 1, 3,
                                                 jnp.asarray(dt, dtype), noise))
    jax.block_until_ready(force(state.positions, state.velocities, pairs.idx))
    t_force = _median_time(lambda: force(state.positions, state.velocities, pairs.idx),
                           max(repeats, 5))
    update = jax.jit(nbmod.update)
    moved = jnp.mod(state.positions + settings.skin, jnp.asarray(box, dtype))  # rebuilds
    jax.block_until_ready(update(pairs, moved).idx)
    t_rebuild = _median_time(lambda: update(pairs, moved).idx, 3)
    return {
        "n": n, "dtype": jnp.dtype(dtype).name, "dt": dt, "steps": steps,
        "builder": settings.builder, "skin": settings.skin, "noise": noise,
        "seconds": t_run, "particle_steps_per_s": n * steps / t_run,
        "rebuilds": rebuilds, "reallocations": stats.reallocations - realloc0,
        "rebuild_s": t_rebuild, "force_s": t_force,
        "neighbor_fraction": rebuilds * t_rebuild / t_run,
        "force_fraction": steps * t_force / t_run,
        "list_slots": int(pairs.idx.shape[1]), "cell_capacity": pairs.cell_list_capacity,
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


HEADER = ("| N | dtype | dt | dpdjax p-steps/s | rebuilds/step | rebuild ms | force ms | "
          "nbr share | force share | rest | LAMMPS p-steps/s | dpdjax/LAMMPS |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def _row(r, lmp=None):
    ratio = f"{r['particle_steps_per_s'] / lmp['particle_steps_per_s']:.2f}" if lmp else "-"
    lps = f"{lmp['particle_steps_per_s']:.3g}" if lmp else "-"
    rest = 1.0 - r["neighbor_fraction"] - r["force_fraction"]
    return (f"| {r['n']:,} | {r['dtype']} | {r['dt']:g} | {r['particle_steps_per_s']:.3g} "
            f"| {r['rebuilds'] / r['steps']:.3f} | {1e3 * r['rebuild_s']:.1f} | "
            f"{1e3 * r['force_s']:.1f} | {100 * r['neighbor_fraction']:.0f}% | "
            f"{100 * r['force_fraction']:.0f}% | {100 * rest:.0f}% | {lps} | {ratio} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 3,000 and 24,000, float32")
    ap.add_argument("--variants", action="store_true", help="builders, noise kinds, skins")
    ap.add_argument("--emb", action="store_true", help="Table S3 EMB coupled box")
    ap.add_argument("--gpu", action="store_true", help="GPU section (N to 1.5 M)")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    print(f"jax {jax.__version__}, devices {jax.devices()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()}", flush=True)
    report = {"load_average_start": os.getloadavg()}
    if args.gpu:
        report["gpu"] = gpu_section(args.repeats)
    else:
        report.update(water_section(args))
        if args.variants:
            report["variants"] = variants(args.repeats)
        if args.emb:
            report["emb"] = emb_box(args.repeats)
    report["load_average_end"] = os.getloadavg()
    print(f"load average at the end {os.getloadavg()}")
    (OUT / "bench_dpd.json").write_text(json.dumps(report, indent=1))


def water_section(args):
    sizes = [3_000, 24_000] + ([] if args.quick else [192_000])
    dtypes = [jnp.float32] if args.quick else [jnp.float32, jnp.float64]
    results, lammps_results = [], {}
    print("\n" + HEADER)
    for n in sizes:
        for dtype in dtypes:
            warm = equilibrated(n, dtype)
            for dt in (0.01, 1e-4):
                steps = STEPS[dt] if n < 192_000 else STEPS[dt] // 4
                r = measure(warm, dt, steps, args.repeats)
                if not args.no_lammps and (n, dt) not in lammps_results:
                    lammps_results[(n, dt)] = lammps(n, dt, steps, args.repeats)
                results.append(r)
                print(_row(r, lammps_results.get((n, dt))), flush=True)
    return {"results": results, "lammps": [v for v in lammps_results.values() if v]}


def variants(repeats, n=24_000):
    """One setting at a time from the defaults, N = 24,000, float32."""
    print(f"\nVariants at N = {n:,}, float32 (one change at a time from the defaults)")
    print("| variant | dt | p-steps/s | rebuilds/step | rebuild ms | force ms | slots |")
    print("|---|---|---|---|---|---|---|")
    warm = equilibrated(n, jnp.float32)
    default = nbmod.NeighborSettings()
    rows = []
    cases = [("defaults (cells, skin 0.3, hash Gaussian)", default, "gaussian"),
             ("jax-md builder", dataclasses.replace(default, builder="jax-md"), "gaussian"),
             ("Threefry Gaussian noise", default, "threefry-gaussian"),
             ("hash uniform noise", default, "uniform")]
    cases += [(f"skin {s}", dataclasses.replace(default, skin=s), "gaussian")
              for s in (0.1, 0.2, 0.4)]
    cases += [("pair slack 1.25 (jax-md's)",
               dataclasses.replace(default, pair_capacity_multiplier=1.25), "gaussian")]
    for name, settings, noise in cases:
        for dt in (0.01, 1e-4):
            r = measure(warm, dt, STEPS[dt] // 2, repeats, settings, noise)
            r["variant"] = name
            rows.append(r)
            print(f"| {name} | {dt:g} | {r['particle_steps_per_s']:.3g} | "
                  f"{r['rebuilds'] / r['steps']:.3f} | {1e3 * r['rebuild_s']:.1f} | "
                  f"{1e3 * r['force_s']:.1f} | {r['list_slots']:,} |", flush=True)
    return rows


def emb_box(repeats, chunk=100):
    """The Table S3 EMB box of configs/emb.toml (48,446 beads), steps/s of the coupled
    step in float32 and float64 (gas count fixed at the calibrated 481; the fluid is
    relaxed as in a real run)."""
    from dpdjax.config import load_config
    from dpdjax.runner import Job
    from dpdjax.system import build_system

    print("\nTable S3 EMB coupled box (configs/emb.toml), dt = 1e-4")
    print("| dtype | beads | steps/s | particle-steps/s | rebuilds/step | rebuild ms | "
          "rebuild share | slots |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for dtype in ("float32", "float64"):
        config = load_config("configs/emb.toml").replace_run(dtype=dtype,
                                                             chunk_steps=chunk)
        system, x, v = build_system(config, gas_count=481)
        job = Job(system)
        state = job.start(x, v)
        state, _ = job.driver.run(job.params, state, chunk)     # compile
        r0 = job.driver.stats.rebuilds
        t = _median_time(lambda: job.driver.run(job.params, state, chunk)[0].positions,
                         repeats)
        rebuilds = (job.driver.stats.rebuilds - r0) / repeats / chunk
        # one rebuild of the coupled list: its share of a step is the most that any
        # gas-specific rebuild scheme (per-species skin, separate gas list) could save
        update = jax.jit(nbmod.update)
        moved = jnp.mod(state.positions + job.sim.settings.skin,
                        jnp.asarray(job.sim.box, state.positions.dtype))
        pairs = state.pairs
        jax.block_until_ready(update(pairs, moved).idx)
        t_rebuild = _median_time(lambda: update(pairs, moved).idx, max(repeats, 5))
        n = system.n_beads
        row = {"dtype": dtype, "beads": n, "steps_per_s": chunk / t,
               "particle_steps_per_s": n * chunk / t, "rebuilds_per_step": rebuilds,
               "rebuild_s": t_rebuild, "rebuild_share": rebuilds * t_rebuild * chunk / t,
               "slots": int(pairs.idx.shape[1])}
        rows.append(row)
        print(f"| {dtype} | {n:,} | {row['steps_per_s']:.1f} | "
              f"{row['particle_steps_per_s']:.3g} | {rebuilds:.3f} | "
              f"{1e3 * t_rebuild:.1f} | {100 * row['rebuild_share']:.0f}% | "
              f"{row['slots']:,} |", flush=True)
    return rows


def gpu_section(repeats):
    """Particle-steps/s from N = 24,000 to 1,536,000 (float32), for a GPU machine."""
    print("\n| N | dt | particle-steps/s | rebuilds/step | rebuild ms | force ms |")
    print("|---|---|---|---|---|---|")
    rows = []
    for n in (24_000, 96_000, 384_000, 1_536_000):
        warm = equilibrated(n, jnp.float32)
        for dt in (0.01, 1e-4):
            r = measure(warm, dt, STEPS[dt], repeats)
            rows.append(r)
            print(f"| {n:,} | {dt:g} | {r['particle_steps_per_s']:.3g} | "
                  f"{r['rebuilds'] / r['steps']:.3f} | {1e3 * r['rebuild_s']:.1f} | "
                  f"{1e3 * r['force_s']:.2f} |", flush=True)
    return rows


if __name__ == "__main__":
    main()
