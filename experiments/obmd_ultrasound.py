"""Ultrasound plane waves in DPD water through an open boundary (issue 18, S4.5).

The left OBMD buffer pushes with A (p_xx + dp sin 2 pi f t), the right one holds A p_xx
(`dpdjax.obmd`); the water is ``configs/obmd_water.toml``'s (a = 25, gamma = 4.64, k =
1, rho = 3) in a ``--length`` x 6 x 6 open region, dt = 0.01, float32. For each
frequency f:

1. the complex amplitudes at f of the density, pressure and velocity profiles in the
   region of interest, S(x) = (2 / N) sum_t s(x, t) e^{-i omega t} over a whole number
   of periods after ``--skip`` tau;
2. the fit of the density's S(x) = A e^{-kappa x} + B e^{kappa x}, kappa = alpha + i k:
   a wave travelling right and its reflection (the right buffer holds the pressure: it
   reflects, and its reflection reflects again at the driven buffer; any linear
   response at f has this form, so no steady cavity state needs to be waited for).
   The phase speed c = omega / k and the amplitude attenuation alpha;
3. against the isothermal speed of sound c_T = sqrt(dp/drho) from periodic boxes at
   rho = 3 -+ ``--drho`` (this script's runs), and the local ratio Re(p^ / rho^) = c^2
   of the same wave; alpha against the classical omega^2 eta_L / (2 rho c^3), which
   gives the longitudinal viscosity eta_L = 4/3 eta + zeta (eta = 0.847 +- 0.021,
   `dpdjax/data/rheology.json`): eta_L should not depend on f, and be above 4/3 eta.

Writes ``out/obmd_ultrasound/obmd_ultrasound.json`` and ``.png``. ``--quick``: two
frequencies, 6,000 steps each (a smoke run; not converged).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re

import numpy as np

from dpdjax.plotting import save_figure
from obmd_water import CONFIG, ROOT, block_mean, read, reference_viscosity, roi_bins, run_text

OUT = ROOT / "out" / "obmd_ultrasound"
SIDE = 6.0


def wave_config(h5: pathlib.Path, steps: int, length: float, dp: float, f: float,
                sample_every: int) -> str:
    text = CONFIG.read_text()
    text = re.sub(r"(?m)^box = \[.*\]", f"box = [{length}, {SIDE}, {SIDE}]", text)
    text = re.sub(r"(?m)^steps = \d+", f"steps = {steps}", text)
    text = re.sub(r'(?m)^dtype = ".*"', 'dtype = "float32"', text)
    text = re.sub(r"(?m)^sample_every = \d+", f"sample_every = {sample_every}", text)
    text = re.sub(r"(?m)^checkpoint_every = \d+", f"checkpoint_every = {steps}", text)
    text = re.sub(r'(?m)^path = ".*"', f'path = "{h5}"', text)
    return text.replace('type = "obmd"', f'type = "obmd"\nwave_amplitude = {dp}\n'
                                         f'wave_frequency = {f}')


def periodic_config(h5: pathlib.Path, steps: int, density: float) -> str:
    """A periodic 8^3 box of the same water at ``density`` (no [boundary])."""
    text = CONFIG.read_text()
    text = text[: text.index("[boundary]")] + f'[output]\npath = "{h5}"\n'
    text = re.sub(r"(?m)^box = \[.*\]", "box = [8.0, 8.0, 8.0]", text)
    text = re.sub(r"(?m)^steps = \d+", f"steps = {steps}", text)
    text = re.sub(r"(?m)^checkpoint_every = \d+", f"checkpoint_every = {steps}", text)
    return text.replace("[run]", f"[fluid]\nwater_density = {density}\n\n[run]")


def isothermal_speed(steps: int, drho: float, skip: float) -> dict:
    """c_T = sqrt(dp/drho) by the central difference of two periodic boxes."""
    p = {}
    for sign, name in ((-1, "minus"), (1, "plus")):
        rho = 3.0 + sign * drho
        h5 = run_text(f"eos_{name}", lambda h5: periodic_config(h5, steps, rho), steps, OUT)
        obs = read(h5)["obs"]
        p[name] = block_mean(obs["pressure_water"][obs["time"] > skip])
    slope = (p["plus"][0] - p["minus"][0]) / (2 * drho)
    slope_err = np.hypot(p["plus"][1], p["minus"][1]) / (2 * drho)
    c = float(np.sqrt(slope))
    return {"drho": drho, "pressure_minus": p["minus"], "pressure_plus": p["plus"],
            "dp_drho": [float(slope), float(slope_err)],
            "c_T": [c, float(0.5 * c * slope_err / slope)]}


def window(obs, f: float, skip: float):
    """``(mask, periods)``: the samples of the last whole periods of the drive after
    ``skip`` tau."""
    t, period = obs["time"], 1.0 / f
    periods = int((t[-1] - skip) / period)
    return t > t[-1] - periods * period + 1e-9, periods


def amplitudes(obs, keep, omega, key):
    """``[bins]`` complex amplitude at ``omega`` of ``profile_key`` over ``keep``."""
    t = obs["time"][keep]
    s = obs[f"profile_{key}"][keep]
    s = s - s.mean(0)
    return 2.0 / len(t) * (np.exp(-1j * omega * t) @ s)


def fit_waves(x, amp, omega, c0):
    """Least squares of ``amp(x) = A e^{-kappa x} + B e^{kappa x}`` (x from the region's
    start), kappa = alpha + i k; returns the fit, its residual and the standard errors
    (from the Jacobian, residual-scaled)."""
    from scipy.optimize import least_squares

    x = x - x[0]

    def model(q):
        kappa = q[4] + 1j * q[5]
        return (q[0] + 1j * q[1]) * np.exp(-kappa * x) + (q[2] + 1j * q[3]) * np.exp(kappa * x)

    def residual(q):
        r = model(q) - amp
        return np.concatenate([r.real, r.imag])

    q0 = np.array([amp[0].real, amp[0].imag, 0.0, 0.0, 0.0, omega / c0])
    sol = least_squares(residual, q0, x_scale="jac")
    dof = max(1, 2 * len(x) - 6)
    scale = np.sum(sol.fun ** 2) / dof
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * scale
    err = np.sqrt(np.diag(cov))
    return sol.x, err, model(sol.x), float(np.sqrt(scale))


def analyse_wave(data: dict, skip: float, eta: list, c_T: float) -> dict:
    obs, config = data["obs"], data["config"]
    b = config["boundary"]
    f = b["wave_frequency"]
    omega = 2 * np.pi * f
    t = obs["time"]
    keep, periods = window(obs, f, skip)
    x, roi = roi_bins(config)
    rho_hat = amplitudes(obs, keep, omega, "density")[roi]
    p_hat = amplitudes(obs, keep, omega, "pressure_xx")[roi]
    v_hat = amplitudes(obs, keep, omega, "velocity_x")[roi]
    q, err, model, noise = fit_waves(x[roi], rho_hat, omega, c_T)
    alpha, k = q[4], q[5]
    c = omega / k
    rho = config["fluid"]["water_density"]
    weight = np.abs(rho_hat) ** 2
    ratio = np.sum(weight * (p_hat / rho_hat).real) / np.sum(weight)
    eta_L = 2 * rho * c ** 3 * alpha / omega ** 2
    eta_L_err = eta_L * np.hypot(err[4] / abs(alpha) if alpha else np.inf, 3 * err[5] / k)
    forward, backward = np.hypot(q[0], q[1]), np.hypot(q[2], q[3])
    return {
        "f": f, "omega": omega, "dp": b["wave_amplitude"], "periods": periods,
        "wavelength": 2 * np.pi / k,
        "c": [float(c), float(c * err[5] / k)], "c_over_c_T": float(c / c_T),
        "alpha": [float(alpha), float(err[4])],
        "c_squared_local": float(ratio), "c_local_over_c_T": float(np.sqrt(max(ratio, 0)) / c_T),
        "eta_L": [float(eta_L), float(eta_L_err)],
        "eta_L_over_four_thirds_eta": float(eta_L / (4 / 3 * eta[0])),
        "forward_amplitude": float(forward), "reflected_amplitude": float(backward),
        "density_amplitude_max": float(np.abs(rho_hat).max()),
        "relative_density_amplitude_max": float(np.abs(rho_hat).max() / rho),
        "velocity_amplitude_max": float(np.abs(v_hat).max()),
        "fit_residual_rms": noise,
        "fit_residual_over_signal": float(noise / np.abs(rho_hat).mean()),
        "temperature_roi": block_mean(obs["temperature"][keep]),
        "bead_count_drift": float(obs["n_active"][keep][-len(t) // 8:].mean()
                                  / obs["n_active"][keep][: len(t) // 8].mean() - 1),
        "_profiles": {"x": x[roi].tolist(), "rho_hat": [rho_hat.real.tolist(),
                                                      rho_hat.imag.tolist()],
                      "model": [model.real.tolist(), model.imag.tolist()]},
    }


def plot(results: list, c_T: dict, eta: list, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    for i, r in enumerate(results):
        prof = r["_profiles"]
        xs = np.asarray(prof["x"])
        amp = np.asarray(prof["rho_hat"][0]) + 1j * np.asarray(prof["rho_hat"][1])
        fit = np.asarray(prof["model"][0]) + 1j * np.asarray(prof["model"][1])
        turn = np.exp(-0.5j * np.angle(np.sum(fit ** 2)))     # the phase of largest Re
        ax.plot(xs, (amp * turn).real, "o", ms=3, color=f"C{i}",
                label=f"f = {r['f']:g}, dp = {r['dp']:g}")
        ax.plot(xs, (fit * turn).real, "-", color=f"C{i}", lw=0.8)
    ax.set_xlabel(r"$x$ ($r_c$)")
    ax.set_ylabel(r"Re $\hat\rho(x) e^{-i\phi}$ (points) and the two-wave fit")
    ax.legend(fontsize=7)
    f = np.array([r["f"] for r in results])
    ax = axes[0, 1]
    ax.errorbar(f, [r["c"][0] for r in results], [r["c"][1] for r in results], fmt="o",
                label="phase speed $\\omega/k$")
    ax.plot(f, [np.sqrt(max(r["c_squared_local"], 0)) for r in results], "s",
            label=r"$\sqrt{\mathrm{Re}\,\hat p/\hat\rho}$ in the wave")
    ax.axhline(c_T["c_T"][0], color="k", ls="--", lw=0.8,
               label=f"$c_T$ = {c_T['c_T'][0]:.3f} (periodic $dp/d\\rho$)")
    ax.set_xlabel(r"$f$ ($\tau^{-1}$)")
    ax.set_ylabel(r"$c$ ($r_c/\tau$)")
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    ax.errorbar(f, [r["alpha"][0] for r in results], [r["alpha"][1] for r in results],
                fmt="o", label=r"fitted $\alpha$")
    ff = np.linspace(0, f.max() * 1.1, 100)
    c = c_T["c_T"][0]
    ax.plot(ff, (2 * np.pi * ff) ** 2 * (4 / 3 * eta[0]) / (2 * 3.0 * c ** 3), "k--",
            lw=0.8, label=r"$\omega^2 (4\eta/3) / (2\rho c^3)$ (no bulk viscosity)")
    ax.set_xlabel(r"$f$ ($\tau^{-1}$)")
    ax.set_ylabel(r"$\alpha$ ($r_c^{-1}$)")
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    ax.errorbar(f, [r["eta_L"][0] for r in results], [r["eta_L"][1] for r in results],
                fmt="o", label=r"$\eta_L = 2\rho c^3\alpha/\omega^2$")
    ax.axhline(4 / 3 * eta[0], color="k", ls="--", lw=0.8, label=r"$4\eta/3$")
    ax.set_xlabel(r"$f$ ($\tau^{-1}$)")
    ax.set_ylabel(r"$\eta_L$")
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--frequencies", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.4])
    p.add_argument("--dp", type=float, default=1.0, help="wave amplitude dp")
    p.add_argument("--length", type=float, default=60.0, help="open region L")
    p.add_argument("--steps", type=int, default=25000)
    p.add_argument("--skip", type=float, default=20.0, help="tau left out")
    p.add_argument("--eos-steps", type=int, default=6000)
    p.add_argument("--drho", type=float, default=0.15)
    args = p.parse_args(argv)
    if args.quick:
        args.frequencies, args.steps, args.eos_steps = [0.1, 0.4], 6000, 2000
    c_T = isothermal_speed(args.eos_steps, args.drho, skip=5.0)
    eta = reference_viscosity()
    results = []
    for f in args.frequencies:
        # >= 40 samples a period, a divisor of the chunk (100 steps)
        sample_every = max(k for k in (1, 2, 4, 5, 10, 20) if k <= 1.0 / (f * 40 * 0.01))
        # the buffer's load is spread over x_B = 7.5: a wave not much longer than that
        # is driven less (the drive's forward amplitude falls ~3x from f = 0.1 to 0.4
        # at a fixed dp), so dp grows with f above 0.1 to keep the signal
        dp = args.dp * max(1.0, f / 0.1)
        name = f"wave_f{f:g}_dp{dp:g}".replace(".", "p")
        h5 = run_text(name, lambda h5: wave_config(h5, args.steps, args.length, dp, f,
                                                   sample_every), args.steps, OUT)
        results.append(analyse_wave(read(h5), args.skip, eta, c_T["c_T"][0]))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "_profiles"}),
              flush=True)
    result = {"isothermal": c_T, "eta": eta, "length": args.length, "side": SIDE,
              "quick": args.quick, "waves": results}
    (OUT / "obmd_ultrasound.json").write_text(json.dumps(result, indent=1))
    plot(results, c_T, eta, OUT / "obmd_ultrasound.png")
    print(json.dumps({**result, "waves": [{k: v for k, v in r.items() if k != "_profiles"}
                                          for r in results]}, indent=1))


if __name__ == "__main__":
    main()
