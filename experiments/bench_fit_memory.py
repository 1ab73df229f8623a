"""Benchmark: memory and time of the coupled-run gradient vs number of steps.

Reverse mode through ``n_steps`` steps of the coupled run (shell + gas + water, DPD
S79-S80, modified velocity-Verlet S81-S84; the 934-bead system of
``configs/small_emb.toml``: level-2 Table S3 shell, 7^3 box, float64) by
`dpdjax.simulate.rollout`, the time-averaged shell volume differentiated with respect
to the membrane parameters, with and without ``jax.checkpoint`` on each chunk (chunk
length ~ sqrt(n_steps), the memory-optimal block). Memory is XLA's compiled
temporary-buffer size (``memory_analysis().temp_size_in_bytes``: deterministic, what
the gradient needs beyond its inputs and outputs); time is the median of repeated calls
after compilation. Prints a markdown table.

    python experiments/bench_fit_memory.py [--steps 100 400 1600] [--repeats 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SMALL = (ROOT / "configs" / "small_emb.toml").read_text()

from dpdjax import simulate  # noqa: E402
from dpdjax.config import parse_config  # noqa: E402
from dpdjax.driver import Driver  # noqa: E402
from dpdjax.runner import build  # noqa: E402
from dpdjax.system import build_system  # noqa: E402


def _system():
    system, x, v = build_system(parse_config(SMALL))
    sim, params = build(system, sample_every=1)
    driver = Driver(sim, 10)
    state = driver.init(params, x, v, seed=1)
    state = dataclasses.replace(state, pairs=driver.allocate(state.positions,
                                                             extra_capacity=2))
    return sim, params, state


def measure(setup, n_steps: int, checkpoint: bool, repeats: int):
    sim, params, state = setup
    chunk = max(1, int(round(math.sqrt(n_steps))))
    while n_steps % chunk:
        chunk -= 1

    def loss(membrane):
        _, reports = simulate.rollout(sim, params.replace(membrane=membrane), state,
                                      n_steps // chunk, chunk, checkpoint=checkpoint)
        return jnp.mean(reports.samples["volume"])

    compiled = jax.jit(jax.value_and_grad(loss)).lower(params.membrane).compile()
    temp = compiled.memory_analysis().temp_size_in_bytes
    jax.block_until_ready(compiled(params.membrane))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(params.membrane))
        times.append(time.perf_counter() - t0)
    return chunk, temp, statistics.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[100, 400, 1600])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    setup = _system()
    print(f"coupled run, {setup[2].positions.shape[0]} beads (162 shell vertices), "
          f"float64, CPU ({jax.devices()[0].device_kind})\n")
    print("| steps | chunk | temp MB (plain) | temp MB (checkpointed) | ratio "
          "| s (plain) | s (checkpointed) | time ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.steps:
        block, m_plain, t_plain = measure(setup, n, False, args.repeats)
        _, m_ckpt, t_ckpt = measure(setup, n, True, args.repeats)
        print(f"| {n} | {block} | {m_plain / 1e6:.1f} | {m_ckpt / 1e6:.1f} "
              f"| {m_plain / m_ckpt:.1f} | {t_plain:.2f} | {t_ckpt:.2f} "
              f"| {t_ckpt / t_plain:.2f} |", flush=True)


if __name__ == "__main__":
    main()
