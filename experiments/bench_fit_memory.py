"""Benchmark: memory and time of the dynamic-path gradient vs number of steps.

Reverse mode through ``n_steps`` modified velocity-Verlet steps (S81-S84) of the
membrane-only microbubble of ``dpdjax.fit_cases.DynamicShellCase``, with and without
``jax.checkpoint`` on each recorded block. Memory is XLA's compiled temporary-buffer
size (``memory_analysis().temp_size_in_bytes``: deterministic, what the gradient
needs beyond its inputs and outputs); time is the median of repeated calls after
compilation. Prints a markdown table.

    python experiments/bench_fit_memory.py [--steps 250 500 1000 2000 4000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from dpdjax import fit_cases  # noqa: E402
from dpdjax.membrane import MembraneParams  # noqa: E402


def measure(n_steps: int, checkpoint: bool, repeats: int, level: int):
    # record_every ~ sqrt(n_steps): the memory-optimal block length
    record_every = max(1, int(round(math.sqrt(n_steps))))
    while n_steps % record_every:
        record_every -= 1
    base = MembraneParams(area_modulus=100.0, shear_modulus=50.0, bending=20.0)
    case = fit_cases.DynamicShellCase(base, level=level, n_steps=n_steps,
                                      record_every=record_every, checkpoint=checkpoint)
    case.target = jnp.ones(n_steps // record_every)
    theta = {"area_modulus": jnp.asarray(70.0)}
    grad_fn = jax.jit(jax.value_and_grad(case._loss))
    compiled = grad_fn.lower(theta, case.target).compile()
    temp = compiled.memory_analysis().temp_size_in_bytes
    jax.block_until_ready(compiled(theta, case.target))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(theta, case.target))
        times.append(time.perf_counter() - t0)
    return record_every, temp, statistics.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[250, 500, 1000, 2000, 4000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--level", type=int, default=2, help="icosphere level (162 vertices)")
    args = parser.parse_args(argv)
    print(f"membrane-only EMB, icosphere level {args.level}, float64, CPU "
          f"({jax.devices()[0].device_kind})\n")
    print("| steps | block | temp MB (plain) | temp MB (checkpointed) | ratio "
          "| s (plain) | s (checkpointed) | time ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.steps:
        block, m_plain, t_plain = measure(n, False, args.repeats, args.level)
        _, m_ckpt, t_ckpt = measure(n, True, args.repeats, args.level)
        print(f"| {n} | {block} | {m_plain / 1e6:.2f} | {m_ckpt / 1e6:.2f} "
              f"| {m_plain / m_ckpt:.1f} | {t_plain:.3f} | {t_ckpt:.3f} "
              f"| {t_ckpt / t_plain:.2f} |", flush=True)


if __name__ == "__main__":
    main()
