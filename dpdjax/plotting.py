"""Plots of a run's observables, and the S71 prediction they are drawn against.

`dpdjax.commands.run.plot_observables` writes ``OUT.png`` with these helpers. For a
spherical shell (EMB) under a pressure protocol (a_ww changing, S4.4) the volume panel
shows the measured volume against S71 of the SI,

    dV/V = -3 R dp / (4 K_a),

applied to the *measured* pressure difference across the shell, dp = p_out - p_in (the
wall pressures of `dpdjax.shell_observables.wall_pressures`: the water's and the gas's
pair forces on the vertices along their normals), as a change from the samples before
the load: V_pred(t) = V_ref (1 - 3 R (dp(t) - dp_ref) / (4 K_a)). Changes, not absolute
values, because a thermal shell's mean volume sits below its stress-free one at zero
load (thermal undulations store area; ~-2e-3 for the softened EMB of
``configs/quick.toml``), an offset S71 does not contain. R is R_eff = 3 V_0 / A_0 of the
stored stress-free mesh (as in ``experiments/emb_mechanics.py``), K_a the run's resolved
``shell.area_modulus``.
"""

from __future__ import annotations

import json
import math

import numpy as np

from dpdjax.geometry import enclosed_volume, surface_area

__all__ = ["running_mean", "read_run", "s71_response", "plot_observables", "save_figure"]

RUNNING_MEAN_TIME = 0.05
"""Width (tau) of the centred running mean drawn over the volume and dp: longer than
the softened EMB's breathing (~0.03 tau, `experiments/dynamic_mechanics.py`), short
next to the default job's 0.2 tau ramp, so the mean follows the load but not the
breathing."""

SETTLE_FRACTION = 0.5
"""Share of the samples at the final a_ww left out before the loaded average: the
shell and the gas follow a pressure change within ~0.05 tau, the fluid's temperature
(heated by the ramp) settles over ~0.3 tau."""


def save_figure(fig, path, dpi: int = 120):
    """Lay out ``fig``, write it to ``path`` (its suffix gives the format) and close it
    (a script that makes many figures keeps no memory of them). Returns ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def running_mean(x, width: int) -> np.ndarray:
    """Centred running mean of ``x`` over ``width`` samples (narrower at the ends)."""
    x = np.asarray(x, float)
    half = max(0, int(width) // 2)
    cumulative = np.concatenate([[0.0], np.cumsum(x)])
    index = np.arange(len(x))
    lo, hi = np.maximum(index - half, 0), np.minimum(index + half + 1, len(x))
    return (cumulative[hi] - cumulative[lo]) / (hi - lo)


def read_run(h5_path) -> dict:
    """The observables, the shell kind, K_a and the stress-free V_0, A_0 of a trajectory.

    Returns ``{"observables": {name: array}, "shell": str | None, "area_modulus": float
    | None, "V0": float | None, "A0": float | None}`` (None where the file has no shell).
    """
    import h5py

    with h5py.File(h5_path, "r") as f:
        obs = {k: f["observables"][k][()] for k in f["observables"]}
        shell = f.attrs.get("shell")
        shell = shell.decode() if isinstance(shell, bytes) else shell
        config = json.loads(f.attrs["config_json"]) if "config_json" in f.attrs else {}
        reference = f["mesh/reference"][()] if "mesh/reference" in f else None
        triangles = f["mesh/triangles"][()] if "mesh/triangles" in f else None
    out = {"observables": obs, "shell": shell or None, "area_modulus": None, "V0": None,
           "A0": None}
    area_modulus = (config.get("shell") or {}).get("area_modulus")
    if area_modulus is not None:
        out["area_modulus"] = float(area_modulus)
    if reference is not None and triangles is not None:
        out["V0"] = float(enclosed_volume(reference, triangles))   # inward normals: V > 0
        out["A0"] = float(surface_area(reference, triangles))
    return out


def _block_error(x, n_blocks: int = 5) -> float:
    """Standard error of the mean of ``x`` from ``n_blocks`` contiguous block means."""
    if len(x) < 2 * n_blocks:
        return float("nan")
    means = np.array([b.mean() for b in np.array_split(np.asarray(x, float), n_blocks)])
    return float(means.std(ddof=1) / math.sqrt(n_blocks))


def s71_response(trajectory: dict) -> dict | None:
    """The volume change of a spherical shell under a pressure load against S71.

    Args:
      trajectory: `read_run`'s dict.

    Returns:
      None unless the shell is an EMB with K_a and a stored mesh, and a_ww changes during
      the run after at least 5 samples. Otherwise a dict: ``slope`` (-3 R / (4 K_a),
      per unit dp), ``R_eff``, ``area_modulus``, ``window`` (samples per running mean),
      ``reference`` and ``loaded`` (index slices: before the first a_ww change; the last
      `SETTLE_FRACTION` of the samples at the final a_ww), ``V_ref``, ``dp_ref``,
      ``volume_mean`` and ``predicted`` (running means per sample), and for the loaded
      window ``dV_over_V`` (measured, with ``dV_over_V_stderr`` from block means),
      ``dV_over_V_S71`` and ``d_dp``; ``breathing`` is std(V)/V_ref over the reference.
    """
    obs = trajectory["observables"]
    needed = ("time", "volume", "a_ww", "pressure_outside", "pressure_inside")
    if (trajectory["shell"] != "emb" or trajectory["area_modulus"] is None
            or trajectory["V0"] is None or any(k not in obs for k in needed)):
        return None
    a_ww = np.asarray(obs["a_ww"], float)
    changed = np.flatnonzero(a_ww != a_ww[0])
    if len(changed) == 0 or changed[0] < 5:
        return None
    final = np.flatnonzero(a_ww != a_ww[-1])
    first_final = int(final[-1]) + 1
    loaded_start = first_final + int(SETTLE_FRACTION * (len(a_ww) - first_final))
    if len(a_ww) - loaded_start < 5:
        return None
    t = np.asarray(obs["time"], float)
    volume = np.asarray(obs["volume"], float)
    dp = (np.asarray(obs["pressure_outside"], float)
          - np.asarray(obs["pressure_inside"], float))
    r_eff = 3.0 * trajectory["V0"] / trajectory["A0"]
    slope = -3.0 * r_eff / (4.0 * trajectory["area_modulus"])                    # S71
    sample_dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    window = max(1, int(round(RUNNING_MEAN_TIME / sample_dt)))
    reference, loaded = slice(0, int(changed[0])), slice(loaded_start, len(t))
    v_ref, dp_ref = float(volume[reference].mean()), float(dp[reference].mean())
    dvv = volume[loaded] / v_ref - 1.0
    d_dp = float(dp[loaded].mean()) - dp_ref
    return {
        "slope": slope, "R_eff": r_eff, "area_modulus": trajectory["area_modulus"],
        "window": window, "reference": reference, "loaded": loaded,
        "V_ref": v_ref, "dp_ref": dp_ref,
        "volume_mean": running_mean(volume, window),
        "predicted": v_ref * (1.0 + slope * (running_mean(dp, window) - dp_ref)),
        "dV_over_V": float(dvv.mean()),
        "dV_over_V_stderr": math.hypot(_block_error(dvv),
                                       _block_error(volume[reference] / v_ref)),
        "dV_over_V_S71": slope * d_dp, "d_dp": d_dp,
        "breathing": float(volume[reference].std() / v_ref),
    }


def _shade_load(ax, t, a_ww) -> None:
    """Grey band over the samples where a_ww changes (the ramp of a pressure protocol)."""
    a_ww = np.asarray(a_ww, float)
    moving = np.flatnonzero(np.diff(a_ww) != 0)
    if len(moving):
        ax.axvspan(t[moving[0]], t[moving[-1] + 1], color="0.85", lw=0, zorder=0)


def plot_observables(h5_path, png_path):
    """PNG of the shell volume (against S71 where `s71_response` applies) and the
    pressures vs time; a one-line note for a file without samples. Returns the path."""
    import pathlib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajectory = read_run(h5_path)
    obs = trajectory["observables"]
    if "time" not in obs or not len(obs["time"]):   # e.g. a blow-up before the first sample
        fig, ax = plt.subplots(figsize=(7, 2))
        ax.axis("off")
        ax.text(0.5, 0.5, f"no samples in {pathlib.Path(h5_path).name}", ha="center",
                va="center")
        fig.savefig(png_path, dpi=120)
        plt.close(fig)
        return pathlib.Path(png_path)
    if "count_roi" in obs:                          # an open run (dpdjax.obmd)
        from dpdjax.obmd.plot import plot_open

        return plot_open(h5_path, obs, png_path)
    t = obs["time"]
    has_shell = "volume" in obs
    response = s71_response(trajectory) if has_shell else None
    fig, axes = plt.subplots(2 if has_shell else 1, 1,
                             figsize=(7, 6.5 if has_shell else 3.5), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    if "a_ww" in obs:
        for ax in axes:
            _shade_load(ax, t, obs["a_ww"])
    if has_shell and response is None:
        axes[0].plot(t, obs["volume"], color="C0")
    elif has_shell:
        ax, r = axes[0], response
        loaded = r["loaded"]
        ax.plot(t, obs["volume"], color="C0", lw=0.6, alpha=0.35, label="V (every sample)")
        ax.plot(t, r["volume_mean"], color="C0", lw=2,
                label=f"V, running mean over {r['window']} samples")
        ax.plot(t, r["predicted"], "--", color="C3", lw=2,
                label=r"S71 from the measured $\Delta p$: "
                      r"$V_{ref}\,[1 - 3R(\Delta p - \Delta p_{ref})/4K_a]$")
        ax.axvspan(t[loaded][0], t[loaded][-1], color="C3", alpha=0.08, lw=0, zorder=0)
        ref_end, lo, hi = t[r["reference"]][-1], t[loaded][0], t[loaded][-1]
        ax.set_title(f"red band ({lo:.2f}-{hi:.2f} $\\tau$) vs before the load (to "
                     f"{ref_end:.2f} $\\tau$):\n$\\Delta V/V$ = {r['dV_over_V']:.2e} "
                     f"$\\pm$ "
                     f"{r['dV_over_V_stderr']:.1e} measured, {r['dV_over_V_S71']:.2e} S71 "
                     f"($\\Delta p$ +{r['d_dp']:.1f}); breathing std(V)/V = "
                     f"{r['breathing']:.1e}", fontsize=8)
        ax.legend(fontsize=7, loc="best")
    if has_shell:
        axes[0].set_ylabel(r"shell volume ($r_c^3$)")
    ax = axes[-1]
    for key, label, style in (("pressure_water", "water (virial)", "-"),
                              ("pressure_outside", "on shell from outside", "-"),
                              ("pressure_inside", "on shell from inside", "-"),
                              ("pressure_eos", "equation of state", "--")):
        if key in obs:
            wall = key in ("pressure_outside", "pressure_inside")
            ax.plot(t, obs[key], style, label=label, lw=0.7 if wall else 1,
                    alpha=0.6 if wall else 1)
    if response is not None:
        dp = obs["pressure_outside"] - obs["pressure_inside"]
        ax.plot(t, running_mean(dp, response["window"]), color="k", lw=1.5,
                label=r"$\Delta p$ = outside $-$ inside, running mean")
    ax.set_ylabel(r"pressure ($k_BT/r_c^3$)")
    ax.set_xlabel(r"time ($\tau$)")
    ax.legend(fontsize=7)
    save_figure(fig, png_path)
    return pathlib.Path(png_path)
