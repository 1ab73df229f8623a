"""EMB buckling at finite temperature in DPD water by a slow a_ww ramp (issue 19, part 3c).

The shell of ``configs/emb_thermal_buckling.toml`` (the Table S3 EMB scaled to keep its
thermal parameter k_BT sqrt(gamma) / kappa and bring dp_c within reach of the water,
see the config), gas inside, water outside at k_BT = 1, multiple time stepping at the
project's fastest setting for a shell (dt = 2e-3, 4 substeps). a_ww is ramped from 25
to 130 (S4.4) over ``--ramps`` tau; each ramp is a ``dpdjax run`` of its own (a
subprocess: the run's float32 and checkpoints as a user has them; a finished run is
reused, an interrupted one restarted from its checkpoint).

Per run: window means (``--window`` tau) of V and of the pressure difference felt by the
shell, dp = p_out - p_in (the wall pressures, `dpdjax.shell_observables.wall_pressures`),
against the quasi-static path V(dp) of the same mesh and parameters (float64,
`dpdjax.mechanics.continuation`) and its critical pressure
(`dpdjax.mechanics.collapse.critical_pressure`). Buckling is the first window whose V/V0
(relative to its thermal value at dp ~ 0, V_T) falls ``THRESHOLD`` below the
quasi-static V(dp)/V0 and stays there; dp_b is dp at the
end of the last window before it (dp(t) from a quadratic fit over the ramp before it;
the +- is a window either side). C of S73 is dp_b over 4 sqrt(kappa E) / R^2.

Writes ``out/emb_thermal_buckling/emb_thermal_buckling.json`` and ``.png``.

    .venv/bin/python experiments/emb_thermal_buckling.py [--ramps 10 20 40] [--seeds 3]
        [--spontaneous-angle 0] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dpdjax.config import load_config, parse_config  # noqa: E402
from dpdjax.io import read_checkpoint, read_trajectory  # noqa: E402
from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax.mechanics import collapse, shells  # noqa: E402
from dpdjax.mechanics.continuation import continuation  # noqa: E402
from dpdjax.mechanics.loads import make_load  # noqa: E402
from dpdjax.mechanics.problem import make_problem  # noqa: E402
from dpdjax.membrane import MembraneParams  # noqa: E402
from dpdjax.system import shell_model  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "emb_thermal_buckling.toml"
THRESHOLD = 0.02
"""Buckled: V/V_T this far below the quasi-static V(dp)/V0 (`onset`). The thermal breathing of a
window mean is ~1e-3 (std(V)/V of single samples ~1.5e-3) and the collapse drops V/V0 by
~0.1-0.3, so any threshold between ~0.01 and ~0.05 finds the same window."""
HOLD_START, HOLD_END = 1.0, 2.0
"""tau at a_ww = 25 before the ramp (its second half is the reference volume V_T of the
thermal shell at dp ~ 0) and at the ramp's end after it (time for a late collapse)."""


A_END = 130.0
"""a_ww at the ramp's end: p_out ~ 121 by the equation of state, dp ~ 85 ~ 1.3 x the
athermal dp_c (measured dp at a_ww = 115: ~70)."""


def with_spontaneous_angle(text: str, theta0: float | None) -> str:
    """The config's TOML with one constant Kantor theta0 (Mirheo's; None: the mesh's)."""
    if theta0 is None:
        return text
    if "\n[shell]\n" not in text or "spontaneous_angle" in text:
        raise ValueError(f"{CONFIG}: expected a [shell] table without spontaneous_angle")
    return text.replace("\n[shell]\n", f"\n[shell]\nspontaneous_angle = {theta0!r}\n", 1)


def variant(text: str, ramp: float, seed: int, dt: float, path: Path) -> str:
    """The config's TOML with the ramp over ``ramp`` tau, its run length and seed."""
    steps = run_steps(ramp, dt)
    out = re.sub(r"(?m)^steps = \d+.*$", f"steps = {steps}", text)
    out = re.sub(r"(?m)^t_end = .*$", f"t_end = {HOLD_START + ramp!r}", out)
    out = re.sub(r"(?m)^t_start = .*$", f"t_start = {HOLD_START!r}", out)
    out = re.sub(r"(?m)^a_end = .*$", f"a_end = {A_END!r}", out)
    out = re.sub(r"(?m)^seed = .*$", f"seed = {seed}", out)
    out = re.sub(r'(?m)^path = .*$', f'path = "{path.as_posix()}"', out)
    if out.count(f"steps = {steps}") != 1 or f"t_end = {HOLD_START + ramp!r}" not in out:
        raise ValueError(f"{CONFIG}: expected one run.steps and one [[load]] ramp")
    return out


def run_steps(ramp: float, dt: float) -> int:
    return int(round((HOLD_START + ramp + HOLD_END) / dt))


def run_once(toml: Path, h5: Path, steps: int, log) -> None:
    """``dpdjax run`` of ``toml``; skipped when ``h5`` holds all steps; restarted from
    its checkpoint after an interruption."""
    if h5.exists():
        done = int(read_trajectory(h5)["observables/step"][-1])
        if done >= steps:
            log(f"{h5}: complete ({done} steps), reused")
            return
    ckpt = h5.with_name(h5.stem + ".ckpt.h5")
    cmd = [sys.executable, "-m", "dpdjax", "run", str(toml)]
    if h5.exists() and ckpt.exists() and int(read_checkpoint(ckpt)["step"]) < steps:
        cmd += ["--restart", str(ckpt)]       # continues the trajectory (no --force)
    else:
        cmd += ["--force"]
    log(" ".join(cmd))
    subprocess.run(cmd, check=True)


def quasi_static(config_text: str, points: int = 24, log=print) -> dict:
    """dp_c and V(dp)/V0 of the run's shell (same mesh, energy and parameters), float64."""
    shell = shell_model(parse_config(config_text))
    params = MembraneParams(*(float(v) for v in shell.params))
    mesh = shell.mesh
    problem = make_problem(mesh, model=shell.model, ref=shell.reference)
    radius = float(np.linalg.norm(mesh.vertices, axis=1).mean())
    classical = shells.classical_buckling_pressure(params, radius)
    t0 = time.time()
    point = collapse.critical_pressure(problem, params, classical)
    values = np.linspace(0.0, 0.995, points) * point.pressure
    path = continuation(problem, params, lambda p: make_load(problem, pressure=p), values,
                        post_buckling=False, check_stability=False)
    v0 = float(mesh.signed_volume())
    log(f"quasi-static: dp_c = {point.pressure:.3f} (C = {point.pressure / classical:.4f}), "
        f"V/V0 there {point.state.volume / v0:.4f} ({time.time() - t0:.0f} s)")
    return {"radius": radius, "classical": classical, "dp_c": point.pressure,
            "C": point.pressure / classical, "V_over_V0_at_dp_c": point.state.volume / v0,
            "dp": list(path.values), "V_over_V0": [s.volume / v0 for s in path.states],
            "V0": v0, "params": params._asdict(),
            "shell_constants": shells.shell_constants(params)}


def windows(obs: dict, width: float) -> dict:
    """Window means of V, dp = p_out - p_in, a_ww and the shell temperature."""
    t = obs["observables/time"]
    edges = np.arange(t[0], t[-1] + 1e-9, width)
    out = {k: [] for k in ("t", "V", "dp", "a_ww", "T_shell", "dp_std")}
    dp = obs["observables/pressure_outside"] - obs["observables/pressure_inside"]
    for lo, hi in zip(edges[:-1], edges[1:]):
        keep = (t > lo) & (t <= hi)
        out["t"].append(hi)
        out["V"].append(obs["observables/volume"][keep].mean())
        out["dp"].append(dp[keep].mean())
        out["dp_std"].append(dp[keep].std())
        out["a_ww"].append(obs["observables/a_ww"][keep].mean())
        out["T_shell"].append(obs["observables/temperature_shell"][keep].mean())
    return {k: np.asarray(v) for k, v in out.items()}


def onset(win: dict, qs: dict) -> dict:
    """The buckling window and dp_b (module docstring). V is taken relative to V_T, the
    thermal shell's mean volume over the second half of the first hold (dp ~ 0): at
    k_BT = 1 its undulations hold V ~2 % below the reference V0 (measured). Also the
    pre-buckling compliance: the slope of V/V_T against dp below 0.7 dp_c over the
    quasi-static slope there (thermal softening shows as a ratio above 1)."""
    t = win["t"]
    reference = (t > HOLD_START / 2) & (t <= HOLD_START)
    v_t = float(win["V"][reference].mean())
    v_qs = np.interp(win["dp"], qs["dp"], qs["V_over_V0"], right=np.nan)
    v = win["V"] / v_t
    below = (v - np.where(np.isnan(v_qs), qs["V_over_V0_at_dp_c"], v_qs)) < -THRESHOLD
    stays = below & np.append(below[1:], True)
    first = int(np.argmax(stays)) if stays.any() else len(t)
    qd, qv = np.asarray(qs["dp"]), np.asarray(qs["V_over_V0"])
    slope_qs = np.polyfit(qd[qd < 0.7 * qs["dp_c"]], qv[qd < 0.7 * qs["dp_c"]], 1)[0]
    low = (t > HOLD_START) & (win["dp"] < 0.7 * qs["dp_c"]) & (np.arange(len(t)) < first)
    base = {"V_T_over_V0": v_t / qs["V0"], "dp_at_V_T": float(win["dp"][reference].mean()),
            "compliance_ratio": float(np.polyfit(win["dp"][low], v[low], 1)[0] / slope_qs)}
    if not stays.any():
        return {**base, "buckled": False, "dp_max": float(win["dp"].max())}
    t_b = t[first - 1]
    width = t[1] - t[0]
    before = (t > HOLD_START) & (t <= t_b)
    dp_fit = np.poly1d(np.polyfit(t[before], win["dp"][before], 2))
    resid = win["dp"][before] - dp_fit(t[before])
    return {**base, "buckled": True, "t_b": float(t_b), "dp_b": float(dp_fit(t_b)),
            "dp_b_range": [float(dp_fit(t_b - width)), float(dp_fit(t_b + width))],
            "dp_fit_residual_std": float(resid.std()),
            "V_over_V_T_before": float(v[first - 1]),
            "V_over_V_T_min_after": float(v[first:].min()), "V_over_V_T_end": float(v[-1])}


def plot(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    qs = result["quasi_static"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.plot(qs["dp"], qs["V_over_V0"], "k-", lw=2, label="quasi-static (athermal)")
    ax.axvline(qs["dp_c"], color="k", ls=":", label=f"athermal dp_c = {qs['dp_c']:.1f}")
    for i, run in enumerate(result["runs"]):
        w = run["windows"]
        c = f"C{i}"
        ax.plot(w["dp"], np.asarray(w["V"]) / (run["onset"]["V_T_over_V0"] * qs["V0"]), ".-", color=c, ms=3, lw=0.8,
                label=f"DPD, ramp {run['ramp']:g} tau, seed {run['seed']}")
        if run["onset"]["buckled"]:
            ax.axvline(run["onset"]["dp_b"], color=c, ls="--", lw=0.8)
        bx.plot(w["t"], np.asarray(w["V"]) / (run["onset"]["V_T_over_V0"] * qs["V0"]), color=c,
                lw=0.8)
    ax.set_xlabel("dp = p_out - p_in (k_BT / r_c^3)")
    ax.set_ylabel("V / V_T (DPD), V / V0 (quasi-static)")
    ax.legend(fontsize=7)
    ax.set_title("EMB buckling at k_BT = 1 (DPD) vs athermal")
    bx.set_xlabel("t (tau)")
    bx.set_ylabel("V / V_T")
    bx.set_title(f"window means ({result['window']:g} tau)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(CONFIG))
    ap.add_argument("--ramps", type=float, nargs="+", default=[10.0, 20.0, 40.0],
                    help="ramp durations (tau)")
    ap.add_argument("--seeds", type=int, default=1, help="runs per ramp (seeds 1..N)")
    ap.add_argument("--window", type=float, default=0.25, help="averaging window (tau)")
    ap.add_argument("--spontaneous-angle", type=float, default=None, metavar="THETA0",
                    help="one constant Kantor theta0 (rad) for every pair, as Mirheo takes "
                         "it (default: each pair's from the mesh)")
    ap.add_argument("--quick", action="store_true", help="one 4 tau ramp (a smoke run)")
    ap.add_argument("--out", default="out/emb_thermal_buckling")
    args = ap.parse_args(argv)
    ramps = [4.0] if args.quick else args.ramps
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = lambda m: print(m, flush=True)  # noqa: E731
    text = with_spontaneous_angle(Path(args.config).read_text(), args.spontaneous_angle)
    dt = load_config(args.config).run.dt
    qs = quasi_static(text, log=log)
    result = {"config": str(args.config), "spontaneous_angle": args.spontaneous_angle,
              "window": args.window, "threshold": THRESHOLD,
              "quasi_static": qs, "runs": []}
    for ramp in ramps:
        for seed in range(1, args.seeds + 1):
            name = f"ramp{ramp:g}_seed{seed}"
            h5 = (out / name).with_suffix(".h5")
            toml = (out / name).with_suffix(".toml")
            toml.write_text(variant(text, ramp, seed, dt, h5))
            steps = run_steps(ramp, dt)
            t0 = time.time()
            run_once(toml, h5, steps, log)
            obs = read_trajectory(h5)
            win = windows(obs, args.window)
            found = onset(win, qs)
            run = {"ramp": ramp, "seed": seed, "steps": steps, "wall_s": time.time() - t0,
                   "onset": found, "windows": {k: v.tolist() for k, v in win.items()},
                   "a_ww_rate": (A_END - 25.0) / ramp,
                   "T_shell": float(np.mean(obs["observables/temperature_shell"])),
                   "T_water": float(np.mean(obs["observables/temperature_water"])),
                   "T_gas": float(np.mean(obs["observables/temperature_gas"])),
                   "leaks_max": int(max(obs["leaks/gas_outside"].max(),
                                        obs["leaks/water_inside"].max())),
                   "leak_checks": int(len(obs["leaks/step"]))}
            if found["buckled"]:
                run["C"] = found["dp_b"] / qs["classical"]
                run["dp_b_over_athermal"] = found["dp_b"] / qs["dp_c"]
            result["runs"].append(run)
            log(f"{name}: {found}; C = {run.get('C')}")
            (out / "emb_thermal_buckling.json").write_text(json.dumps(jsonable(result),
                                                                      indent=1))
    plot(result, out / "emb_thermal_buckling.png")
    print("| ramp (tau) | seed | dp_b (range) | dp_b / athermal dp_c | C (S73) | V/V_T before"
          " -> min after | compliance / quasi-static | T shell, gas, water | leaks |")
    print("|---|---|---|---|---|---|---|---|---|")
    for run in result["runs"]:
        o = run["onset"]
        if not o["buckled"]:
            print(f"| {run['ramp']:g} | {run['seed']} | not buckled (dp up to "
                  f"{o['dp_max']:.1f}) | | | |")
            continue
        print(f"| {run['ramp']:g} | {run['seed']} | {o['dp_b']:.1f} ({o['dp_b_range'][0]:.1f}"
              f"-{o['dp_b_range'][1]:.1f}) | {run['dp_b_over_athermal']:.3f} | {run['C']:.3f}"
              f" | {o['V_over_V_T_before']:.3f} -> {o['V_over_V_T_min_after']:.3f} | "
              f"{o['compliance_ratio']:.3f} | "
              f"{run['T_shell']:.3f}, {run['T_gas']:.3f}, {run['T_water']:.3f} | "
              f"{run['leaks_max']} in {run['leak_checks']} checks |")
    print(f"athermal: dp_c = {qs['dp_c']:.2f}, C = {qs['C']:.4f}; classical "
          f"{qs['classical']:.2f}")


if __name__ == "__main__":
    main()
