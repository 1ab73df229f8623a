"""Fig. S8: shear viscosity, self-diffusion and Schmidt number of DPD water vs gamma.

For every state point of the grid (a = 15, 25, 50, 100; gamma log-spaced from 1 to 100,
and to 1000 at a = 25, k = 1 for the gas-vesicle water; kernel power k = 1 and 1/4 of S80;
rho = 3, k_BT = 1) `dpdjax.rheology` measures

* eta by Green-Kubo (equilibrium run, per-step virial stress, all four parts) and by a
  periodic Poiseuille flow (a separate run with a body force), each with a block-average
  error, and their error-weighted mean (the table value);
* D from the multiple-origin MSD plus the Yeh-Hummer correction (stated per point);
* Sc = eta / (rho D) (S85);

against the Groot-Warren kinetic theory (`dpdjax.rheology.kinetic_theory`). The results
go to ``out/rheology/rheology.json`` point by point (a killed run resumes where it
stopped), the figure to ``out/rheology/rheology.png``; ``--write-table`` copies the grid
into ``dpdjax/data/rheology.json``, the table `dpdjax.viscosity` inverts for gamma.

    python experiments/rheology.py              # the full grid (hours on 2 cores)
    python experiments/rheology.py --quick      # one state point, ~2 min
    python experiments/rheology.py --k 1 --a 25 # a subset
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dpdjax import rheology as rh
from dpdjax import viscosity
from dpdjax.plotting import save_figure

GAMMAS = [round(10 ** (i / 3), 2) for i in range(7)]          # 1 ... 100
GRID = {1.0: {a: GAMMAS + ([215.44, 464.16, 1000.0] if a == 25.0 else []) for a in
              (15.0, 25.0, 50.0, 100.0)},
        0.25: {a: GAMMAS for a in (15.0, 25.0, 50.0, 100.0)}}
# Run lengths (tau): the Green-Kubo error falls as 1 / sqrt(duration) whatever the box
# (the stress fluctuation ~ 1 / sqrt(V) is compensated by the V of the GK formula).
FULL = {"side": 8.0, "equilibrium": 150.0, "poiseuille": None, "blocks": 16}
QUICK = {"side": 8.0, "equilibrium": 40.0, "poiseuille": 40.0, "blocks": 8}


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        return "unknown"


def combine(first, first_error, second, second_error):
    """Error-weighted mean of two estimates, its error and their difference in sigmas."""
    w1, w2 = first_error**-2, second_error**-2
    mean = (w1 * first + w2 * second) / (w1 + w2)
    difference = (first - second) / math.hypot(first_error, second_error)
    return mean, (w1 + w2) ** -0.5, difference


def _curve_path(settings: dict, point: rh.StatePoint) -> Path:
    return Path(settings["out"]) / "curves" / f"k{point.k:g}_a{point.a:g}_g{point.gamma:g}.npz"


def measure(point: rh.StatePoint, settings: dict, seed: int = 0) -> dict:
    """One state point: both viscosities, D, Sc, kinetic theory; the raw stress series
    and profiles kept in ``OUT/curves/`` for `reanalyse`."""
    eq = rh.measure_equilibrium(point, side=settings["side"],
                                duration=settings["equilibrium"],
                                n_blocks=settings["blocks"], seed=seed)
    po = rh.measure_poiseuille(point, side=settings["side"],
                               duration=settings["poiseuille"],
                               n_blocks=settings["blocks"], seed=seed + 100)
    path = _curve_path(settings, point)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, stress=eq["stress"], dt=eq["dt"], side=settings["side"],
                        kT=eq["kT"], msd_time=eq["msd"]["time"], msd=eq["msd"]["msd"],
                        z=po["z"], profile=po["profile"], g=po["g"])
    measured = {
        "eta_poiseuille": po["eta"], "eta_poiseuille_error": po["eta_error"],
        "poiseuille_shear_rate": po["shear_rate"],
        "poiseuille_residual_rms": po["residual_rms"], "poiseuille_kT": po["kT"],
        "D_pbc": eq["D_pbc"], "D_error": eq["D_error"], "kT": eq["kT"],
        "kT_error": eq["kT_error"], "dt": eq["dt"], "side": settings["side"],
        "n_beads": eq["n_beads"], "duration_equilibrium": eq["duration"],
        "duration_poiseuille": po["duration"], "wall_s": eq["wall_s"] + po["wall_s"]}
    return summarise(point, measured, eq["stress"])


def summarise(point: rh.StatePoint, measured: dict, stress) -> dict:
    """The table row of a state point from its runs' numbers and its stress series: the
    Green-Kubo viscosity (`dpdjax.rheology.equilibrium_viscosity`), the error-weighted
    eta, D with the Yeh-Hummer correction at that eta, Sc, kinetic theory."""
    gk = rh.equilibrium_viscosity(point, np.asarray(stress, float), measured["dt"],
                                  measured["side"], measured["kT"])
    eta, eta_error, sigmas = combine(gk["eta"], gk["eta_error"],
                                     measured["eta_poiseuille"],
                                     measured["eta_poiseuille_error"])
    diffusion = measured["D_pbc"] + rh.yeh_hummer(eta, measured["side"], measured["kT"])
    sc = eta / (point.rho * point.mass * diffusion)
    theory = rh.kinetic_theory(point)
    return {"a": point.a, "gamma": point.gamma, "k": point.k, "rho": point.rho,
            "eta": eta, "eta_error": eta_error, "methods_sigma": sigmas,
            "eta_gk": gk["eta"], "eta_gk_error": gk["eta_error"],
            "gk_plateau_time": gk["plateau_time"], **measured,
            "D": diffusion, "yeh_hummer": diffusion - measured["D_pbc"], "Sc": sc,
            "Sc_error": sc * math.hypot(eta_error / eta, measured["D_error"] / diffusion),
            "theory": {k: theory[k] for k in ("eta", "eta_kinetic", "eta_dissipative", "D",
                                              "Sc")}}


def reanalyse(done: dict, settings: dict) -> dict:
    """Every finished point re-summarised from its stored stress series (a change of the
    Green-Kubo analysis needs no new runs)."""
    keys = ("eta_poiseuille", "eta_poiseuille_error", "poiseuille_shear_rate",
            "poiseuille_residual_rms", "poiseuille_kT", "D_pbc", "D_error", "kT",
            "kT_error", "dt", "side", "n_beads", "duration_equilibrium",
            "duration_poiseuille", "wall_s")
    out = {}
    for key, row in done.items():
        point = rh.StatePoint(row["a"], row["gamma"], row["k"], rho=row["rho"])
        stress = np.load(_curve_path(settings, point))["stress"]
        out[key] = summarise(point, {k: row[k] for k in keys}, stress)
    return out


def plot(points, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = sorted({p["k"] for p in points}, reverse=True)
    fig, axes = plt.subplots(len(ks), 3, figsize=(13, 4 * len(ks)), squeeze=False)
    for row, k in zip(axes, ks):
        rows = [p for p in points if p["k"] == k]
        for a in sorted({p["a"] for p in rows}):
            line = sorted((p for p in rows if p["a"] == a), key=lambda p: p["gamma"])
            g = np.array([p["gamma"] for p in line])
            colour = None
            for ax, key in zip(row, ("eta", "D", "Sc")):
                y = np.array([p[key] for p in line])
                e = np.array([p[key + "_error"] for p in line])
                h = ax.errorbar(g, y, e, marker="o", ms=4, capsize=2, color=colour,
                                label=f"a = {a:g}")
                colour = h[0].get_color()
            row[0].plot(g, [p["eta_gk"] for p in line], "x", color=colour, ms=5)
            row[0].plot(g, [p["eta_poiseuille"] for p in line], "+", color=colour, ms=7)
        gg = np.geomspace(min(p["gamma"] for p in rows), max(p["gamma"] for p in rows), 60)
        theory = [rh.kinetic_theory(rh.StatePoint(25.0, x, k)) for x in gg]
        for ax, key in zip(row, ("eta", "D", "Sc")):
            ax.plot(gg, [t[key] for t in theory], "k--", lw=1, label="Groot-Warren (a = 0)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(r"$\gamma_{\alpha\alpha}$")
        row[0].set_ylabel(rf"$\eta$ ($m/(r_c\tau)$), k = {k:g}" "\n(o: mean, x: GK, +: Poiseuille)")
        row[1].set_ylabel(r"$D$ ($r_c^2/\tau$, Yeh-Hummer corrected)")
        row[2].set_ylabel(r"$Sc = \eta / (\rho D)$")
        row[0].legend(fontsize=8)
    fig.suptitle(r"DPD water, $\rho = 3$, $k_BT = 1$ (Fig. S8)")
    save_figure(fig, path, dpi=110)


def markdown_table(points) -> str:
    """The grid as a Markdown table (docs/rheology.md)."""
    lines = ["| k | a | gamma | eta GK | eta Poiseuille | sigmas | eta | D | Sc | "
             "k_BT | eta, D (Groot-Warren) |", "|" + "---|" * 11]
    for p in points:
        t = p["theory"]
        lines.append(
            f"| {p['k']:g} | {p['a']:g} | {p['gamma']:g} | {p['eta_gk']:.3g} ± "
            f"{p['eta_gk_error']:.2g} | {p['eta_poiseuille']:.3g} ± "
            f"{p['eta_poiseuille_error']:.2g} | {p['methods_sigma']:+.1f} | "
            f"{p['eta']:.3g} ± {p['eta_error']:.2g} | {p['D']:.3g} ± {p['D_error']:.1g} | "
            f"{p['Sc']:.3g} | {p['kT']:.3f} | {t['eta']:.3g}, {t['D']:.3g} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="one state point (a = 25, gamma = 4.5, k = 1), short runs")
    ap.add_argument("--k", type=float, nargs="+", default=None, help="kernel powers to run")
    ap.add_argument("--a", type=float, nargs="+", default=None, help="a values to run")
    ap.add_argument("--gamma", type=float, nargs="+", default=None, help="gammas to run")
    ap.add_argument("--out", default="out/rheology", help="output folder")
    ap.add_argument("--reanalyse", action="store_true",
                    help="re-derive every finished point from OUT/curves/ (no new runs)")
    ap.add_argument("--write-table", action="store_true",
                    help="copy the grid into dpdjax/data/rheology.json (the package table)")
    args = ap.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.quick:
        grid, settings, name = {1.0: {25.0: [4.5]}}, QUICK, "rheology_quick"
    else:
        grid, settings, name = GRID, FULL, "rheology"
    settings = {**settings, "out": str(out)}
    results_path = out / f"{name}.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    done = {(p["a"], p["gamma"], p["k"]): p for p in results.get("points", [])}
    if args.reanalyse:
        done = reanalyse(done, settings)
    todo = [(a, g, k) for k, by_a in grid.items() for a, gammas in by_a.items()
            for g in gammas
            if (args.k is None or k in args.k) and (args.a is None or a in args.a)
            and (args.gamma is None or g in args.gamma) and (a, g, k) not in done]
    print(f"{len(done)} state points done, {len(todo)} to run; load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    provenance = {
        "command": "python experiments/rheology.py" + (" --quick" if args.quick else ""),
        "settings": settings, "commit": _git_commit(),
        "date": datetime.date.today().isoformat(), "machine": platform.processor() or
        platform.machine(), "cpus": os.cpu_count(), "python": sys.version.split()[0],
        "method": "dpdjax.rheology: Green-Kubo (per-step virial stress) and periodic "
                  "Poiseuille flow, error-weighted; D from the MSD + Yeh-Hummer",
        "rho": 3.0, "kT": 1.0, "mass": 1.0}
    for n, (a, g, k) in enumerate(todo):
        start = time.perf_counter()
        row = measure(rh.StatePoint(a, g, k), settings)
        done[(a, g, k)] = row
        results = {"provenance": provenance,
                   "points": sorted(done.values(), key=lambda p: (-p["k"], p["a"], p["gamma"]))}
        results_path.write_text(json.dumps(results, indent=1))
        print(f"[{n + 1}/{len(todo)}] k = {k:g} a = {a:g} gamma = {g:g}: eta GK "
              f"{row['eta_gk']:.4g} +- {row['eta_gk_error']:.2g}, Poiseuille "
              f"{row['eta_poiseuille']:.4g} +- {row['eta_poiseuille_error']:.2g} "
              f"({row['methods_sigma']:+.1f} sigma); D {row['D']:.4g} +- "
              f"{row['D_error']:.2g}; Sc {row['Sc']:.3g}; kT {row['kT']:.4f}; dt "
              f"{row['dt']:.3g}; {time.perf_counter() - start:.0f} s; load "
              f"{os.getloadavg()[0]:.2f}", flush=True)
    points = sorted(done.values(), key=lambda p: (-p["k"], p["a"], p["gamma"]))
    if not points:
        return 0
    if args.reanalyse:
        stored = dict(results.get("provenance", provenance))
        stored["reanalysed"] = {"commit": _git_commit(),
                                "date": datetime.date.today().isoformat(),
                                "what": "Green-Kubo, combination, Yeh-Hummer and Sc re-derived "
                                        "from OUT/curves by --reanalyse"}
        results = {"provenance": stored, "points": points}
        results_path.write_text(json.dumps(results, indent=1))
    plot(points, out / f"{name}.png")
    sigmas = np.array([p["methods_sigma"] for p in points])
    print(f"wrote {results_path} and {out / (name + '.png')}: {len(points)} points, GK - "
          f"Poiseuille within 2 sigma at {np.mean(np.abs(sigmas) < 2):.0%} of them "
          f"(largest {np.max(np.abs(sigmas)):.1f} sigma)")
    print(markdown_table(points))
    if args.write_table:
        keep = ("a", "gamma", "k", "rho", "eta", "eta_error", "eta_gk", "eta_gk_error",
                "eta_poiseuille", "eta_poiseuille_error", "D", "D_error", "Sc", "Sc_error",
                "kT", "dt")
        stored = {k: v for k, v in results.get("provenance", provenance).items()}
        stored["settings"] = {k: v for k, v in stored["settings"].items() if k != "out"}
        table = {"provenance": stored,
                 "points": [{k: p[k] for k in keep} for p in points]}
        viscosity.TABLE_PATH.parent.mkdir(exist_ok=True)
        viscosity.TABLE_PATH.write_text(json.dumps(table, indent=1) + "\n")
        print(f"wrote {viscosity.TABLE_PATH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
