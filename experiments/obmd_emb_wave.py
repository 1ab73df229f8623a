"""An encapsulated microbubble in an ultrasound plane wave through an open box (issue 18).

The left OBMD buffer pushes with A (p_xx + dp sin(2 pi f t + pi/2)), the right one holds
A p_xx (`dpdjax.obmd`; the phase pi/2 gives the drive no net impulse, so the open
region's fluid does not drift past the bubble), in the EMB unit set's water (a = 25,
the viscosity-matched gamma_ww = 108, `dpdjax.viscosity`). In the middle of a
``--length`` x 12 x 12 open region sits the Table S3 EMB (R_0 = 4, level 3) softened as
``configs/dynamic_emb_soft.toml`` (K_a and mu / 30, bending kept), gas inside, with
multiple time stepping (dt = 2e-3, 4 substeps). For each frequency f, two runs of the
same box, seed and drive:

1. **the EMB run**: the shell's volume V(t) and the water's and the gas's pressures on
   its wall (the conservative pair forces, `dpdjax.sampling.shell_sample`: without the
   random force's noise, and without the friction's normal stress, which docs/obmd.md
   finds shifts the phase at f = 0.2);
2. **the water twin** (no shell): the density amplitude rho^(x) at f across the region
   of interest, fitted by the two waves A e^{-kappa x} + B e^{kappa x}
   (`obmd_ultrasound.fit_waves`), gives the wave a bubble-free box carries at the
   EMB's centre, p^ = c^2 rho^(x_c), c = omega / k of the fit.

The complex amplitudes at f (lock-in over whole periods) give:

* the shell's stiffness -(p^_out - p^_in) / x^ (x = dV / V_0) against S71's
  K_s = 4 K_a / (3 R), R = 3 V_0 / A_0;
* the gas's -p^_in / x^ against K_g = rho_g dp/drho_g of the measured equation of state;
* the bubble's -p^_out / x^ against K_s + K_g, and the phase of each (the lag of the
  compression behind the pressure; expected ~ omega 4 eta / (3 K) < 0.01 rad);
* the response to the twin's wave, x^ / p^_inc, against the free-field linear response
  of a Rayleigh-Plesset equation (the radial inertia as the monopole impedance, with
  its radiation damping; the viscous normal stress; the twin's density and c; the
  surface mean j_0(kR) of the incident wave over the sphere):

      H = -j_0(kR) / (K_s + K_g + i omega 4 eta / 3 + rho_w c (ikR / (1 + ikR)) i omega R / 3),

  whose small-kR limit is -1 / (K_s + K_g - rho_w R^2 omega^2 / 3 + i omega 4 eta / 3).
  For this shell the radial resonance is at omega_0 ~ 18 / tau, so at f <= 0.2 the
  inertia changes |H| by < 1 %.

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
from obmd_gv_shear import shape_series
from obmd_ultrasound import amplitudes, fit_waves, window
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


def gas_modulus(density: float) -> float:
    """``rho dp/drho`` of the gas (a = 25, k_BT = 1) at ``density``: p = rho + alpha a
    rho^2 with dpdjax's measured alpha (`dpdjax.config.boundary.WATER_EOS_ALPHA`, the
    equation of state that puts 23.62 at rho = 3)."""
    from dpdjax.config.boundary import WATER_EOS_ALPHA

    return float(density + 2.0 * WATER_EOS_ALPHA * 25.0 * density ** 2)


def lock_in(t, series, omega: float, periods: int) -> tuple[complex, float]:
    """The complex amplitude at ``omega`` of ``series`` over a window of whole periods,
    ``(2 / N) sum (s - mean) e^{-i omega t}``, and its standard error: the rms of the same
    projection at the neighbouring frequencies that are orthogonal to ``omega`` over the
    window (``omega (periods + j) / periods``, j = -3, -2, 2..5), per component."""
    s = np.asarray(series, float) - np.mean(series)
    amp = 2.0 / len(t) * np.exp(-1j * omega * t) @ s
    off = [2.0 / len(t) * np.exp(-1j * omega * (periods + j) / periods * t) @ s
           for j in (-3, -2, 2, 3, 4, 5) if periods + j > 0]
    return complex(amp), float(np.sqrt(np.mean(np.abs(off) ** 2) / 2))


def ratio(a: complex, a_err: float, b: complex, b_err: float) -> tuple[complex, float]:
    """``a / b`` and its relative error (first order)."""
    return a / b, float(np.hypot(a_err / abs(a), b_err / abs(b)))


def incident_pressure(twin: dict, f: float, skip: float, x_c: float) -> dict:
    """The water twin's wave at ``x_c``: the two-wave fit of its density amplitude
    across the region of interest, p^ = c^2 rho^(x_c) with c = omega / k of the fit."""
    omega = 2 * np.pi * f
    obs = twin["obs"]
    keep, _ = window(obs, f, skip)
    x, roi = roi_bins(twin["config"])
    rho_hat = amplitudes(obs, keep, omega, "density")[roi]
    q, err, _, noise = fit_waves(x[roi], rho_hat, omega, 4.0)
    kappa, s = q[4] + 1j * q[5], x_c - x[roi][0]
    rho_c = (q[0] + 1j * q[1]) * np.exp(-kappa * s) + (q[2] + 1j * q[3]) * np.exp(kappa * s)
    k = float(q[5])
    c = omega / k
    p_hat = c * c * rho_c
    # the fit's residual per bin, over the ~ bins / 6 independent values it rests on
    p_err = abs(p_hat) * float(np.hypot(noise / abs(rho_c) / np.sqrt(roi.sum() / 6),
                                       2 * err[5] / k))
    return {"p_hat": complex(p_hat), "p_err": p_err, "k": k, "c": float(c),
            "density": float(obs["density_roi"][keep].mean()),
            "fit_residual_over_signal": float(noise / np.abs(rho_hat).mean())}


def analyse(emb: dict, twin: dict, frames: dict, f: float, skip: float, eta: float,
            n_gas: int) -> dict:
    omega = 2 * np.pi * f
    obs = emb["obs"]
    keep, periods = window(obs, f, skip)
    t = obs["time"][keep]
    v0, a0 = float(obs["volume"][keep].mean()), float(obs["area"][keep].mean())
    x_hat, x_err = lock_in(t, obs["volume"][keep] / v0, omega, periods)
    p_out, p_out_err = lock_in(t, obs["pressure_outside_conservative"][keep], omega, periods)
    p_in, p_in_err = lock_in(t, obs["pressure_inside_conservative"][keep], omega, periods)
    # 1. the bubble against the pressures on its wall: S71 for the shell, the EOS for
    #    the gas (the conservative wall pressures: the viscous normal stress they leave
    #    out is 4 eta omega |x| / 3 ~ 1e-3 of the load here)
    radius = 3.0 * v0 / a0
    k_s71 = 4.0 * AREA_MODULUS / (3.0 * radius)
    rho_gas = n_gas / v0
    k_eos = gas_modulus(rho_gas)
    shell, shell_err = ratio(-(p_out - p_in), np.hypot(p_out_err, p_in_err), x_hat, x_err)
    bubble, bubble_err = ratio(-p_out, p_out_err, x_hat, x_err)
    gas, gas_err = ratio(-p_in, p_in_err, x_hat, x_err)
    # 2. against the wave that a pure-water twin carries at the EMB's centre, with a
    #    Rayleigh-Plesset estimate of the free-field response
    x_c = float(np.mean(np.asarray(frames["centre"])[:, 0]))
    inc = incident_pressure(twin, f, skip, x_c)
    kr = inc["k"] * radius
    j0 = np.sin(kr) / kr
    rho_w, c = inc["density"], inc["c"]
    # the pressure an outgoing monopole puts on the surface it moves at u_r = i omega R
    # x / 3: rho c (ikR / (1 + ikR)) u_r (its small-kR limit is the radial inertia
    # -rho R^2 omega^2 x / 3 of Rayleigh-Plesset, its real part the radiation damping)
    radiation = rho_w * c * (1j * kr / (1 + 1j * kr)) * (1j * omega * radius / 3.0)
    viscous = 1j * omega * 4.0 * eta / 3.0          # the normal viscous stress 4 eta R'/R
    predicted = -j0 / (k_s71 + k_eos + viscous + radiation)
    measured, measured_err = ratio(x_hat, x_err, inc["p_hat"], inc["p_err"])
    wall_vs_incident, wall_vs_incident_err = ratio(p_out, p_out_err, j0 * inc["p_hat"],
                                                   inc["p_err"])

    def pair(z: complex) -> list:
        return [float(abs(z)), float(np.angle(z))]

    return {
        "f": f, "omega": omega, "periods": periods, "V0": v0, "R": radius,
        "volume_amplitude": pair(x_hat), "volume_amplitude_err": x_err,
        "p_outside_amplitude": pair(p_out), "p_outside_err": p_out_err,
        "p_inside_amplitude": pair(p_in), "p_inside_err": p_in_err,
        # stiffnesses -p^ / x^ (amplitude, phase: the lag of the compression behind the
        # pressure) with their relative errors
        "K_shell_measured": pair(shell), "K_shell_rel_err": shell_err, "K_shell_S71": k_s71,
        "K_gas_measured": pair(gas), "K_gas_rel_err": gas_err, "K_gas_eos": k_eos,
        "gas_density": rho_gas,
        "K_bubble_measured": pair(bubble), "K_bubble_rel_err": bubble_err,
        "K_bubble_predicted": k_s71 + k_eos,
        "omega_0": float(np.sqrt(3 * (k_s71 + k_eos) / (rho_w * radius ** 2))),
        "centre_x": x_c, "twin": {k: v for k, v in inc.items() if k != "p_hat"},
        "p_incident_centre": pair(inc["p_hat"]), "kR": kr, "j0_kR": float(j0),
        "H_incident_measured": pair(measured), "H_incident_rel_err": measured_err,
        "H_incident_predicted": pair(predicted),
        "wall_over_incident": pair(wall_vs_incident),
        "wall_over_incident_rel_err": wall_vs_incident_err,
        "temperature_roi": float(obs["temperature"][keep].mean()),
        "drift": frames["centre_drift"], "leaks": frames["leaks"],
        "_series": {"t": t.tolist(), "x": (obs["volume"][keep] / v0 - 1.0).tolist(),
                    "p_out": obs["pressure_outside_conservative"][keep].tolist(),
                    "p_in": obs["pressure_inside_conservative"][keep].tolist()},
    }


def plot(results: list, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    r = results[0]
    s = {k: np.asarray(v) for k, v in r["_series"].items()}
    ax = axes[0]
    ax.plot(s["t"], 1e3 * s["x"], lw=0.4, color="C0", alpha=0.5, label=r"$\delta V/V_0$")
    w = r["omega"]
    amp, phase = r["p_outside_amplitude"]
    ax.plot(s["t"], -1e3 * amp * np.cos(w * s["t"] + phase) / r["K_bubble_predicted"],
            color="C3", lw=1.0, label=r"$-\hat p_{out}(t)/(K_s + K_g)$ (prediction)")
    x_amp, x_phase = r["volume_amplitude"]
    ax.plot(s["t"], 1e3 * x_amp * np.cos(w * s["t"] + x_phase), "k-", lw=0.8,
            label=r"the $\delta V/V_0$ at $f$")
    ax.set_xlabel(r"time ($\tau$)")
    ax.set_ylabel(r"$10^{-3}$")
    ax.set_title(f"f = {r['f']:g}: volume and wall pressures (lock-in)", fontsize=9)
    ax.legend(fontsize=6, loc="upper right")
    f = np.array([q["f"] for q in results])
    ax = axes[1]
    for key, ref, label, colour in (
            ("K_bubble", "K_bubble_predicted", r"$-\hat p_{out}/\hat x$ vs $K_s + K_g$", "C3"),
            ("K_shell", "K_shell_S71", r"$-(\hat p_{out}-\hat p_{in})/\hat x$ vs S71 $K_s$",
             "C0")):
        value = np.array([q[key + "_measured"][0] / q[ref] for q in results])
        err = value * np.array([q[key + "_rel_err"] for q in results])
        ax.errorbar(f, value, err, fmt="o", color=colour, label=label, capsize=3)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel(r"$f$ ($\tau^{-1}$)")
    ax.set_ylabel("measured stiffness / predicted")
    ax.legend(fontsize=7)
    ax = axes[2]
    for key, label, colour in (("K_bubble", "bubble", "C3"), ("K_shell", "shell", "C0")):
        ax.errorbar(f, [q[key + "_measured"][1] for q in results],
                    [q[key + "_rel_err"] for q in results], fmt="o", color=colour,
                    label=f"lag, {label}", capsize=3)
    ax.errorbar(f, [-np.angle(-np.exp(1j * q["H_incident_measured"][1])) for q in results],
                [q["H_incident_rel_err"] for q in results], fmt="s", color="0.4",
                label="lag behind the twin's wave at the centre", capsize=3)
    gains = ", ".join(f"{q['H_incident_measured'][0] / q['H_incident_predicted'][0]:.2f}"
                      for q in results)
    ax.set_title(f"|H| against the twin's wave / Rayleigh-Plesset: {gains}", fontsize=9)
    ax.axhline(0.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel(r"$f$ ($\tau^{-1}$)")
    ax.set_ylabel("phase (rad)")
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--frequencies", type=float, nargs="+", default=[0.1, 0.2])
    p.add_argument("--dp", type=float, default=5.0, help="wave amplitude dp at f <= 0.1")
    p.add_argument("--length", type=float, default=32.0, help="open region L")
    p.add_argument("--buffer", type=float, default=7.5)
    p.add_argument("--steps", type=int, default=20000)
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
        r = analyse(read(runs["emb"]), read(runs["twin"]), shape_series(runs["emb"]), f,
                    args.skip, eta, n_gas)
        r["dp"] = dp
        results.append(r)
        print(json.dumps({k: v for k, v in r.items() if k not in ("_series", "leaks")}),
              flush=True)
    result = {"settings": vars(args), "gamma_ww": gamma, "eta_water": eta,
              "waves": results}
    (OUT / "obmd_emb_wave.json").write_text(json.dumps(result, indent=1))
    plot(results, OUT / "obmd_emb_wave.png")
    print(json.dumps([{k: v for k, v in r.items() if k != "_series"} for r in results],
                     indent=1))


if __name__ == "__main__":
    main()
