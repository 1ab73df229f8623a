"""Benchmark: the OBMD step (`dpdjax.obmd`) against the periodic step at the same number
of active beads (issue 18: at most 1.3x).

DPD water (a = 25, gamma = 4.5, k = 1, rho = 3, dt = 0.01, float32, the cells builder):
an open region L x S x S with Table S2 buffers (x_B = 7.5, alpha_B = 0.6; the buffers
hold ~0.6 of the bulk density, so a periodic box of the same active bead count is
shorter), 10 % spare slots, mass control every step (LAMMPS's nfreq = 1) or every 10.
Each case: two warm-up chunks of 100 steps (compilation, the start's transient), then
``--chunks`` timed chunks; the table gives the median ms per step and the ratio to the
periodic box. Prints the load average: only a quiet run's ratio counts.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import obmd, simulate
from dpdjax.dpd import species as sp

RHO = 3.0
DT = 0.01


def open_case(length, side, control_every, buffer=7.5, seed=0):
    dpd = sp.water_parameters()
    n_bulk = int(RHO * length * side * side)
    x, v = sp.random_fluid(jax.random.key(seed), n_bulk, np.array([length, side, side]),
                           dpd, dtype=jnp.float32)
    x, v = np.array(x), np.array(v)
    rng = np.random.default_rng(seed)
    in_buffer = (x[:, 0] < buffer) | (x[:, 0] >= length - buffer)
    keep = ~in_buffer | (rng.uniform(size=n_bulk) < 0.6)
    x, v = x[keep], v[keep]
    spare = int(0.1 * len(x))
    boundary = obmd.OpenBoundary(
        length=length, buffer=buffer, gap=2.0, species=0, control_every=control_every,
        bins=int(length))
    x = np.concatenate([x, np.column_stack([np.full(spare, boundary.park_x),
                                            rng.uniform(0, side, (spare, 2))])])
    v = np.concatenate([v, np.zeros((spare, 3))])
    sim = simulate.Simulator(dpd, [length + 2.0, side, side],
                             species=np.zeros(len(x), np.int32), boundary=boundary)
    f = jnp.float32
    bp = obmd.BoundaryParams(
        p_xx=f(23.62), p_yx=f(0), wave_amplitude=f(0), wave_frequency=f(0), wave_phase=f(0),
        alpha=f(0.6),
        tau=f(10 * DT), n0=f(RHO * buffer * side * side),
        usher_energy=f(obmd.usher_target_energy(0.6 * RHO, 25.0)), usher_step=f(1.0))
    params = simulate.Params(dpd=simulate.cast_params(dpd, jnp.float32), dt=f(DT),
                             boundary=bp)
    return sim, params, jnp.asarray(x, jnp.float32), jnp.asarray(v, jnp.float32)


def periodic_case(n, side, seed=0):
    dpd = sp.water_parameters()
    length = n / (RHO * side * side)
    x, v = sp.random_fluid(jax.random.key(seed), n, np.array([length, side, side]), dpd,
                           dtype=jnp.float32)
    sim = simulate.Simulator(dpd, [length, side, side])
    params = simulate.Params(dpd=simulate.cast_params(dpd, jnp.float32),
                             dt=jnp.float32(DT))
    return sim, params, x, v


def time_case(sim, params, x, v, chunks):
    from dpdjax.driver import Driver

    driver = Driver(sim, chunk_steps=100)
    state = driver.init(params, x, v, seed=1)
    state, _ = driver.run(params, state, 200)                 # compile, transient
    times = []
    for _ in range(chunks):
        t0 = time.perf_counter()
        state, _ = driver.run(params, state, 100)
        jax.block_until_ready(state.positions)
        times.append((time.perf_counter() - t0) / 100)
    active = int(np.sum(np.asarray(state.positions)[:, 0] < (
        sim.boundary.length if sim.boundary is not None else np.inf)))
    return float(np.median(times)) * 1e3, active, driver.stats.rebuilds


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--chunks", type=int, default=7)
    p.add_argument("--sizes", default="27x8,54x16", help="open regions L x S")
    args = p.parse_args(argv)
    print(f"load average before: {os.getloadavg()}")
    print(f"{'case':<34}{'active':>8}{'ms/step':>10}{'ratio':>8}{'rebuilds':>10}")
    for size in args.sizes.split(","):
        length, side = (float(s) for s in size.split("x"))
        rows = []
        for every in (1, 10):
            sim, params, x, v = open_case(length, side, every)
            ms, active, rebuilds = time_case(sim, params, x, v, args.chunks)
            rows.append((f"open {size}, control every {every}", active, ms, rebuilds))
        n = rows[0][1]
        sim, params, x, v = periodic_case(n, side)
        base, active, rebuilds = time_case(sim, params, x, v, args.chunks)
        print(f"{f'periodic, same active count':<34}{active:>8}{base:>10.3f}{1.0:>8.2f}"
              f"{rebuilds:>10}")
        for name, active, ms, rebuilds in rows:
            print(f"{name:<34}{active:>8}{ms:>10.3f}{ms / base:>8.2f}{rebuilds:>10}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
