"""An encapsulated microbubble in an ultrasound plane wave through an open box (issue 18).

The left OBMD buffer pushes with A (p_xx + dp sin 2 pi f t), the right one holds A p_xx
(`dpdjax.obmd`), as in ``experiments/obmd_ultrasound.py``, in the EMB unit set's water
(a = 25, the viscosity-matched gamma_ww = 108, `dpdjax.viscosity`). In the middle of a
``--length`` x 12 x 12 open region sits the Table S3 EMB (R_0 = 4, level 3) softened as
``configs/dynamic_emb_soft.toml`` (K_a and mu / 30, bending kept), gas inside, with
multiple time stepping (dt = 2e-3, 4 substeps). For each frequency f, two runs of the
same box, seed and drive:

1. **the EMB run**: the shell's volume V(t) and the water's and gas's pressures on its
   wall (`dpdjax.sampling.shell_sample`);
2. **the water twin** (no shell): the complex density amplitude rho^(x) at f across the
   region of interest, fitted by the two waves A e^{-kappa x} + B e^{kappa x}
   (`obmd_ultrasound.fit_waves`), gives the incident pressure amplitude at the EMB's
   centre, p^ = c^2 rho^(x_c), c = omega / k of the same fit.

Measured: the volume response H = (V^ / V_0) / p^ (amplitude and phase). Expected
(linear response, the quasi-static bubble): the volume follows the surface mean of the
incident pressure, p^ j_0(kR) (the mean-value property of a Helmholtz field on a
sphere: the wave is not long against the bubble, kR = 0.3-1.3), through the shell's
S71 stiffness K_s = 4 K_a / (3 R) plus the gas's bulk modulus K_g = rho_g dp/drho_g
(Groot-Warren, at the gas density), with the radial inertia M = rho_w R^2 / 3 and the
viscous damping B = 4 eta / 3 of a Rayleigh-Plesset equation:

    H = -j_0(kR) / (K_s + K_g - M omega^2 + i omega B).

For this shell (K_s ~ 4,900) the radial resonance is at omega_0 = (3 K / rho R^2)^{1/2}
~ 18 / tau: at f <= 0.2 the inertia changes |H| by < 1 % and the damping delays the
volume by < 0.01 rad, so the measured H tests S71 + K_g and the j_0 factor; the
dynamics would show only for a shell ~100x softer, whose resonance a DPD gas (as
compressible as the water) puts at kR ~ 1, where no Rayleigh-Plesset estimate holds.

Writes ``out/obmd_emb_wave/`` (HDF5 of each run, JSON, PNG). ``--quick``: one
frequency, 1,000 steps (a smoke run of the pipeline; nothing converged).
"""

from __future__ import annotations

import argparse
import json
import pathlib

import h5py
import numpy as np

from dpdjax.plotting import save_figure
from obmd_ultrasound import amplitudes, fit_waves
from obmd_water import ROOT, read, roi_bins, run_text

OUT = ROOT / "out" / "obmd_emb_wave"
SIDE = 12.0
AREA_MODULUS = 14746.3768          # Table S3 K_a (442391.3) / 30
SHEAR_MODULUS = 4915.4589          # Table S3 mu (147463.8) / 30


def config(h5: pathlib.Path, args, f: float, dp: float, with_emb: bool,
           gamma: float) -> str:
    lines = [f'[system]\nshell = "{"emb" if with_emb else "none"}"\n'
             f"box = [{args.length}, {SIDE}, {SIDE}]\nseed = {args.seed}\n"]
    if with_emb:
        lines.append(f"[shell]\nlevel = 3\narea_modulus = {AREA_MODULUS}\n"
                     f"shear_modulus = {SHEAR_MODULUS}\n")
    lines.append(f"[dpd]\nskin = 0.6\n[dpd.dissipative]\nwater_water = {gamma}\n")
    lines.append(f"[run]\nsteps = {args.steps}\ndt = {args.dt}\n"
                 f"substeps = {args.substeps if with_emb else 1}\n"
                 f'dtype = "float32"\nsample_every = {args.sample_every}\n'
                 f"frame_every = {args.steps // 5}\ncheckpoint_every = {args.steps}\n"
                 f"leak_every = {args.steps // 5}\n")
    lines.append(f'[boundary]\ntype = "obmd"\nbuffer = {args.buffer}\n'
                 f"wave_amplitude = {dp}\nwave_frequency = {f}\n"
                 f"wave_phase = {args.phase}\n")
    lines.append(f'[output]\npath = "{h5}"\nplot = false\n')
    return "\n".join(lines)


def window(obs, f: float, skip: float):
    """Whole periods of the drive after ``skip`` tau (the samples' mask)."""
    t = obs["time"]
    periods = int((t[-1] - skip) / (1.0 / f))
    return t > t[-1] - periods / f + 1e-9, periods


def shell_frames(h5: pathlib.Path) -> dict:
    with h5py.File(h5, "r") as f:
        shell = f["frames/shell_positions"][()].astype(float)
        leaks = {k: f["leaks"][k][()].tolist() for k in f["leaks"]} if "leaks" in f else {}
    centre = shell.mean(1)
    return {"centre_x": centre[:, 0].tolist(), "drift": (centre[-1] - centre[0]).tolist(),
            "leaks": leaks}


def gas_modulus(density: float) -> float:
    """``rho dp/drho`` of the Groot-Warren equation of state at a = 25 (the gas's)."""
    from dpdjax.protocols import eos_pressure

    h = 1e-4
    return float(density * (eos_pressure(25.0, density + h) - eos_pressure(25.0, density - h))
                 / (2 * h))


def analyse(emb: dict, twin: dict, frames: dict, f: float, skip: float, eta: float,
            n_gas: int) -> dict:
    omega = 2 * np.pi * f
    obs = emb["obs"]
    keep, periods = window(obs, f, skip)
    volume = obs["volume"][keep]
    v0, a0 = float(volume.mean()), float(obs["area"][keep].mean())
    t = obs["time"][keep]
    phasor = np.exp(-1j * omega * t)
    x_hat = 2.0 / len(t) * phasor @ (volume / v0 - 1.0)
    # its error: the same projection at neighbouring frequencies orthogonal to the
    # drive's over the window (whole periods: omega (periods + j) / periods, j != 0)
    off = [2.0 / len(t) * np.exp(-1j * omega * (periods + j) / periods * t)
           @ (volume / v0 - 1.0) for j in (-3, -2, 2, 3, 4, 5) if periods + j > 0]
    x_err = float(np.sqrt(np.mean(np.abs(off) ** 2) / 2))
    wall = {k: 2.0 / len(t) * phasor @ (obs[k][keep] - obs[k][keep].mean())
            for k in ("pressure_outside", "pressure_inside")}
    # the incident wave at the EMB's centre, from the twin
    tobs = twin["obs"]
    tkeep, _ = window(tobs, f, skip)
    x, roi = roi_bins(twin["config"])
    rho_hat = amplitudes(tobs, tkeep, omega, "density")[roi]
    q, err, _, noise = fit_waves(x[roi], rho_hat, omega, 4.0)
    kappa = q[4] + 1j * q[5]
    xc = float(np.mean(frames["centre_x"]))
    s = xc - x[roi][0]
    rho_c = (q[0] + 1j * q[1]) * np.exp(-kappa * s) + (q[2] + 1j * q[3]) * np.exp(kappa * s)
    k = float(q[5])
    c = omega / k
    p_hat = c * c * rho_c
    # the linear-response estimate
    radius = 3.0 * v0 / a0
    k_shell = 4.0 * AREA_MODULUS / (3.0 * radius)
    rho_gas = n_gas / v0
    k_gas = gas_modulus(rho_gas)
    kr = k * radius
    j0 = np.sin(kr) / kr
    mass = 3.0 * radius ** 2 / 3.0
    damping = 4.0 * eta / 3.0
    stiffness = k_shell + k_gas
    predicted = -j0 / (stiffness - mass * omega ** 2 + 1j * omega * damping)
    measured = x_hat / p_hat
    p_err = abs(p_hat) * float(np.hypot(noise / abs(rho_c) / np.sqrt(len(x[roi]) / 6),
                                       2 * err[5] / k))
    rel_err = float(np.hypot(x_err / abs(x_hat), p_err / abs(p_hat)))
    return {
        "f": f, "omega": omega, "periods": periods, "kR": kr, "j0_kR": float(j0),
        "V0": v0, "R": radius, "K_shell": k_shell, "gas_density": rho_gas, "K_gas": k_gas,
        "c_twin": float(c), "centre_x": xc,
        "p_hat_centre": [float(p_hat.real), float(p_hat.imag)],
        "p_amplitude_centre": float(abs(p_hat)), "p_amplitude_err": p_err,
        "volume_amplitude": float(abs(x_hat)), "volume_amplitude_err": x_err,
        "H_measured": [float(measured.real), float(measured.imag)],
        "H_predicted": [float(predicted.real), float(predicted.imag)],
        "gain_measured": float(abs(measured) * stiffness),
        "gain_predicted": float(abs(predicted) * stiffness),
        "gain_relative_err": rel_err,
        "ratio_measured_over_predicted": float(abs(measured) / abs(predicted)),
        "phase_measured": float(np.angle(-measured)),
        "phase_predicted": float(np.angle(-predicted)),
        "phase_err": float(rel_err),
        "static_S71_only": float(j0 * k_shell / stiffness),
        "wall_outside_amplitude": float(abs(wall["pressure_outside"])),
        "wall_inside_amplitude": float(abs(wall["pressure_inside"])),
        "wall_outside_over_incident": float(abs(wall["pressure_outside"]) / abs(p_hat)),
        "twin_fit_residual_over_signal": float(noise / np.abs(rho_hat).mean()),
        "density_roi_twin": float(tobs["density_roi"][tkeep].mean()),
        "temperature_roi_emb": float(obs["temperature"][keep].mean()),
        "drift": frames["drift"], "leaks": frames["leaks"],
        "_series": {"t": t[:: max(1, len(t) // 2000)].tolist(),
                    "x": (volume / v0 - 1.0)[:: max(1, len(t) // 2000)].tolist()},
    }


def plot(results: list, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for i, r in enumerate(results):
        s = r["_series"]
        t = np.asarray(s["t"])
        p = r["p_hat_centre"][0] + 1j * r["p_hat_centre"][1]
        h = r["H_predicted"][0] + 1j * r["H_predicted"][1]
        axes[0].plot(t, np.asarray(s["x"]) * 1e3, lw=0.5, color=f"C{i}", alpha=0.6,
                     label=f"f = {r['f']:g}")
        axes[0].plot(t, 1e3 * (h * p * np.exp(1j * r["omega"] * t)).real, "k-", lw=0.8)
    axes[0].set_xlabel(r"time ($\tau$)")
    axes[0].set_ylabel(r"$\delta V / V_0$ ($10^{-3}$): run, and prediction (black)")
    axes[0].legend(fontsize=7)
    f = np.array([r["f"] for r in results])
    gain = np.array([r["gain_measured"] for r in results])
    gerr = gain * np.array([r["gain_relative_err"] for r in results])
    axes[1].errorbar(f, gain, gerr, fmt="o", label=r"measured $|H| (K_s + K_g)$")
    ff = np.linspace(0.01, f.max() * 1.1, 100)
    for r in results[:1]:
        radius = r["R"]
        kk = 2 * np.pi * ff / r["c_twin"] * radius
        axes[1].plot(ff, np.sin(kk) / kk, "k--", lw=0.8,
                     label=r"$j_0(kR)$ (S71 + gas, quasi-static)")
        axes[1].axhline(r["K_shell"] / (r["K_shell"] + r["K_gas"]), color="0.6", lw=0.8,
                        ls=":", label=r"$K_s/(K_s+K_g)$: a shell of S71 alone")
    axes[1].set_xlabel(r"$f$ ($\tau^{-1}$)")
    axes[1].set_ylabel("volume response relative to the static shell + gas")
    axes[1].legend(fontsize=7)
    axes[2].errorbar(f, [r["phase_measured"] for r in results],
                     [r["phase_err"] for r in results], fmt="o", label="measured")
    axes[2].plot(f, [r["phase_predicted"] for r in results], "k_", ms=12,
                 label="Rayleigh-Plesset estimate")
    axes[2].axhline(0.0, color="0.6", lw=0.8)
    axes[2].set_xlabel(r"$f$ ($\tau^{-1}$)")
    axes[2].set_ylabel(r"lag of $-\delta V$ behind $\hat p$ (rad)")
    axes[2].legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--frequencies", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    p.add_argument("--dp", type=float, default=5.0, help="wave amplitude dp at f <= 0.1")
    p.add_argument("--length", type=float, default=32.0, help="open region L")
    p.add_argument("--buffer", type=float, default=7.5)
    p.add_argument("--steps", type=int, default=25000)
    p.add_argument("--dt", type=float, default=2e-3)
    p.add_argument("--substeps", type=int, default=4)
    p.add_argument("--sample-every", type=int, default=20)
    p.add_argument("--skip", type=float, default=10.0, help="tau left out")
    p.add_argument("--seed", type=int, default=5)
    p.add_argument("--phase", type=float, default=np.pi / 2,
                   help="wave_phase: pi/2 drives without a net impulse (no drift)")
    args = p.parse_args(argv)
    if args.quick:
        args.frequencies, args.steps, args.skip, args.dp = [1.0], 1000, 0.0, 1.0
    from dpdjax import viscosity

    water = viscosity.phase_frictions("emb")[0]
    gamma, eta = float(water.gamma), float(water.eta_model)
    results = []
    for f in args.frequencies:
        # as obmd_ultrasound: the load is spread over the buffer, which drives a shorter
        # wave less, so dp grows with f above 0.1 (doubled at 0.2, no more)
        dp = args.dp * max(1.0, min(f, 0.2) / 0.1)
        tag = f"f{f:g}_dp{dp:g}".replace(".", "p")
        runs = {}
        for name, with_emb in (("emb", True), ("twin", False)):
            runs[name] = run_text(f"{name}_{tag}", lambda h5: config(
                h5, args, f, dp, with_emb, gamma), args.steps, OUT)
        with h5py.File(runs["emb"], "r") as fh:
            names = [s.decode() for s in fh.attrs["species_names"]]
            n_gas = int(np.sum(fh["particles/species"][()] == names.index("gas")))
        r = analyse(read(runs["emb"]), read(runs["twin"]), shell_frames(runs["emb"]), f,
                    args.skip, eta, n_gas)
        r["dp"] = dp
        results.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "_series"}), flush=True)
    result = {"settings": vars(args), "gamma_ww": gamma, "eta_water": eta,
              "waves": results}
    (OUT / "obmd_emb_wave.json").write_text(json.dumps(result, indent=1))
    plot(results, OUT / "obmd_emb_wave.png")
    print(json.dumps([{k: v for k, v in r.items() if k != "_series"} for r in results],
                     indent=1))


if __name__ == "__main__":
    main()
