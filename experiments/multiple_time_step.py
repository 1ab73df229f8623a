"""Multiple time stepping against the single step (issue 14): temperatures per species,
the shell's volume fluctuations, leaks and speed, for several outer steps.

One config (default ``configs/emb_level3.toml``: the level-3 Table S3 EMB in a 12^3 box; its
pressure ramp is dropped, so the run is at rest), one start (built and relaxed once), then
for every ``dt:n`` setting the same physical time from that start: the single step
(``1e-4:1``, Table S2) and the impulse scheme of `dpdjax.simulate` with ``n`` inner steps
(the shell's own force and every DPD pair with a shell or gas bead at ``dt / n``; the
water-water pairs at ``dt``). Samples every ``--sample-time`` tau; the first half of the
run is discarded. Per setting:

* the temperature of water, gas and shell (mean over the second half, error from 5 block
  means), against k_BT = 1;
* the shell volume: relative standard deviation ``std(V) / <V>`` (error by blocks) and its
  autocorrelation time (integral of the normalised autocorrelation to its first zero);
* leaked beads (gas outside, water inside) at the end;
* the throughput in tau of physical time per wall second (second half only, after the
  compile), with the load average of the machine.

Writes ``--out`` (JSON) and a PNG beside it (temperatures and volume traces).

Usage::

    python experiments/multiple_time_step.py                        # quick box, 1 tau
    python experiments/multiple_time_step.py --time 2 --settings 1e-4:1 2e-3:20
    python experiments/multiple_time_step.py --config configs/gv.toml --time 0.2
    python experiments/multiple_time_step.py --nve --out out/mts_nve.json   # no thermostat

``--nve``: the total energy (`dpdjax.simulate.Simulator.energy`) of the 934-bead
``configs/small_emb.toml`` system without thermostat or load, its largest excursion
and drift per bead vs the substeps n at fixed outer steps.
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
BLOCKS = 5


def block_error(x: np.ndarray, blocks: int = BLOCKS) -> float:
    """Standard error of the mean of ``x`` from ``blocks`` block means."""
    means = np.array([b.mean() for b in np.array_split(np.asarray(x, float), blocks)])
    return float(means.std(ddof=1) / np.sqrt(blocks))


def correlation_time(x: np.ndarray, interval: float) -> float:
    """Integral of the normalised autocorrelation of ``x`` up to its first zero."""
    d = np.asarray(x, float) - np.mean(x)
    c = np.correlate(d, d, "full")[len(d) - 1:] / (np.arange(len(d), 0, -1) * d.var())
    stop = int(np.argmax(c <= 0)) if np.any(c <= 0) else len(c)
    return float(interval * (0.5 + np.sum(c[1:stop])))


def volume_spectrum(volume: np.ndarray, interval: float) -> dict:
    """Welch power spectrum of ``V / <V> - 1``: the breathing peak's frequency (1/tau),
    from the whole series and from each half (their spread is the error), and the
    spectrum itself (for the plot)."""
    from scipy.signal import welch

    def peak(x):
        f, p = welch(x / x.mean() - 1.0, fs=1.0 / interval, nperseg=min(256, len(x) // 4))
        return f, p, float(f[1:][np.argmax(p[1:])])

    f, p, whole = peak(np.asarray(volume, float))
    halves = [peak(h)[2] for h in np.array_split(np.asarray(volume, float), 2)]
    return {"frequency": f.tolist(), "power": p.tolist(), "peak": whole,
            "peak_err": float(abs(halves[0] - halves[1]) / 2.0)}


def parse_setting(text: str) -> tuple[float, int]:
    dt, _, n = text.partition(":")
    return float(dt), int(n or 1)


def run_setting(system, x, v, dt: float, n: int, total_time: float, sample_time: float,
                chunk_samples: int) -> dict:
    """One ``(dt, n)`` run of ``total_time`` from ``(x, v)``; the second half's numbers."""
    sample_every = max(1, int(round(sample_time / dt)))
    chunk = sample_every * chunk_samples
    steps = int(round(total_time / dt / chunk)) * chunk
    config = system.config.replace_run(dt=dt, substeps=n, steps=steps,
                                       sample_every=sample_every, chunk_steps=chunk,
                                       equilibrate_steps=0, frame_every=steps,
                                       checkpoint_every=steps, leak_every=steps)
    job = Job(dataclasses.replace(system, config=config))
    state = job.start(x, v)
    series: dict[str, list] = {}
    half = steps // 2 // chunk * chunk
    walls = []
    for part in (half, steps - half):
        t0 = time.perf_counter()
        state, samples = job.driver.run(job.params, state, part)
        walls.append(time.perf_counter() - t0)
        obs = job.observables(samples, int(state.step) - part, walls[-1])
        for key in ("time", "temperature_water", "temperature_gas", "temperature_shell",
                    "volume"):
            series.setdefault(key, []).extend(np.asarray(obs[key]).tolist())
    keep = slice(len(series["time"]) // 2, None)
    out = {"dt": dt, "substeps": n, "steps": steps, "sample_every": sample_every}
    for name in ("water", "gas", "shell"):
        t = np.asarray(series[f"temperature_{name}"])[keep]
        out[f"T_{name}"] = float(t.mean())
        out[f"T_{name}_err"] = block_error(t)
    volume = np.asarray(series["volume"])[keep]
    rel = volume / volume.mean()
    out["volume_mean"] = float(volume.mean())
    out["volume_rel_std"] = float(rel.std())
    out["volume_rel_std_err"] = block_error((rel - 1.0) ** 2) / (2.0 * rel.std())
    out["volume_correlation_time"] = correlation_time(volume, sample_every * dt)
    out["volume_spectrum"] = volume_spectrum(volume, sample_every * dt)
    leaks = job.leak_count(state)
    out["gas_outside"], out["water_inside"] = leaks["gas_outside"], leaks["water_inside"]
    out["tau_per_s"] = (steps - half) * dt / walls[1]
    out["wall_s"] = sum(walls)
    out["rebuilds_per_step"] = job.driver.stats.rebuilds / max(1, job.driver.stats.steps)
    out["series"] = series
    return out


NVE_SETTINGS = ["1e-4:1", "1e-4:2", "1e-3:5", "1e-3:10", "1e-3:20", "2e-3:20"]


def nve_drift(settings, total_time: float, chunk: int = 10) -> list[dict]:
    """Energy conservation without the thermostat (gamma = 0 for every pair, no load):
    the 934-bead ``configs/small_emb.toml`` system (level-2 Table S3 shell, gas, water),
    one start, each ``dt:n`` for ``total_time``; the largest ``|E - E_0|`` per bead and
    the drift (slope of a straight-line fit) per bead per tau."""
    from dpdjax.config import parse_config
    from dpdjax.driver import Driver
    from dpdjax.runner import build
    from dpdjax.simulate import Simulator

    text = (ROOT / "configs" / "small_emb.toml").read_text()
    text = text[:text.index("[[load]]")] if "[[load]]" in text else text
    text = text.replace("[fluid]", "[dpd.dissipative]\nwater_water = 0.0\ngas_gas = 0.0\n"
                        "gas_water = 0.0\nshell_water = 0.0\ngas_shell = 0.0\n[fluid]", 1)
    system, x, v = build_system(parse_config(text))
    rows = []
    for setting in settings:
        dt, n = parse_setting(setting)
        base, params = build(system, sample_every=1)
        sim = Simulator(params.dpd, system.box, system.species, shell=base.shell,
                        wall_species=base.wall_species, substeps=n)
        params = params.replace(dt=jax.numpy.asarray(dt))
        driver = Driver(sim, chunk)
        state = driver.init(params, x, v, seed=1)
        energy = jax.jit(lambda st, sim=sim, params=params: sim.energy(params, st))
        times, energies = [0.0], [float(energy(state))]
        t0 = time.perf_counter()
        for _ in range(max(1, int(round(total_time / dt)) // chunk)):
            state, _ = driver.run(params, state, chunk)
            times.append(float(state.step) * dt)
            energies.append(float(energy(state)))
        e = (np.asarray(energies) - energies[0]) / system.n_beads
        rows.append({"dt": dt, "substeps": n, "max_abs": float(np.abs(e).max()),
                     "drift_per_tau": float(np.polyfit(times, e, 1)[0]),
                     "wall_s": time.perf_counter() - t0})
        print(f"NVE dt {dt:g} x{n}: max |E - E0| / N = {rows[-1]['max_abs']:.3e}, drift "
              f"{rows[-1]['drift_per_tau']:+.3e} / tau", flush=True)
    return rows


def plot(results: list[dict], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, marker in (("water", "o"), ("gas", "s"), ("shell", "^")):
        axes[0].errorbar(range(len(results)), [r[f"T_{name}"] for r in results],
                         [r[f"T_{name}_err"] for r in results], marker=marker, ls="",
                         capsize=3, label=name)
    axes[0].axhline(1.0, color="k", lw=0.8)
    axes[0].axhspan(0.99, 1.01, color="0.85", zorder=0, label="k_BT +- 1 %")
    axes[0].set_xticks(range(len(results)),
                       [f"{r['dt']:g} x{r['substeps']}" for r in results])
    axes[0].set_xlabel("outer dt x substeps")
    axes[0].set_ylabel("temperature (second half)")
    axes[0].legend()
    for r in results:
        t, vol = np.asarray(r["series"]["time"]), np.asarray(r["series"]["volume"])
        axes[1].plot(t, vol / vol.mean() - 1.0, lw=0.8,
                     label=f"{r['dt']:g} x{r['substeps']}: std {r['volume_rel_std']:.2e}")
    axes[1].set_xlabel("t (tau)")
    axes[1].set_ylabel("V / <V> - 1")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "emb_level3.toml"))
    parser.add_argument("--settings", nargs="+", default=["1e-4:1", "1e-3:10", "2e-3:20",
                                                          "5e-3:50"],
                        help="outer dt : substeps")
    parser.add_argument("--time", type=float, default=1.0, help="physical time (tau)")
    parser.add_argument("--sample-time", type=float, default=0.01)
    parser.add_argument("--chunk-samples", type=int, default=5)
    parser.add_argument("--out", default="out/multiple_time_step.json")
    parser.add_argument("--nve", action="store_true",
                        help="energy drift without thermostat vs n instead (small_emb; "
                        f"default settings {' '.join(NVE_SETTINGS)}, --time default 0.2)")
    args = parser.parse_args(argv)
    if args.nve:
        settings = NVE_SETTINGS if args.settings == parser.get_default("settings") else \
            args.settings
        total = 0.2 if args.time == parser.get_default("time") else args.time
        rows = nve_drift(settings, total)
        out = pathlib.Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"nve": rows, "time": total,
                                   "load_average": os.getloadavg()[0]}, indent=1))
        print(f"wrote {out}")
        return 0
    config = load_config(args.config)
    config = dataclasses.replace(config, loads=tuple(l for l in config.loads
                                                      if l.type != "pressure"))
    system, x, v = build_system(config)
    start = Job(system).relax_fluid(x) if config.run.equilibrate_steps > 0 else x
    results = []
    for text in args.settings:
        dt, n = parse_setting(text)
        r = run_setting(system, start, v, dt, n, args.time, args.sample_time,
                        args.chunk_samples)
        results.append(r)
        print(f"dt {dt:g} x{n}: T water {r['T_water']:.4f}+-{r['T_water_err']:.4f} "
              f"gas {r['T_gas']:.4f}+-{r['T_gas_err']:.4f} shell {r['T_shell']:.4f}"
              f"+-{r['T_shell_err']:.4f}; V std {r['volume_rel_std']:.3e} tau_V "
              f"{r['volume_correlation_time']:.3g}; leaks {r['gas_outside']}+"
              f"{r['water_inside']}; {r['tau_per_s']:.4f} tau/s "
              f"(load {os.getloadavg()[0]:.1f})", flush=True)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"config": args.config, "time": args.time,
                               "load_average": os.getloadavg()[0], "results": results},
                              indent=1))
    plot(results, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
