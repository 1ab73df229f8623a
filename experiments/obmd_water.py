"""Open boundaries (OBMD, SI S4.5) in pure DPD water: at rest, and in shear flow.

Reproduces the two pure-water checks of issue 18 with ``configs/obmd_water.toml``
(27 x 8 x 8 open region, Table S2 buffers x_B = 7.5, alpha_B = 0.6, tau_B = 10 dt; water
a = 25, gamma = 4.64, k = 1, float64), each run a ``dpdjax run`` subprocess:

1. **rest**, p_xx from the equation of state (23.62): over the run after ``--skip`` tau,
   the region of interest's density profile against rho = 3, its k_BT, its virial
   p_xx against the imposed one, the drift of the bead count, the USHER failures; and
   the float64 restart: the 20,000-step run equals 19,000 steps + a restart + 1,000,
   bit for bit;
2. **shear**, P_yx on the buffers (+e_y right, -e_y left) in a shorter open region
   (``--shear-length``, default 21: momentum diffuses across it in L^2 / (pi^2 nu) =
   160 tau, against 260 tau at 27): the linear v_y(x) in the region of interest,
   eta = P_yx / (dv_y/dx) against the periodic measurement of the same fluid
   (`dpdjax/data/rheology.json`: Green-Kubo and Poiseuille, eta = 0.847 +- 0.021), and
   the region's virial shear stress against P_yx.

Writes ``out/obmd_water/obmd_water.json`` and ``.png``. ``--quick``: 4,000 steps each,
no restart check (a smoke run; the numbers are not converged).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import subprocess
import sys

import h5py
import numpy as np

from dpdjax.plotting import save_figure

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "obmd_water.toml"
OUT = ROOT / "out" / "obmd_water"
# the periodic reference of this fluid (a = 25, gamma = 4.64, k = 1), docs/rheology.md
REFERENCE = {"a": 25.0, "gamma": 4.64, "k": 1.0}


def config_text(path: pathlib.Path, steps: int, p_yx: float = 0.0,
                length: float | None = None) -> str:
    text = CONFIG.read_text()
    if length is not None:
        text = re.sub(r"(?m)^box = \[[0-9.]+,", f"box = [{length},", text)
    text = re.sub(r"(?m)^steps = \d+", f"steps = {steps}", text)
    text = re.sub(r'(?m)^path = ".*"', f'path = "{path}"', text)
    return text.replace('type = "obmd"', f'type = "obmd"\np_yx = {p_yx}')


def run(name: str, steps: int, p_yx: float = 0.0, extra=(), reuse=True,
        length: float | None = None) -> pathlib.Path:
    """``dpdjax run`` of the config variant ``name`` (reused when its file is complete)."""
    return run_text(name, lambda h5: config_text(h5, steps, p_yx, length), steps, OUT,
                    extra, reuse)


def run_text(name: str, text, steps: int, out: pathlib.Path, extra=(), reuse=True
             ) -> pathlib.Path:
    """``dpdjax run`` of ``text(h5_path)`` as ``out/name.toml``; the run is reused when
    its HDF5 file reached ``steps`` (and no ``extra`` arguments are given)."""
    out.mkdir(parents=True, exist_ok=True)
    h5 = out / f"{name}.h5"
    toml = out / f"{name}.toml"
    toml.write_text(text(h5))
    if reuse and h5.exists() and not extra:
        with h5py.File(h5, "r") as f:
            done = len(f["observables/step"]) and int(f["observables/step"][-1]) >= steps
        if done:
            return h5
    cmd = [sys.executable, "-m", "dpdjax", "run", str(toml)]
    cmd += list(extra) if extra else ["--force"]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)
    return h5


def read(h5: pathlib.Path) -> dict:
    with h5py.File(h5, "r") as f:
        obs = {k: f["observables"][k][()] for k in f["observables"]}
        config = json.loads(f.attrs["config_json"])
    return {"obs": obs, "config": config}


def block_mean(x, blocks: int = 10):
    x = np.asarray(x, float)
    n = len(x) // blocks * blocks
    means = x[:n].reshape(blocks, -1).mean(1)
    return float(means.mean()), float(means.std(ddof=1) / np.sqrt(blocks))


def roi_bins(config) -> tuple[np.ndarray, np.ndarray]:
    b = config["boundary"]
    length = float(config["system"]["box"][0])
    x = (np.arange(b["bins"]) + 0.5) * length / b["bins"]
    return x, (x > b["buffer"] + 1.0) & (x < length - b["buffer"] - 1.0)


def analyse_rest(data: dict, skip: float) -> dict:
    obs, config = data["obs"], data["config"]
    keep = obs["time"] > skip
    x, roi = roi_bins(config)
    rho = config["fluid"]["water_density"]
    profile = obs["profile_density"][keep].mean(0)
    p_xx = config["boundary"]["p_xx"]
    n = obs["n_active"][keep].astype(float)
    quarter = max(1, len(n) // 4)
    out = {
        "skip_tau": skip, "samples": int(keep.sum()),
        "density_roi": block_mean(obs["density_roi"][keep]),
        "density_profile_max_deviation": float(np.max(np.abs(profile[roi] / rho - 1))),
        "temperature_roi": block_mean(obs["temperature"][keep]),
        "pressure_xx_roi": block_mean(obs["pressure_xx"][keep]),
        "pressure_roi": block_mean(obs["pressure_water"][keep]),
        "p_xx_imposed": p_xx,
        "bead_count_first_quarter": float(n[:quarter].mean()),
        "bead_count_last_quarter": float(n[-quarter:].mean()),
        "inserted": [int(obs["inserted_left"][-1]), int(obs["inserted_right"][-1])],
        "deleted": [int(obs["deleted_left"][-1]), int(obs["deleted_right"][-1])],
        "usher_failures": [int(obs["failed_left"][-1]), int(obs["failed_right"][-1])],
        "clipped": [int(obs["clipped_left"][-1]), int(obs["clipped_right"][-1])],
    }
    out["bead_count_drift"] = (out["bead_count_last_quarter"]
                               / out["bead_count_first_quarter"] - 1)
    out["pressure_xx_relative_error"] = out["pressure_xx_roi"][0] / p_xx - 1
    return out


def analyse_shear(data: dict, skip: float) -> dict:
    obs, config = data["obs"], data["config"]
    keep = obs["time"] > skip
    x, roi = roi_bins(config)
    p_yx = config["boundary"]["p_yx"]
    v = obs["profile_velocity_y"][keep][:, roi]
    blocks = 8
    n = len(v) // blocks * blocks
    slopes = [np.polyfit(x[roi], block.mean(0), 1)[0]
              for block in v[:n].reshape(blocks, -1, v.shape[1])]
    rate, rate_err = float(np.mean(slopes)), float(np.std(slopes, ddof=1) / np.sqrt(blocks))
    line = np.polyfit(x[roi], v.mean(0), 1)
    residual = v.mean(0) - np.polyval(line, x[roi])
    eta = p_yx / rate
    ref = reference_viscosity()
    approach = relaxation_fit(obs, x, roi)
    eta_fit = p_yx / approach["rate_infinite"][0]
    return {
        "skip_tau": skip, "samples": int(keep.sum()), "p_yx": p_yx,
        "shear_rate": [rate, rate_err], "eta": [eta, eta * rate_err / rate],
        "eta_reference": ref, "eta_relative_error": eta / ref[0] - 1,
        "approach": approach,
        "eta_from_approach": [eta_fit, eta_fit * approach["rate_infinite"][1]
                              / approach["rate_infinite"][0]],
        "eta_from_approach_relative_error": eta_fit / ref[0] - 1,
        "profile_rms_residual": float(np.sqrt(np.mean(residual ** 2))),
        "stress_xy_roi": block_mean(obs["stress_xy"][keep]),
        "temperature_roi": block_mean(obs["temperature"][keep]),
        "density_roi": block_mean(obs["density_roi"][keep]),
        "slope_first_half_second_half": [
            float(np.polyfit(x[roi], v[: len(v) // 2].mean(0), 1)[0]),
            float(np.polyfit(x[roi], v[len(v) // 2:].mean(0), 1)[0])],
    }


def relaxation_fit(obs, x, roi, window: float = 50.0) -> dict:
    """The shear rate of ``window``-tau blocks, fitted by ``r(t) = r_inf (1 - c e^{-t /
    T})`` (the slowest momentum-diffusion mode of the open box, started at rest): the
    steady rate without waiting ~5 T."""
    from scipy.optimize import curve_fit

    t = obs["time"]
    centres, rates = [], []
    for start in np.arange(0.0, t[-1] - window + 1e-9, window):
        k = (t > start) & (t <= start + window)
        centres.append(start + window / 2)
        rates.append(np.polyfit(x[roi], obs["profile_velocity_y"][k][:, roi].mean(0), 1)[0])
    centres, rates = np.asarray(centres), np.asarray(rates)

    def model(time, r_inf, c, relax):
        return r_inf * (1 - c * np.exp(-time / relax))

    (r_inf, c, relax), cov = curve_fit(model, centres, rates, p0=(rates[-1], 1.0, 150.0))
    residual = rates - model(centres, r_inf, c, relax)
    return {"window_tau": window, "times": centres.tolist(), "rates": rates.tolist(),
            "rate_infinite": [float(r_inf), float(np.sqrt(cov[0, 0]))],
            "relaxation_time": [float(relax), float(np.sqrt(cov[2, 2]))],
            "residual_rms": float(np.sqrt(np.mean(residual ** 2)))}


def reference_viscosity() -> list[float]:
    table = json.loads((ROOT / "dpdjax" / "data" / "rheology.json").read_text())
    for p in table["points"]:
        if all(abs(p[k] - REFERENCE[k]) < 1e-9 for k in REFERENCE):
            return [p["eta"], p["eta_error"]]
    raise LookupError(f"no rheology.json point {REFERENCE}")


def restart_check(steps: int) -> dict:
    """The straight run's final checkpoint against 'steps - 1000, restart, 1000'."""
    straight = OUT / "rest.ckpt.h5"
    done = OUT / "rest_restart.ckpt.h5"
    if not (done.exists() and int(h5py.File(done, "r").attrs["step"]) == steps):
        run("rest_restart", steps - 1000, reuse=False,
            extra=["--force", "--steps", str(steps - 1000)])
        run("rest_restart", steps, reuse=False, extra=["--restart", str(done)])
    with h5py.File(straight, "r") as a, h5py.File(OUT / "rest_restart.ckpt.h5", "r") as b:
        same = {k: bool(np.array_equal(a[k][()], b[k][()]))
                for k in ("positions", "velocities", "forces", "open/counters",
                          "open/momentum")}
        step = [int(a.attrs["step"]), int(b.attrs["step"])]
        n = int(a["positions"].shape[0])
    return {"bit_identical": same, "steps": step, "slots": n}


def plot(rest: dict, shear: dict, rest_data: dict, shear_data: dict, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 10.5))
    for data, res, col in ((rest_data, rest, 0), (shear_data, shear, 1)):
        obs, config = data["obs"], data["config"]
        keep = obs["time"] > res["skip_tau"]
        x, roi = roi_bins(config)
        b = config["boundary"]
        length = float(config["system"]["box"][0])
        ax = axes[0, col]
        ax.plot(x, obs["profile_density"][keep].mean(0), "o-", ms=3, label=r"$\rho(x)$")
        ax.axhline(config["fluid"]["water_density"], ls="--", color="k", lw=0.8)
        ax.set_ylabel(r"$\rho$ ($r_c^{-3}$)")
        ax2 = ax.twinx()
        ax2.plot(x, obs["profile_pressure_xx"][keep].mean(0), "s-", ms=3, color="C3",
                 label=r"$p_{xx}(x)$")
        ax2.axhline(b["p_xx"], ls="--", color="C3", lw=0.8)
        ax2.set_ylabel(r"$p_{xx}$", color="C3")
        for edge in (b["buffer"], length - b["buffer"]):
            ax.axvline(edge, color="grey", lw=0.6)
        ax.set_title(("rest" if col == 0 else f"shear, $P_{{yx}}$ = {b['p_yx']:g}")
                     + f": means after {res['skip_tau']:g} $\\tau$", fontsize=9)
        ax.set_xlabel(r"$x$ ($r_c$)")
    obs = shear_data["obs"]
    keep = obs["time"] > shear["skip_tau"]
    x, roi = roi_bins(shear_data["config"])
    ax = axes[1, 1]
    v = obs["profile_velocity_y"][keep].mean(0)
    ax.plot(x, v, "o", ms=3, label=r"$v_y(x)$")
    rate = shear["shear_rate"][0]
    line = np.polyfit(x[roi], v[roi], 1)
    ax.plot(x[roi], np.polyval(line, x[roi]), "-", color="C3",
            label=f"fit: $\\dot\\gamma$ = {rate:.4f}, $\\eta$ = {shear['eta'][0]:.3f} "
                  f"$\\pm$ {shear['eta'][1]:.3f}\n(periodic: {shear['eta_reference'][0]:.3f}"
                  f" $\\pm$ {shear['eta_reference'][1]:.3f})")
    ax.set_xlabel(r"$x$ ($r_c$)")
    ax.set_ylabel(r"$v_y$ ($r_c/\tau$)")
    ax.legend(fontsize=7)
    obs = rest_data["obs"]
    ax = axes[1, 0]
    ax.plot(obs["time"], obs["n_active"], lw=0.8, label="beads in [0, L)")
    ax.plot(obs["time"], obs["count_roi"], lw=0.8, label="region of interest")
    ax.set_xlabel(r"time ($\tau$)")
    ax.set_ylabel("beads")
    ax.set_title(f"rest: count drift {100 * rest['bead_count_drift']:+.2f} %, "
                 f"$p_{{xx}}$ {rest['pressure_xx_roi'][0]:.2f} vs {rest['p_xx_imposed']:.2f},"
                 f" $k_BT$ {rest['temperature_roi'][0]:.3f}", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[2, 1]
    ap = shear["approach"]
    times = np.asarray(ap["times"])
    r_inf, _ = ap["rate_infinite"]
    relax, _ = ap["relaxation_time"]
    ax.plot(times, ap["rates"], "o", ms=4, label=f"shear rate per {ap['window_tau']:g} $\\tau$")
    ax.axhline(r_inf, color="C3", lw=0.8,
               label=f"fit $r_\\infty$ = {r_inf:.4f}, relaxation {relax:.0f} $\\tau$: "
                     f"$\\eta$ = {shear['eta_from_approach'][0]:.3f} $\\pm$ "
                     f"{shear['eta_from_approach'][1]:.3f}")
    ax.axhline(shear["p_yx"] / shear["eta_reference"][0], color="k", ls="--", lw=0.8,
               label=r"$P_{yx}/\eta_{periodic}$")
    ax.set_xlabel(r"time ($\tau$)")
    ax.set_ylabel(r"$dv_y/dx$ ($\tau^{-1}$)")
    ax.legend(fontsize=7)
    axes[2, 0].axis("off")
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--steps", type=int, default=20000, help="steps of the rest run")
    p.add_argument("--shear-steps", type=int, default=70000)
    p.add_argument("--shear-length", type=float, default=21.0)
    p.add_argument("--skip", type=float, default=50.0, help="tau left out (rest)")
    p.add_argument("--shear-skip", type=float, default=450.0, help="tau left out (shear)")
    p.add_argument("--p-yx", type=float, default=0.1)
    args = p.parse_args(argv)
    if args.quick:
        args.steps = args.shear_steps = 4000
        args.skip = args.shear_skip = 10.0
    rest_h5 = run("rest", args.steps)
    shear_h5 = run(f"shear_{args.p_yx:g}".replace(".", "p"), args.shear_steps, p_yx=args.p_yx,
                   length=args.shear_length)
    rest_data, shear_data = read(rest_h5), read(shear_h5)
    result = {"rest": analyse_rest(rest_data, args.skip),
              "shear": analyse_shear(shear_data, args.shear_skip),
              "quick": args.quick}
    if not args.quick:
        result["restart"] = restart_check(args.steps)
    (OUT / "obmd_water.json").write_text(json.dumps(result, indent=1))
    plot(result["rest"], result["shear"], rest_data, shear_data, OUT / "obmd_water.png")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
