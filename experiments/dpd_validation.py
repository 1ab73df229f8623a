"""Validation runs of the DPD fluid (issue 4, item 7; SI S4): longer than the tests.

1. Temperature vs time step: the lambda = 1/2 modified velocity-Verlet (S81-S84) heats
   slightly; k_BT measured at dt = 0.005 ... 0.04 (a = 25, gamma = 4.5, rho = 3).
2. Equation of state: p(rho) for rho = 3, 4, 5 at a = 25, k_BT = 1, against the
   Groot-Warren form p = rho k_BT + alpha a rho^2 (alpha = 0.101) and the published
   simulation value p = 23.64 at rho = 3; alpha fitted from the runs.
3. Self-diffusion D from the MSD vs the kernel power k of S80, against kinetic theory
   (single-bead friction zeta = (gamma rho / 3) int 4 pi r^2 w_D(r) dr, D = k_BT / zeta,
   i.e. D_KT = 3 (2k+1)(2k+2)(2k+3) k_BT / (8 pi gamma rho)): trend and ratio.

Every mean comes with a block-averaged standard error. Box: 6^3 r_c^3 (N = 648 at
rho = 3). Writes out/dpd_validation.json and out/dpd_validation.png. Default run about
10 minutes on 2 cores; --quick runs a quarter as long.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from dpdjax import observables  # noqa: E402
from dpdjax.dpd import random_fluid, water_parameters  # noqa: E402
from dpdjax.driver import Driver  # noqa: E402
from dpdjax.simulate import Params, Simulator  # noqa: E402

SIDE = 6.0
# Groot & Warren (1997) fit of the DPD equation of state for rho > 2.
GROOT_WARREN_ALPHA = 0.101
# "Careful simulations" at a = 25, rho = 3, k_BT = 1 (DESIGN.md, issue 4).
PUBLISHED_PRESSURE = 23.64
EQUILIBRATION_TIME = 5.0  # time units; the initial random box relaxes in ~2 (T, p)
OUT = Path("out")


def run(params, density, dt, time_units, seed=0, sample_dt=0.1):
    """Equilibrate and sample a water box: the fluid samples, the sampling dt and the
    driver's stats."""
    box = np.full(3, SIDE)
    n = int(round(density * SIDE**3))
    every = max(1, int(round(sample_dt / dt)))
    chunk = every * max(1, 500 // every)
    driver = Driver(Simulator(params, box, sample="fluid", sample_every=every),
                    chunk_steps=chunk)
    x, v = random_fluid(jax.random.key(seed), n, box, params)
    run_params = Params(dpd=params, dt=jnp.asarray(dt, x.dtype))
    state = driver.init(run_params, x, v, seed=seed + 1)
    state, _ = driver.run(run_params, state,
                          chunk * int(np.ceil(EQUILIBRATION_TIME / dt / chunk)))
    steps = chunk * max(1, int(round(time_units / dt / chunk)))
    state, samples = driver.run(run_params, state, steps)
    return samples, every * dt, driver.stats


def pressure_series(samples):
    return sum(samples[f"pressure_{k}"] for k in ("kinetic", "conservative", "dissipative",
                                                    "random"))


def temperature_vs_dt(scale):
    params = water_parameters()
    rows = []
    for dt in (0.005, 0.01, 0.02, 0.04):
        t0 = time.perf_counter()
        samples, _, stats = run(params, 3.0, dt, 50.0 * scale, seed=10)
        mean, err = observables.block_average(samples["temperature"])
        rows.append({"dt": dt, "kT": mean, "kT_error": err, "wall_s": time.perf_counter() - t0,
                     "rebuilds_per_step": stats.rebuilds / stats.steps})
        print(f"T(dt={dt}) = {mean:.4f} +- {err:.4f}", flush=True)
    return rows


def equation_of_state(scale):
    params = water_parameters()
    rows = []
    for density in (3.0, 4.0, 5.0):
        samples, _, _ = run(params, density, 0.01, 50.0 * scale, seed=20)
        p, err = observables.block_average(pressure_series(samples))
        kt, _ = observables.block_average(samples["temperature"])
        parts = {k: observables.block_average(samples[f"pressure_{k}"])[0]
                 for k in ("kinetic", "conservative", "dissipative", "random")}
        alpha = (p - density * kt) / (25.0 * density**2)
        gw = density * 1.0 + GROOT_WARREN_ALPHA * 25.0 * density**2
        rows.append({"density": density, "pressure": p, "pressure_error": err, "kT": kt,
                     "parts": parts, "alpha": alpha, "groot_warren": gw})
        print(f"p(rho={density}) = {p:.3f} +- {err:.3f} (GW {gw:.2f}; alpha {alpha:.4f})",
              flush=True)
    return rows


def kinetic_theory_diffusion(k, gamma=4.5, density=3.0, kT=1.0):
    """D = k_BT / zeta with zeta = (4 pi gamma rho / 3) int_0^1 r^2 (1-r)^(2k) dr."""
    return 3.0 * (2 * k + 1) * (2 * k + 2) * (2 * k + 3) * kT / (8 * np.pi * gamma * density)


def diffusion_vs_kernel_power(scale):
    rows = []
    for k in (0.25, 0.5, 1.0, 2.0):
        params = water_parameters(kernel_power=k)
        samples, sample_dt, _ = run(params, 3.0, 0.01, 30.0 * scale, seed=30)
        msd = samples["msd"]
        t = sample_dt * np.arange(1, msd.size + 1)
        # fit the diffusive regime: after ~1 time unit (well past the ballistic and
        # velocity-correlation time), over the second half of the run
        late = t > max(1.0, t[-1] / 2)
        slope, _ = np.polyfit(t[late], msd[late], 1)
        # error: slope of each half of the late window
        halves = np.array_split(np.nonzero(late)[0], 2)
        slopes = [np.polyfit(t[h], msd[h], 1)[0] for h in halves]
        d = slope / 6.0
        rows.append({"kernel_power": k, "D": d, "D_error": abs(slopes[0] - slopes[1]) / 12.0,
                     "D_kinetic_theory": kinetic_theory_diffusion(k)})
        print(f"D(k={k}) = {d:.4f} (kinetic theory {kinetic_theory_diffusion(k):.4f})",
              flush=True)
    d1 = next(r["D"] for r in rows if r["kernel_power"] == 1.0)
    for r in rows:
        r["ratio_to_k1"] = r["D"] / d1
        r["kinetic_theory_ratio_to_k1"] = (r["D_kinetic_theory"]
                                           / kinetic_theory_diffusion(1.0))
    return rows


def fitted_alpha(rows):
    """Least-squares alpha of p - rho k_BT = alpha a rho^2 over the measured densities."""
    x = np.array([25.0 * r["density"] ** 2 for r in rows])
    y = np.array([r["pressure"] - r["density"] * r["kT"] for r in rows])
    return float(x @ y / (x @ x))


def plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    t = report["temperature_vs_dt"]
    ax[0].errorbar([r["dt"] for r in t], [r["kT"] for r in t],
                   [r["kT_error"] for r in t], fmt="o-")
    ax[0].axhline(1.0, color="k", lw=0.5)
    ax[0].set(xlabel="dt", ylabel="kinetic k_BT", title="temperature vs dt (lambda = 1/2)")
    e = report["equation_of_state"]
    rho = np.linspace(2.8, 5.2, 50)
    ax[1].errorbar([r["density"] for r in e], [r["pressure"] for r in e],
                   [r["pressure_error"] for r in e], fmt="o", label="dpdjax")
    ax[1].plot(rho, rho + GROOT_WARREN_ALPHA * 25 * rho**2, "--",
               label="Groot-Warren alpha = 0.101")
    alpha_fit = fitted_alpha(e)
    ax[1].plot(rho, rho + alpha_fit * 25 * rho**2, ":", label=f"fit alpha = {alpha_fit:.4f}")
    ax[1].plot([3.0], [PUBLISHED_PRESSURE], "x", ms=10, label="published 23.64")
    ax[1].set(xlabel="rho", ylabel="p", title="equation of state, a = 25")
    ax[1].legend()
    d = report["diffusion_vs_kernel_power"]
    ks = [r["kernel_power"] for r in d]
    ax[2].errorbar(ks, [r["D"] for r in d], [r["D_error"] for r in d], fmt="o-",
                   label="dpdjax (a = 25)")
    ax[2].plot(ks, [r["D_kinetic_theory"] for r in d], "s--", label="kinetic theory")
    ax[2].set(xlabel="kernel power k", ylabel="D", yscale="log", title="self-diffusion")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a quarter of the run length")
    args = ap.parse_args()
    scale = 0.25 if args.quick else 1.0
    OUT.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    report = {"side": SIDE, "quick": args.quick}
    report["temperature_vs_dt"] = temperature_vs_dt(scale)
    report["equation_of_state"] = equation_of_state(scale)
    report["alpha_fit"] = fitted_alpha(report["equation_of_state"])
    report["diffusion_vs_kernel_power"] = diffusion_vs_kernel_power(scale)
    report["wall_s"] = time.perf_counter() - t0
    (OUT / "dpd_validation.json").write_text(json.dumps(report, indent=1))
    plot(report, OUT / "dpd_validation.png")
    print(f"wrote out/dpd_validation.json and .png in {report['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
