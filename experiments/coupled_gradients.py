"""Gradients through a chaotic coupled run: how they grow with run length, and windows
as the remedy (issue 13).

A DPD trajectory is chaotic, so the derivative of one trajectory's observable with
respect to a parameter (``jax.grad`` through `dpdjax.simulate.rollout`) grows with the
run length and scatters over noise seeds. This script measures by how much, for the
time-averaged shell volume ``<V>_L`` of a small coupled run, and tests a windowed
(truncated-backpropagation) estimator.

System: ``configs/small_emb.toml`` (also the tests'): a Table S3 EMB shell on a
level-2 icosphere of radius 2 r_c, 21 light gas beads inside (Table S3, m = 1.3e-3),
751 water beads in a 7^3 box, 934 beads, float64, dt = 1e-4, the pressure ramp
``a_ww`` 25 -> 40 over 0.1 tau (1000 steps), then held. Two kernel variants:

* ``default``: the project's S80 kernel powers, ``k = 1/4`` for shell-water and
  gas-shell pairs (``k = 1`` otherwise);
* ``k1``: ``k = 1`` for every pair (``[dpd.kernel_power] shell_water = gas_shell = 1``).

Parameters: relative changes ``u`` of K_a, kappa_b and the ramp's end ``a_end`` (with
the ramp, the ``a_ww`` of the pair table is overridden every step, so ``a_end`` is the
protocol's parameter), ``theta = theta_0 (1 + u)``; a gradient is ``d<V>/du`` (r_c^3
per unit relative change).

Measurements
------------
1. **Trajectory gradient** vs run length ``L`` (100, 300, 1000, 3000 steps; chunks of
   100 steps, `rollout` with ``checkpoint=True``, one ``jax.jit`` per L reused over
   seeds and parameter values) over ``S`` noise seeds (the ``seed`` of
   ``Driver.init``; same initial positions and velocities): mean and standard deviation
   over the seeds, the signal-to-noise ratio of the seed-averaged gradient
   ``SNR = |mean| / (std / sqrt(S))``, and for seed 0 the central finite difference at
   relative ``h = 1e-6`` and its relative disagreement with AD.
2. **Windowed gradient** (`windowed_gradient`) at the longest L: the trajectory is run
   forward without gradients, saving the start state of every window of ``W`` steps;
   on each window the gradient of that window's mean volume is taken with its start
   state held fixed (truncated backpropagation: the dependence of the start state on
   the parameters is dropped), and the window gradients are averaged (over windows,
   then over seeds). It estimates ``d<V>_L/du`` with a bias (the dropped memory longer
   than W) but with the variance of a W-step gradient, which the L = W rows of (1)
   show to be FD-consistent; every window of seed 0 is checked against its own central
   FD. Its mean and spread are compared with the trajectory gradient at the same L and
   at L = W.
3. **Truncation bias**: the windowed estimator over L = 1000 with W = 100 and 500,
   against the trajectory gradient at L = 1000 (= W 1000), where the latter is usable.

A gradient is called *usable* at a length when, for seed 0, AD agrees with FD to 10%
(the derivative is that of the realised observable) and ``SNR >= 2`` over the S seeds
(the S-seed average is distinguishable from zero); a windowed estimate when its SNR over
seeds is >= 2 and the median over seed 0's windows of ``|FD - AD| / |AD|`` is <= 10%.

Cost (2 shared CPU cores): a 1000-step gradient ~5 s, a 1000-step forward ~1 s after
compilation; compilation ~20 s per gradient length and ~8 s per forward length per
variant. The full run (S = 4 seeds, the four lengths, W = 300 windows over 3000 steps,
the bias check, both variants) takes ~13 min; ``--quick`` (S = 2, L = 100, 300, W = 100,
no bias check) ~3 min. The budget would allow ~8 seeds (``--seeds``); the default keeps
4 for the 25-minute limit on a noisy machine.

Usage::

    python experiments/coupled_gradients.py           # full (~13 min, 2 cores)
    python experiments/coupled_gradients.py --quick   # S = 2, L = 100, 300, W = 100

Writes ``out/coupled_gradients/coupled_gradients.json`` and ``coupled_gradients.png``
(``--out`` to change).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dpdjax import simulate  # noqa: E402
from dpdjax.config import parse_config  # noqa: E402
from dpdjax.driver import Driver  # noqa: E402
from dpdjax.plotting import save_figure  # noqa: E402
from dpdjax.runner import build  # noqa: E402
from dpdjax.system import build_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# configs/small_emb.toml (934 beads, float64, dt = 1e-4, ramp 25 -> 40).
CONFIG = (ROOT / "configs" / "small_emb.toml").read_text()
VARIANTS = {
    "default": "",
    "k1": "\n[dpd.kernel_power]\nshell_water = 1.0\ngas_shell = 1.0\n",
}
VARIANT_LABEL = {"default": "default (k = 1/4 shell-fluid)", "k1": "k = 1 all pairs"}
PARAMETERS = ("K_a", "kappa_b", "a_end")
CHUNK_STEPS = 100
SAMPLE_EVERY = 10
FD_STEP = 1e-6
# usable: FD-consistent (seed 0) to this relative disagreement, and SNR at least this
FD_TOLERANCE = 0.1
SNR_MIN = 2.0
OUT = Path("out/coupled_gradients")


def windowed_gradient(forward, gradient, u, state, n_windows: int):
    """Truncated-backpropagation gradient of a long run's time average.

    The run is ``n_windows`` windows of equal length. It is first advanced without
    gradients, saving each window's start state; then on every window the gradient of
    that window's observable is taken with the window's start state held fixed (its
    dependence on ``u`` dropped), and the window gradients are averaged. For a
    time-averaged observable (the mean of the window means) this estimates the
    gradient of the whole run's average, without the chaotic growth of the tangent
    dynamics beyond one window; the price is a bias from the parameter's influence
    carried across a window boundary (memory longer than a window).

    Args:
      forward: ``(u, state) -> (value, end_state)`` of one window (jit-compiled; no
        gradient).
      gradient: ``(u, state) -> d value / d u`` of one window from ``state`` (jit-compiled).
      u: the parameters (an array).
      state: the run's start state.
      n_windows: the number of windows.

    Returns:
      ``(mean gradient, [n_windows, ...] window gradients, [n_windows] window values,
      the n_windows start states)``, the first three as numpy arrays.
    """
    starts, values = [], []
    s = state
    for _ in range(n_windows):
        starts.append(s)
        value, s = forward(u, s)
        values.append(float(value))
    grads = np.stack([np.asarray(gradient(u, s0)) for s0 in starts])
    return grads.mean(axis=0), grads, np.asarray(values), starts


class Case:
    """One kernel variant: system, parameters ``theta_0 (1 + u)``, compiled functions."""

    def __init__(self, variant: str, extra_capacity: int):
        self.variant = variant
        self.config = CONFIG + VARIANTS[variant]
        system, self.x, self.v = build_system(parse_config(self.config))
        self.counts = system.counts()
        self.sim, self.params = build(system, sample_every=SAMPLE_EVERY)
        self.driver = Driver(self.sim, CHUNK_STEPS)
        self.extra = int(extra_capacity)
        self.overflow_retries = 0
        p = self.params
        self.theta0 = jnp.stack([p.membrane.area_modulus, p.membrane.bending,
                                 p.pressure.a_end])
        self._fns = {}

    def params_of(self, u):
        t = self.theta0 * (1 + u)
        p = self.params
        p = p.replace(membrane=p.membrane._replace(area_modulus=t[0], bending=t[1]))
        return p.replace(pressure=dataclasses.replace(p.pressure, a_end=t[2]))

    def start(self, seed: int) -> simulate.State:
        state = self.driver.init(self.params, self.x, self.v, seed=seed)
        return self.roomier(state)

    def roomier(self, state):
        """``state`` with its list re-allocated at ``self.extra`` from its reference
        positions (same pairs and order: the run is unchanged)."""
        pairs = self.driver.allocate(np.asarray(state.pairs.reference_position), self.extra)
        return dataclasses.replace(state, pairs=pairs)

    def fns(self, n_chunks: int):
        """``(value, grad)`` jit-compiled for ``n_chunks`` chunks (cached per length)."""
        if n_chunks not in self._fns:
            sim = self.sim

            def observable(u, state):
                end, rep = simulate.rollout(sim, self.params_of(u), state, n_chunks,
                                            CHUNK_STEPS, checkpoint=True)
                v = jnp.mean(rep.samples["volume"])
                return v, (v, end, rep.overflow.any(), rep.finite.all())

            self._fns[n_chunks] = (jax.jit(observable),
                                   jax.jit(jax.grad(observable, has_aux=True)))
        return self._fns[n_chunks]

    def _checked(self, fn, u, state):
        """``fn(u, state)``, re-run with a roomier list while the list overflows."""
        for _ in range(6):
            out, (value, end, overflow, finite) = fn(u, state)
            if not bool(overflow):
                if not bool(finite):
                    raise RuntimeError(f"{self.variant}: non-finite state")
                return out, float(value), end
            self.extra = 2 * self.extra + 2
            self.overflow_retries += 1
            print(f"  [{self.variant}] list overflow: extra capacity -> {self.extra}",
                  flush=True)
            state = self.roomier(state)
        raise RuntimeError(f"{self.variant}: the list still overflows")

    def value(self, n_chunks, u, state):
        """``(<V>, end state)`` of ``n_chunks`` chunks."""
        _, value, end = self._checked(self.fns(n_chunks)[0], u, state)
        return value, end

    def gradient(self, n_chunks, u, state):
        """``(d<V>/du [3], <V>)`` over ``n_chunks`` chunks from ``state``."""
        g, value, _ = self._checked(self.fns(n_chunks)[1], u, state)
        return np.asarray(g), value


def _stats(per_seed: np.ndarray) -> dict:
    """Mean, std (ddof 1), SNR of the mean, median |g| per parameter of ``[S, P]``."""
    s = per_seed.shape[0]
    mean = per_seed.mean(0)
    std = per_seed.std(0, ddof=1) if s > 1 else np.full_like(mean, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.abs(mean) / (std / math.sqrt(s))
    return {"mean": mean, "std": std, "snr": snr,
            "median_abs": np.median(np.abs(per_seed), 0)}


def _growth_rate(lengths, values, dt) -> float:
    """Least-squares slope of ``ln(values)`` vs time (1/tau), from the lengths where
    ``values`` are finite and positive."""
    t = np.asarray(lengths, float) * dt
    y = np.asarray(values, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(t[ok], np.log(y[ok]), 1)[0])


def windowed_runs(case: Case, starts, grads_by_length, length: int, window: int, u0,
                  fd_check: bool):
    """`windowed_gradient` over ``length`` steps in windows of ``window`` for every seed,
    compared with the trajectory gradient at ``length`` and at ``window`` (when measured);
    with ``fd_check``, every window of seed 0 is checked against its central FD.

    Returns:
      ``(one entry per parameter, [n_windows] window mean volumes of seed 0)``.
    """
    n_p = len(PARAMETERS)
    n_windows = length // window
    w_chunks = window // CHUNK_STEPS

    def forward(u, s):
        return case.value(w_chunks, u, s)

    def gradient(u, s):
        return case.gradient(w_chunks, u, s)[0]

    window_grads, window_means = [], []
    for seed in sorted(starts):
        t2 = time.perf_counter()
        mean, grads, values, window_starts = windowed_gradient(forward, gradient, u0,
                                                               starts[seed], n_windows)
        window_means.append(mean)
        window_grads.append(grads)
        if seed == 0:
            values0, starts0, grads0 = values, window_starts, grads
        print(f"  [{case.variant}] windowed L = {length} W = {window} x {n_windows} seed "
              f"{seed}: " + " ".join(f"{x:+.3e}" for x in mean)
              + f"  ({time.perf_counter() - t2:.1f} s)", flush=True)
    fd_rel = None
    if fd_check:
        t2 = time.perf_counter()
        fd_rel = np.zeros((n_windows, n_p))
        for i, s0 in enumerate(starts0):
            for k in range(n_p):
                e = np.zeros(n_p)
                e[k] = FD_STEP
                plus, _ = case.value(w_chunks, jnp.asarray(e), s0)
                minus, _ = case.value(w_chunks, jnp.asarray(-e), s0)
                fd = (plus - minus) / (2 * FD_STEP)
                fd_rel[i, k] = abs(fd - grads0[i, k]) / abs(grads0[i, k])
        print(f"  [{case.variant}] windowed L = {length} W = {window}: seed-0 windows vs FD, "
              "median |FD-AD|/|AD| " + " ".join(f"{x:.1e}" for x in np.median(fd_rel, 0))
              + ", max " + " ".join(f"{x:.1e}" for x in fd_rel.max(0))
              + f"  ({time.perf_counter() - t2:.1f} s)", flush=True)
    window_means = np.stack(window_means)            # [S, P]
    window_grads = np.stack(window_grads)            # [S, n_windows, P]
    sw = _stats(window_means)
    flat = window_grads.reshape(-1, n_p)
    full = _stats(grads_by_length[length]) if length in grads_by_length else None
    short = _stats(grads_by_length[window]) if window in grads_by_length else None
    entries = []
    for k, name in enumerate(PARAMETERS):
        entry = {
            "parameter": name, "L": length, "W": window, "n_windows": n_windows,
            "mean": float(sw["mean"][k]), "std_over_seeds": float(sw["std"][k]),
            "snr": float(sw["snr"][k]),
            "std_over_windows_and_seeds": float(flat[:, k].std(ddof=1)),
            "per_seed": window_means[:, k].tolist(),
            "per_window_mean_over_seeds": window_grads[:, :, k].mean(0).tolist(),
            "usable": bool(sw["snr"][k] >= SNR_MIN),
        }
        if full is not None:
            entry.update(full_mean=float(full["mean"][k]), full_std=float(full["std"][k]),
                         full_snr=float(full["snr"][k]),
                         ratio_to_full=float(sw["mean"][k] / full["mean"][k]))
        if short is not None:
            entry.update(short_L=window, short_mean=float(short["mean"][k]),
                         short_std=float(short["std"][k]), short_snr=float(short["snr"][k]))
        if fd_rel is not None:
            med = float(np.median(fd_rel[:, k]))
            entry.update(fd_rel_windows_seed0=fd_rel[:, k].tolist(),
                         fd_rel_windows_median=med,
                         fd_rel_windows_max=float(fd_rel[:, k].max()),
                         fd_windows_within_tolerance=float(
                             np.mean(fd_rel[:, k] <= FD_TOLERANCE)))
            entry["usable"] = bool(entry["usable"] and med <= FD_TOLERANCE)
        entries.append(entry)
    return entries, values0


def run_variant(variant: str, args) -> dict:
    t0 = time.perf_counter()
    case = Case(variant, args.extra_capacity)
    dt = float(case.params.dt)
    n_p = len(PARAMETERS)
    u0 = jnp.zeros(n_p)
    print(f"[{variant}] {case.counts}; theta_0 = "
          + ", ".join(f"{n} {float(t):g}" for n, t in zip(PARAMETERS, case.theta0)),
          flush=True)
    starts = {seed: case.start(seed) for seed in range(args.seeds)}
    rows = []
    timing = {}
    grads_by_length = {}
    for length in args.lengths:
        n_chunks = length // CHUNK_STEPS
        t1 = time.perf_counter()
        per_seed, volumes = [], []
        for seed in range(args.seeds):
            t2 = time.perf_counter()
            g, vol = case.gradient(n_chunks, u0, starts[seed])
            per_seed.append(g)
            volumes.append(vol)
            print(f"  [{variant}] L = {length:5d} seed {seed}: grad "
                  + " ".join(f"{x:+.3e}" for x in g)
                  + f"  <V> {vol:.4f}  ({time.perf_counter() - t2:.1f} s)", flush=True)
        per_seed = np.stack(per_seed)
        grads_by_length[length] = per_seed
        t_grad = time.perf_counter() - t1
        # central FD of seed 0 at relative h
        t1 = time.perf_counter()
        fd = np.zeros(n_p)
        for k in range(n_p):
            e = np.zeros(n_p)
            e[k] = FD_STEP
            plus, _ = case.value(n_chunks, jnp.asarray(e), starts[0])
            minus, _ = case.value(n_chunks, jnp.asarray(-e), starts[0])
            fd[k] = (plus - minus) / (2 * FD_STEP)
        t_fd = time.perf_counter() - t1
        timing[length] = {"gradients_s": t_grad, "fd_s": t_fd}
        st = _stats(per_seed)
        for k, name in enumerate(PARAMETERS):
            ad0 = float(per_seed[0, k])
            rel = abs(fd[k] - ad0) / abs(ad0) if ad0 != 0 else float("inf")
            rows.append({
                "variant": variant, "L": length, "t_tau": length * dt, "parameter": name,
                "mean": float(st["mean"][k]), "std": float(st["std"][k]),
                "snr": float(st["snr"][k]), "median_abs": float(st["median_abs"][k]),
                "per_seed": per_seed[:, k].tolist(),
                "ad_seed0": ad0, "fd_seed0": float(fd[k]), "fd_rel_disagreement": rel,
                "usable": bool(rel <= FD_TOLERANCE and st["snr"][k] >= SNR_MIN),
            })
        print(f"  [{variant}] L = {length}: <V> {np.mean(volumes):.4f}; FD seed 0 "
              + " ".join(f"{x:+.3e}" for x in fd)
              + f"  (grads {t_grad:.0f} s, FD {t_fd:.0f} s)", flush=True)

    t1 = time.perf_counter()
    windowed, window_values = windowed_runs(case, starts, grads_by_length, max(args.lengths),
                                            args.window, u0, fd_check=True)
    t_win = time.perf_counter() - t1
    t1 = time.perf_counter()
    bias = []
    if args.bias_length:
        for w in args.bias_windows:
            bias += windowed_runs(case, starts, grads_by_length, args.bias_length, w, u0,
                                  fd_check=False)[0]
    t_bias = time.perf_counter() - t1
    growth = {}
    for k, name in enumerate(PARAMETERS):
        stds = [r["std"] for r in rows if r["parameter"] == name]
        means = [abs(r["mean"]) for r in rows if r["parameter"] == name]
        growth[name] = {"std_rate_per_tau": _growth_rate(args.lengths, stds, dt),
                        "abs_mean_rate_per_tau": _growth_rate(args.lengths, means, dt)}
    return {"variant": variant, "label": VARIANT_LABEL[variant], "counts": case.counts,
            "config": case.config, "dt": dt,
            "theta0": dict(zip(PARAMETERS, map(float, case.theta0))),
            "extra_capacity": case.extra, "overflow_retries": case.overflow_retries,
            "rows": rows, "windowed": windowed, "bias_check": bias,
            "window_values_seed0": window_values.tolist(), "growth": growth,
            "timing": {"per_length": timing, "windowed_s": t_win, "bias_check_s": t_bias,
                       "total_s": time.perf_counter() - t0}}


def conclusion(report) -> list[str]:
    """A few lines read off the numbers: per variant, the lengths at which the trajectory
    gradient is usable and beyond which it is not, the growth of its seed spread, and
    whether the windowed estimator has a usable signal where the full trajectory has
    not."""
    lines = []
    lengths = report["lengths"]
    for res in report["variants"]:
        v = res["variant"]
        parts, growth = [], []
        for name in PARAMETERS:
            rows = [r for r in res["rows"] if r["parameter"] == name]
            ok = [r["L"] for r in rows if r["usable"]]
            if not ok:
                parts.append(f"{name} at no length")
            elif max(ok) == lengths[-1]:
                parts.append(f"{name} up to {lengths[-1]} (all measured)"
                             if len(ok) == len(lengths) else
                             f"{name} at {'/'.join(map(str, ok))}")
            else:
                after = min(L for L in lengths if L > max(ok))
                parts.append(f"{name} up to {max(ok)}, not from {after}")
            growth.append(f"x{rows[-1]['std'] / rows[0]['std']:.2g}")
        lines.append(f"{v}: trajectory gradient usable (seed-0 FD within "
                     f"{FD_TOLERANCE:.0%}, SNR >= {SNR_MIN:g} over {report['seeds']} seeds): "
                     + "; ".join(parts) + f" steps. Seed std from L = {lengths[0]} to "
                     f"{lengths[-1]}: " + ", ".join(growth) + ".")
        usable_full = {(r["L"], r["parameter"]) for r in res["rows"] if r["usable"]}
        w = res["windowed"]
        fixed = [e["parameter"] for e in w
                 if e["usable"] and (e["L"], e["parameter"]) not in usable_full]
        text = (f"{v}: windows W = {w[0]['W']} over L = {w[0]['L']}: SNR "
                + ", ".join(f"{e['parameter']} {e['snr']:.1f} (full {e['full_snr']:.2g})"
                            for e in w)
                + "; seed-0 windows vs FD median "
                + ", ".join(f"{e['fd_rel_windows_median']:.0e}" for e in w)
                + (f"; usable where the full trajectory is not: {', '.join(fixed)}" if fixed
                   else "; no parameter gains usability"))
        checks = [e for e in res["bias_check"]
                  if (e["L"], e["parameter"]) in usable_full and "ratio_to_full" in e]
        if checks:
            text += (f"; truncation bias at L = {checks[0]['L']} (windowed / full mean, "
                     "where the full one is usable): "
                     + ", ".join(f"{e['parameter']} W={e['W']} {e['ratio_to_full']:.2f}"
                                 for e in checks))
        lines.append(text + ".")
    return lines


def plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(PARAMETERS), figsize=(4.2 * len(PARAMETERS), 10),
                             sharex=True)
    colors = {"default": "C3", "k1": "C0"}
    for res in report["variants"]:
        v, c = res["variant"], colors.get(res["variant"], "k")
        for k, name in enumerate(PARAMETERS):
            rows = [r for r in res["rows"] if r["parameter"] == name]
            L = np.array([r["L"] for r in rows])
            ax = axes[0, k]
            ax.loglog(L, [abs(r["mean"]) for r in rows], "o-", color=c,
                      label=f"{v}: |mean|")
            ax.loglog(L, [r["std"] for r in rows], "s--", color=c, mfc="none",
                      label=f"{v}: std over seeds")
            w = next(e for e in res["windowed"] if e["parameter"] == name)
            ax.loglog([w["L"]], [abs(w["mean"])], "*", ms=14, color=c,
                      label=f"{v}: windowed |mean| (W={w['W']})")
            ax.loglog([w["L"]], [w["std_over_seeds"]], "*", ms=14, color=c, mfc="none",
                      label=f"{v}: windowed std")
            for e in res["bias_check"]:
                if e["parameter"] == name:
                    ax.loglog([e["L"]], [abs(e["mean"])], "D", ms=4 + e["W"] / 100,
                              color=c, alpha=0.6,
                              label=f"{v}: windowed |mean|, W={e['W']} (bias check)")
            ax.set_title(f"d<V>/d ln {name}")
            axes[1, k].loglog(L, [r["snr"] for r in rows], "o-", color=c, label=v)
            axes[1, k].loglog([w["L"]], [w["snr"]], "*", ms=14, color=c,
                              label=f"{v} windowed")
            axes[1, k].axhline(SNR_MIN, color="gray", lw=0.8)
            axes[2, k].loglog(L, [max(r["fd_rel_disagreement"], 1e-12) for r in rows],
                              "o-", color=c, label=v)
            axes[2, k].axhline(FD_TOLERANCE, color="gray", lw=0.8)
    axes[0, 0].set_ylabel("|gradient| (r_c^3), seed spread")
    axes[1, 0].set_ylabel(f"SNR = |mean| / (std / sqrt({report['seeds']}))")
    axes[2, 0].set_ylabel(f"|FD - AD| / |AD| (seed 0, h = {FD_STEP:g})")
    for ax in axes[2]:
        ax.set_xlabel("run length L (steps)")
    axes[0, 0].legend(fontsize=6)
    axes[1, 0].legend(fontsize=7)
    axes[2, 0].legend(fontsize=7)
    fig.suptitle("Gradient of the time-averaged shell volume vs run length "
                 f"({report['seeds']} seeds, dt = {report['variants'][0]['dt']:g})")
    save_figure(fig, path, dpi=110)


def print_table(report):
    print(f"\n{'variant':8s} {'L':>5s} {'param':8s} {'mean':>11s} {'std':>10s} "
          f"{'SNR':>7s} {'AD seed0':>11s} {'FD seed0':>11s} {'|FD-AD|/AD':>10s} use")
    for res in report["variants"]:
        for r in res["rows"]:
            print(f"{r['variant']:8s} {r['L']:5d} {r['parameter']:8s} {r['mean']:+11.3e} "
                  f"{r['std']:10.3e} {r['snr']:7.2f} {r['ad_seed0']:+11.3e} "
                  f"{r['fd_seed0']:+11.3e} {r['fd_rel_disagreement']:10.2e} "
                  f"{'yes' if r['usable'] else 'no'}")
        for e in res["windowed"] + res["bias_check"]:
            fd = (f"FD windows med {e['fd_rel_windows_median']:.1e} max "
                  f"{e['fd_rel_windows_max']:.1e}" if "fd_rel_windows_median" in e else
                  f"windowed/full {e['ratio_to_full']:+.3f}")
            print(f"{res['variant']:8s} {e['L']:5d} {e['parameter']:8s} {e['mean']:+11.3e} "
                  f"{e['std_over_seeds']:10.3e} {e['snr']:7.2f}  windowed W={e['W']:<4d} "
                  f"x{e['n_windows']:<3d} window std {e['std_over_windows_and_seeds']:.2e}; "
                  f"{fd} {'yes' if e['usable'] else 'no'}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="S = 2 seeds, L = 100, 300, windows of 100 (~3 min)")
    ap.add_argument("--seeds", type=int, default=None, help="noise seeds S (4; quick 2)")
    ap.add_argument("--lengths", type=int, nargs="+", default=None,
                    help="run lengths in steps, multiples of 100 (100 300 1000 3000; "
                         "quick 100 300)")
    ap.add_argument("--window", type=int, default=None,
                    help="window W of the windowed estimator in steps (300; quick 100); "
                         "divides the longest length")
    ap.add_argument("--bias-length", type=int, default=None,
                    help="length of the truncation-bias check, one of --lengths (1000; "
                         "quick: none, 0 = none)")
    ap.add_argument("--bias-windows", type=int, nargs="+", default=None,
                    help="windows of the bias check, dividing --bias-length (100 500)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--extra-capacity", type=int, default=2,
                    help="extra neighbor-list slots (Simulator.allocate); doubled on overflow")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    defaults = ({"seeds": 2, "lengths": [100, 300], "window": 100, "bias_length": 0,
                 "bias_windows": []} if args.quick else
                {"seeds": 4, "lengths": [100, 300, 1000, 3000], "window": 300,
                 "bias_length": 1000, "bias_windows": [100, 500]})
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.lengths = sorted(args.lengths)
    if any(L % CHUNK_STEPS for L in args.lengths) or args.window % CHUNK_STEPS \
            or max(args.lengths) % args.window:
        ap.error(f"lengths and window must be multiples of {CHUNK_STEPS} and the window "
                 "must divide the longest length")
    if args.bias_length and (args.bias_length not in args.lengths or any(
            w % CHUNK_STEPS or args.bias_length % w for w in args.bias_windows)):
        ap.error("--bias-length must be one of --lengths and --bias-windows multiples of "
                 f"{CHUNK_STEPS} dividing it")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    variants = [run_variant(v, args) for v in args.variants]
    report = {
        "quick": args.quick, "seeds": args.seeds, "lengths": args.lengths,
        "window": args.window, "bias_length": args.bias_length,
        "bias_windows": args.bias_windows, "chunk_steps": CHUNK_STEPS, "sample_every": SAMPLE_EVERY,
        "parameters": list(PARAMETERS), "fd_step": FD_STEP,
        "usable_criterion": {"fd_tolerance": FD_TOLERANCE, "snr_min": SNR_MIN},
        "observable": "mean of the shell volume sampled every 10 steps over the run",
        "gradient": "d<V>/du with theta = theta0 (1 + u) (r_c^3 per unit relative change)",
        "variants": variants,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "jax": jax.__version__, "backend": jax.default_backend()},
    }
    report["conclusion"] = conclusion(report)
    report["wall_s"] = time.perf_counter() - t0
    (out / "coupled_gradients.json").write_text(json.dumps(report, indent=1))
    plot(report, out / "coupled_gradients.png")
    print_table(report)
    print("\nConclusion:")
    for line in report["conclusion"]:
        print("  " + line)
    print(f"\nwrote {out / 'coupled_gradients.json'} and coupled_gradients.png in "
          f"{report['wall_s']:.0f} s")
    return report


if __name__ == "__main__":
    main()
