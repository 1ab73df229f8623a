"""``OUT.png`` of an open run: the bead counts of the buffers and the region of interest
with the insertions and deletions, the profiles across x (density, flow velocity v_y,
p_xx) averaged over the second half of the run against the imposed values, and the
region of interest's p_xx and temperature in time."""

from __future__ import annotations

import json
import pathlib

import numpy as np

__all__ = ["plot_open", "imposed"]


def imposed(h5_path) -> dict:
    """The resolved ``[boundary]`` and ``[fluid]`` of a trajectory's config."""
    import h5py

    with h5py.File(h5_path, "r") as f:
        config = json.loads(f.attrs["config_json"])
    return {"boundary": config["boundary"], "fluid": config["fluid"],
            "box": config["system"]["box"]}


def plot_open(h5_path, obs: dict, png_path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info = imposed(h5_path)
    b = info["boundary"]
    t = obs["time"]
    half = slice(len(t) // 2, None)
    length = float(info["box"][0])
    bins = obs["profile_density"].shape[1]
    x = (np.arange(bins) + 0.5) * length / bins
    fig, axes = plt.subplots(4, 1, figsize=(7, 10))
    ax = axes[0]
    for key, label in (("count_left", "left buffer"), ("count_roi", "region of interest"),
                       ("count_right", "right buffer")):
        ax.plot(t, obs[key], label=label)
    ax.set_ylabel("beads")
    ax.set_title(f"inserted {int(obs['inserted_left'][-1])}/{int(obs['inserted_right'][-1])}"
                 f", deleted {int(obs['deleted_left'][-1])}/{int(obs['deleted_right'][-1])}"
                 f", USHER failures {int(obs['failed_left'][-1])}/"
                 f"{int(obs['failed_right'][-1])} (left/right)", fontsize=8)
    ax.legend(fontsize=7)
    ax.set_xlabel(r"time ($\tau$)")
    ax = axes[1]
    ax.plot(x, obs["profile_density"][half].mean(0), "o-", ms=3, label="density")
    ax.axhline(info["fluid"]["water_density"], ls="--", color="k", lw=0.8,
               label="fluid.water_density")
    ax.set_ylabel(r"$\rho$ ($r_c^{-3}$)")
    ax.legend(fontsize=7)
    ax = axes[2]
    ax.plot(x, obs["profile_velocity_y"][half].mean(0), "o-", ms=3, color="C2",
            label=r"$v_y$")
    ax.set_ylabel(r"$v_y$ ($r_c/\tau$)")
    ax.legend(fontsize=7)
    ax2 = ax.twinx()
    ax2.plot(x, obs["profile_pressure_xx"][half].mean(0), "s-", ms=3, color="C3",
             label=r"$p_{xx}$")
    ax2.axhline(b["p_xx"], ls="--", color="C3", lw=0.8, label=r"imposed $p_{xx}$")
    ax2.set_ylabel(r"$p_{xx}$ ($k_BT/r_c^3$)")
    ax2.legend(fontsize=7, loc="lower right")
    for ax_ in (axes[1], axes[2]):
        for edge in (b["buffer"], length - b["buffer"]):
            ax_.axvline(edge, color="grey", lw=0.6)
        ax_.set_xlabel(r"x ($r_c$), second-half means; grey: buffer faces")
    ax = axes[3]
    ax.plot(t, obs["pressure_xx"], lw=0.7, label=r"$p_{xx}$, region of interest")
    ax.axhline(b["p_xx"], ls="--", color="k", lw=0.8, label="imposed")
    ax.set_ylabel(r"$p_{xx}$")
    ax.legend(fontsize=7, loc="upper left")
    ax2 = ax.twinx()
    ax2.plot(t, obs["temperature"], color="C1", lw=0.7, label=r"$k_BT$, region")
    ax2.set_ylabel(r"$k_BT$")
    ax2.legend(fontsize=7, loc="upper right")
    ax.set_xlabel(r"time ($\tau$)")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return pathlib.Path(png_path)
