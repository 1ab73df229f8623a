"""Issue 6: EMB compression and GV stretching run dynamically in DPD water (S3.2, S3.3).

The quasi-static experiments (``emb_mechanics.py``, ``gv_mechanics.py``) load a bare
shell. Here the same loads act through the coupled simulator (`dpdjax.runner.Job`:
shell + gas inside + DPD water outside, modified velocity-Verlet S81-S84), and the
time-averaged response is compared with the quasi-static solver on the same mesh and
with the analytic line.

* **EMB compression** (S71, S4.4). The water pressure is raised by stepping ``a_ww``
  through ``EMB_LEVELS`` (each change a linear ramp, then a hold); at each level the
  volume V and the pressure difference felt by the shell, dp = p_out - p_in (the wall
  pressures: the water's and the gas's pair forces on the vertices, projected on the
  vertex normals, `dpdjax.shell_observables.wall_pressures`), are averaged over the
  hold after a settling time. The slope of dV/V_0 vs dp (V_0 the stress-free mesh
  volume; straight-line fit with errors in both, from block averages) is compared with
  S71, dV/V = -3 R dp / (4 K_a) with R_eff = 3 V_0 / A_0 (see ``emb_mechanics.py``), and
  with `dpdjax.quasistatic` solved at each measured dp. Two shells:
  ``configs/dynamic_emb.toml`` (Table S3: S71 gives dV/V ~ 5e-4 over the whole range, a
  few times the breathing amplitude) and ``configs/dynamic_emb_soft.toml`` (K_a and mu /
  30, dV/V ~ 2e-2, where the comparison is sharp).
* **GV stretching** (S74, S75). ``configs/dynamic_gv.toml`` (Table S3 GV, coarse mesh):
  tweezers forces +-F along the axis on the cap groups (equal shares), F taken through
  0 and ``GV_STRAINS`` x (2 pi R_0 E_l) in one run by smooth ramps
  (`dpdjax.protocols.ScheduledLoad`; a step would ring in the axial mode and heat the
  fluid), each level held and averaged. The axial and hoop strains of the middle half of the cylinder (frames every
  chunk, the estimator of ``gv_mechanics.py`` in the GV's own principal-axis frame),
  taken as changes from the F = 0 level, give per force the secant E_l = sigma /
  d eps_zz (S74, sigma = F / (2 pi R_0)) and nu_lt = -d eps_phiphi / d eps_zz (S75),
  compared with the quasi-static solution for the same forces on the same mesh and with
  the input E_l (S28-S31, `dpdjax.elastic`); the cap-to-cap strain likewise.

What the fluctuating shells show (full run, numbers in the JSON and the README): at
zero load the mean shape lies below the stress-free one (EMB: dV/V = -5e-4 for the
Table S3 shell, -1e-3 for the softened one; GV: eps_zz = -2e-3, eps_phiphi = -5e-3),
while the membrane's own normal force on the instantaneous shapes (``p_membrane``, per
EMB level) balances the measured wall pressure: thermal undulations store area and
length that the mean shape gives up. The EMB slope is unaffected (S71 to its error);
the GV's secant E_l is ~10 % below the quasi-static one and rises with the force, as
undulations are pulled out (entropic elasticity, absent from the athermal solver;
``--parts gv_cold`` repeats it at k_BT = 0.25). The fluid is not equilibrated in the
short windows (its own relaxation takes ~1 tau; a_ww ramps heat it to k_BT = 1.1-1.3);
dp and V are measured together, so the EMB pairs stay consistent, and each level's
temperatures are in the JSON.

Integrator: the configs run the multiple-time-step scheme (`dpdjax.simulate`, issue 14:
EMB 2e-3 x 20, softened EMB 2e-3 x 4, GV 1e-3 x 10); the plans are physical times, so
``--integrator PART=DT:N`` runs a part at another step (``emb=1e-4:1`` is the Table S2
single step) with the same schedule, and ``--measure-factor F`` makes every averaging
window F times longer.

The EMB stages are chained by the restart path a user has (`dpdjax.io.write_checkpoint`
then `Job.restore` under the next stage's config): one ``[[load]]`` per stage,
the step count (and so the schedule time) continuing; each stage compiles anew.

Usage::

    python experiments/dynamic_mechanics.py            # all three, ~10 min on 2 loaded cores
    python experiments/dynamic_mechanics.py --quick    # GV, one force (the test's run)
    python experiments/dynamic_mechanics.py --parts gv # re-runs one part, keeps the others

Writes ``OUT/dynamic_mechanics.json`` and ``OUT/dynamic_mechanics.png`` (default OUT:
``out/dynamic_mechanics``; ``--quick``: ``out/dynamic_mechanics/quick``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dpdjax import elastic, io, protocols, quasistatic as qs  # noqa: E402
from dpdjax import shell_observables as so  # noqa: E402
from dpdjax.config import load_config, parse_config  # noqa: E402
from dpdjax.io.jsonable import jsonable  # noqa: E402
from dpdjax.membrane import MembraneParams  # noqa: E402
from dpdjax.runner import Job  # noqa: E402
from dpdjax.simulate import cast_params  # noqa: E402
from dpdjax.system import build_system  # noqa: E402

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / "configs"

EMB_LEVELS = (25.0, 40.0, 60.0, 80.0)
"""a_ww of the compression levels (S4.4): 25 is the Groot-Warren water (and the gas's
a_gg), 80 triples the water's excess pressure (p ~ 76 by the equation of state)."""
GV_STRAINS = (0.005, 0.01)
"""Axial strains aimed at, F = eps 2 pi R_0 E_l (S74 inverted): the 0.5-1 % of issue 6."""
BLOCKS = 6
"""Blocks per averaging window. A block of the EMB windows (0.02 tau, 0.05 tau for the
softened shell) spans several breathing periods (~0.006 and ~0.03 tau, measured), so the
block means are close to independent; 6 blocks still give the error of the error to
~30 %."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """Times of a staircase (tau; `plan_steps` turns them into whole chunks of steps).

    Attributes:
      equilibrate: at the first level, before its averaging window (lattice start: the
        temperature and the near-wall water settle in ~0.3 tau, measured).
      ramp: of each load change (a_ww, or the GV's force).
      settle: after the ramp (or step), before the window.
      measure: the averaging window.
    """

    equilibrate: float
    ramp: float
    settle: float
    measure: float


PLANS = {
    # 1.2 tau in all; windows 0.12 tau (20 breathing periods)
    "emb": Plan(equilibrate=0.25, ramp=0.02, settle=0.03, measure=0.12),
    # 2.05 tau in all; ramps 0.1 tau, windows 0.3 tau
    "emb_soft": Plan(equilibrate=0.4, ramp=0.1, settle=0.05, measure=0.3),
    # one run: ramps 0.08 tau (2.4 axial periods), windows 0.15 tau
    "gv": Plan(equilibrate=0.08, ramp=0.08, settle=0.02, measure=0.15),
    # equilibrate 0.06: with the no-slip shell-water friction the F = 0 shape still drifts
    # towards its thermal offset (eps_zz ~ -1e-3) after 0.02 tau (5 sigma over the window)
    "gv_quick": Plan(equilibrate=0.06, ramp=0.05, settle=0.01, measure=0.06),
}
PLANS["gv_cold"] = PLANS["gv"]
CASES = {"emb": "dynamic_emb.toml", "emb_soft": "dynamic_emb_soft.toml",
         "gv": "dynamic_gv.toml", "gv_quick": "dynamic_gv_quick.toml",
         "gv_cold": "dynamic_gv_cold.toml"}
PARTS = ("emb", "emb_soft", "gv", "gv_cold")


def plan_steps(plan: Plan, config) -> Plan:
    """``plan`` in steps of the config's dt, each a whole number of chunks."""
    dt, chunk = config.run["dt"], config.run["chunk_steps"]

    def steps(name, t):
        n = t / dt
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) % chunk:
            raise ValueError(f"plan.{name}: {t} tau is {n:g} steps of dt = {dt:g}; allowed: "
                             f"a whole number of chunks of {chunk} steps")
        return int(round(n))

    return Plan(*(steps(f.name, getattr(plan, f.name)) for f in dataclasses.fields(Plan)))


def with_integrator(base, integrator: str | None):
    """The config at another ``"dt:n"`` (outer step, substeps; `dpdjax.simulate`): the
    chunk and the sample interval keep their physical times (the sample interval the
    finest that divides the chunk when the step grows past it)."""
    if not integrator:
        return base
    dt_text, _, n = integrator.partition(":")
    dt, n = float(dt_text), int(n or 1)
    run = base.run
    ratio = dt / run["dt"]
    chunk = run["chunk_steps"] / ratio
    if abs(chunk - round(chunk)) > 1e-6 or round(chunk) < 1:
        raise ValueError(f"--integrator: {integrator} makes the chunk of {run['chunk_steps']} "
                         f"steps {chunk:g} steps; allowed: an outer step whose ratio to "
                         f"dt = {run['dt']:g} divides it")
    sample = max(1, int(round(run["sample_every"] / ratio)))
    while round(chunk) % sample:
        sample -= 1
    return base.replace_run(dt=dt, substeps=n, chunk_steps=int(round(chunk)),
                            sample_every=sample)


def _integrator_of(config) -> dict:
    """The ``[run]`` values `with_integrator` sets (re-applied to a re-parsed config)."""
    return {k: config.run[k] for k in ("dt", "substeps", "chunk_steps", "sample_every")}


# A frame interval that no run reaches: frames only where a case asks for them.
_NEVER = 10**9


# ------------------------------------------------------------------ running stages
@dataclasses.dataclass
class StageRecord:
    label: str
    start: int                 # absolute step at the start of the stage
    steps: int
    window: tuple[int, int]    # absolute steps (exclusive, inclusive] of the average
    series: dict
    frames: list
    leaks: dict
    wall_s: float
    steps_per_second: float


def run_stages(base, stages, work: pathlib.Path, frame_fn=None, log=print):
    """Run ``stages`` back to back on one system.

    Args:
      base: the case's `Config` (its TOML text gets each stage's ``[[load]]`` text).
      stages: ``(label, load_toml, steps, skip)`` tuples; the stage's averaging window
        is its last ``steps - skip`` steps.
      work: folder for the checkpoint that carries the state from stage to stage.
      frame_fn: ``(job, state) -> dict`` called every chunk (None: no frames).

    Returns:
      ``(system, [StageRecord])``.
    """
    chunk = base.run["chunk_steps"]
    ckpt = work / "stage.ckpt.h5"
    system, records = None, []
    for label, load, steps, skip in stages:
        config = parse_config(base.source + load, base=CONFIGS).replace_run(
            **_integrator_of(base),
            steps=steps, leak_every=chunk * (_NEVER // chunk),
            checkpoint_every=chunk * (_NEVER // chunk),
            frame_every=chunk if frame_fn else chunk * (_NEVER // chunk))
        if system is None:
            system, x, v = build_system(config)
            job = Job(system)
            state = job.start(x, v)
            leaks = job.leak_count(state)
            log(f"  built {system.counts()}; leaks at start: gas outside "
                f"{leaks['gas_outside']}, water inside {leaks['water_inside']}")
        else:
            job = Job(dataclasses.replace(system, config=config))
            state = job.restore(io.read_checkpoint(ckpt))
        start = int(state.step)
        recorder = io.MemoryWriter(frame_fn)
        t0 = time.perf_counter()
        result = job.advance(state, steps, writer=recorder)
        wall = time.perf_counter() - t0
        if result.reason != "done":
            raise RuntimeError(f"stage {label}: {result.reason}: {result.message}")
        io.write_checkpoint(ckpt, job, result.state)
        leaks = {k: v for k, v in job.leak_count(result.state).items() if k != "leaked"}
        series = recorder.series()
        records.append(StageRecord(label, start, steps, (start + skip, start + steps),
                                   series, recorder.frames, leaks, wall,
                                   result.steps_per_second))
        log(f"  stage {label}: {steps} steps in {wall:.0f} s ({result.steps_per_second:.1f}"
            f" steps/s after compile); T = {series['temperature'][-1]:.3f}; leaks: gas "
            f"outside {leaks['gas_outside']}, water inside {leaks['water_inside']}")
    ckpt.unlink(missing_ok=True)
    return system, records


# ------------------------------------------------------------------ statistics
def block_mean(x, n_blocks: int = BLOCKS) -> tuple[float, float]:
    """Mean and its standard error from ``n_blocks`` contiguous block means."""
    x = np.asarray(x, float)
    means = np.array([b.mean() for b in np.array_split(x, n_blocks)])
    return float(x.mean()), float(means.std(ddof=1) / math.sqrt(n_blocks))


def fit_line_errors(x, y, sx, sy, iterations: int = 20) -> dict:
    """Straight line y = a x + b through points with errors in both (effective variance).

    Weights ``1 / (sy^2 + a^2 sx^2)``, iterated on the slope; the standard errors are the
    weighted least-squares ones, scaled up by sqrt(chi2 / dof) where that exceeds 1.
    """
    x, y, sx, sy = (np.asarray(v, float) for v in (x, y, sx, sy))
    a = np.polyfit(x, y, 1)[0]
    for _ in range(iterations):
        w = 1.0 / (sy**2 + a**2 * sx**2)
        design = np.stack([x, np.ones_like(x)], 1)
        cov = np.linalg.inv(design.T @ (w[:, None] * design))
        a_new, b = cov @ design.T @ (w * y)
        if abs(a_new - a) <= 1e-12 * abs(a):
            a = a_new
            break
        a = a_new
    chi2 = float(np.sum(w * (y - a * x - b) ** 2))
    dof = max(1, len(x) - 2)
    scale = max(1.0, math.sqrt(chi2 / dof))
    return {"slope": float(a), "intercept": float(b),
            "slope_stderr": float(math.sqrt(cov[0, 0]) * scale),
            "intercept_stderr": float(math.sqrt(cov[1, 1]) * scale),
            "chi2_per_dof": chi2 / dof}


def _window(series, window, key):
    steps = series["step"]
    keep = (steps > window[0]) & (steps <= window[1])
    return steps[keep], series[key][keep]


def _records_series(records, key):
    return np.concatenate([r.series[key] for r in records]).tolist()


def _halves_drift(x) -> float:
    """(second half - first half) of a window over the combined block error."""
    a, sa = block_mean(x[: len(x) // 2], BLOCKS // 2)
    b, sb = block_mean(x[len(x) // 2:], BLOCKS // 2)
    return (b - a) / math.hypot(sa, sb) if sa or sb else 0.0


# ------------------------------------------------------------------ EMB compression
def _membrane_params(shell) -> MembraneParams:
    return MembraneParams(*(float(v) for v in shell.params))


def emb_compression(case: str, work: pathlib.Path, log=print, integrator=None) -> dict:
    """a_ww staircase (S4.4) on an EMB; dV/V vs dp against S71 and the quasi-static solver.
    ``integrator``: ``"dt:n"`` instead of the config's step (`with_integrator`)."""
    base = with_integrator(load_config(CONFIGS / CASES[case]), integrator)
    plan = plan_steps(PLANS[case], base)
    dt = base.run["dt"]
    stages, previous = [], EMB_LEVELS[0]
    t_now = 0
    stages.append((f"a_ww={previous:g}", "", plan.equilibrate + plan.measure,
                   plan.equilibrate))
    t_now += plan.equilibrate + plan.measure
    for level in EMB_LEVELS[1:]:
        load = ("\n[[load]]\ntype = \"pressure\"\nschedule = \"ramp\"\n"
                f"a_start = {previous}\na_end = {level}\n"
                f"t_start = {t_now * dt!r}\nt_end = {(t_now + plan.ramp) * dt!r}\n")
        steps = plan.ramp + plan.settle + plan.measure
        stages.append((f"a_ww={level:g}", load, steps, plan.ramp + plan.settle))
        t_now += steps
        previous = level
    membrane_pressure = {}

    def frame_fn(job, state):
        """The load the membrane itself carries: -sum F_mem . n / A (inward normals)."""
        if "fn" not in membrane_pressure:
            shell = job.system.shell
            triangles = jnp.asarray(shell.reference.triangles)

            def pressure(positions):
                vertices = job.sim.shell_vertices(positions)
                force = -jax.grad(shell.energy)(vertices)
                area_vectors = so.vertex_area_vectors(vertices, triangles)
                norm = jnp.linalg.norm(area_vectors, axis=-1)
                return -jnp.sum(force * area_vectors / norm[:, None]) / jnp.sum(norm)

            membrane_pressure["fn"] = jax.jit(pressure)
        return {"p_membrane": float(membrane_pressure["fn"](state.positions))}

    t0 = time.perf_counter()
    system, records = run_stages(base, stages, work, frame_fn=frame_fn, log=log)
    run_wall = time.perf_counter() - t0
    shell = system.shell
    mesh = shell.mesh
    v0, a0 = float(mesh.signed_volume()), float(mesh.area())
    r_eff = 3.0 * v0 / a0
    params = _membrane_params(shell)
    s71 = -3.0 * r_eff / (4.0 * params.area_modulus)                            # S71
    levels = []
    for level, rec in zip(EMB_LEVELS, records):
        s = rec.series
        _, volume = _window(s, rec.window, "volume")
        _, p_out = _window(s, rec.window, "pressure_outside")
        _, p_in = _window(s, rec.window, "pressure_inside")
        dvv = volume / v0 - 1.0
        row = {"a_ww": level, "samples": len(volume)}
        for name, x in (("dV_over_V", dvv), ("dp", p_out - p_in), ("p_out", p_out),
                        ("p_in", p_in),
                        ("pressure_water", _window(s, rec.window, "pressure_water")[1]),
                        ("temperature", _window(s, rec.window, "temperature")[1]),
                        ("temperature_shell", _window(s, rec.window, "temperature_shell")[1])):
            row[name], row[name + "_stderr"] = block_mean(x)
        row["dV_over_V_drift_sigma"] = _halves_drift(dvv)
        # mean balance: the membrane's own normal force per area equals the wall dp
        steps = np.array([st for st, _ in rec.frames])
        keep = (steps > rec.window[0]) & (steps <= rec.window[1])
        p_mem = np.array([f["p_membrane"] for _, f in rec.frames])[keep]
        row["p_membrane"], row["p_membrane_stderr"] = block_mean(p_mem,
                                                                 min(BLOCKS, len(p_mem)))
        row["p_membrane_frames"] = int(keep.sum())
        row["dV_over_V_std"] = float(dvv.std())
        row["leaks"] = rec.leaks
        levels.append(row)
    dp = np.array([r["dp"] for r in levels])
    dvv = np.array([r["dV_over_V"] for r in levels])
    fit = fit_line_errors(dp, dvv, [r["dp_stderr"] for r in levels],
                          [r["dV_over_V_stderr"] for r in levels])
    # quasi-static equilibria of the bare shell on the same mesh at the measured dp
    t1 = time.perf_counter()
    problem = qs.make_problem(mesh, params, model=shell.model)
    qs_dvv = []
    for p in dp:
        eq = qs.solve(problem, params, qs.make_load(problem, pressure=float(p)))
        qs_dvv.append(eq.volume / v0 - 1.0)
    qs_slope, qs_slope_err = qs.fit_proportional(dp, qs_dvv)
    qs_wall = time.perf_counter() - t1
    slope, err = fit["slope"], fit["slope_stderr"]
    first = levels[0]
    for row, q in zip(levels[1:], qs_dvv[1:]):
        # the change from the first level, against S71 and the quasi-static change
        row["d_dV_over_V"] = row["dV_over_V"] - first["dV_over_V"]
        row["d_dV_over_V_stderr"] = math.hypot(row["dV_over_V_stderr"],
                                               first["dV_over_V_stderr"])
        row["d_dp"] = row["dp"] - first["dp"]
        row["d_dV_over_V_S71"] = s71 * row["d_dp"]
        row["d_dV_over_V_quasi_static"] = q - qs_dvv[0]
    measured = plan.measure * len(levels)
    out = {
        "config": str(CONFIGS / CASES[case]), "plan": dataclasses.asdict(plan), "dt": dt,
        "substeps": base.run["substeps"],
        "box": list(base.system["box"]), "beads": system.counts(),
        "vertices": mesh.n_vertices, "params": params._asdict(), "V0": v0, "A0": a0,
        "R_eff": r_eff, "levels": levels,
        "quasi_static": {"dV_over_V": qs_dvv, "slope": qs_slope, "slope_stderr": qs_slope_err},
        "fit": fit, "S71_slope": s71,
        "slope_rel_error_vs_S71": slope / s71 - 1.0,
        "slope_rel_error_vs_quasi_static": slope / qs_slope - 1.0,
        "slope_rel_stderr": err / abs(slope) if slope else float("inf"),
        "slope_sigma_from_S71": (slope - s71) / err,
        # the error falls as 1 / sqrt(averaged steps): steps for a 1 % slope at this noise
        "averaged_steps": measured,
        "averaged_steps_for_1pct": measured * (err / abs(slope) / 0.01) ** 2,
        # the line's dV/V at dp = 0, and the dp that S71 needs for it
        "offset_dV_over_V": fit["intercept"],
        "offset_equivalent_dp": fit["intercept"] / s71,
        "max_leaked": max(r["leaks"]["gas_outside"] + r["leaks"]["water_inside"]
                          for r in levels),
        "wall_s": {"dynamic": run_wall, "quasi_static": qs_wall,
                   "stages": [r.wall_s for r in records]},
        "steps": int(sum(r.steps for r in records)),
        "steps_per_second": [r.steps_per_second for r in records],
        "series": {k: _records_series(records, k) for k in
                   ("step", "volume", "pressure_outside", "pressure_inside", "a_ww",
                    "temperature")},
        "windows": [list(r.window) for r in records],
    }
    log(f"  {case}: slope {slope:.4g} +- {err:.2g} (S71 {s71:.4g}, quasi-static "
        f"{qs_slope:.4g}): {out['slope_rel_error_vs_S71']:+.1%} vs S71, "
        f"{out['slope_rel_error_vs_quasi_static']:+.1%} vs quasi-static, "
        f"stderr {out['slope_rel_stderr']:.1%}; offset dV/V(dp=0) {fit['intercept']:.3g}")
    return out


# ------------------------------------------------------------------ GV stretching
def cylinder_strains(reference, vertices, middle, top, bottom, tips) -> dict:
    """Strains of a GV shape in its own principal-axis frame (rotation-invariant).

    ``eps_zz``: slope - 1 of the axial coordinate of the middle-cylinder vertices vs
    their rest z (least squares, as ``gv_mechanics.py``); ``eps_phiphi``: their mean
    radius ratio - 1 (S74, S75); ``pole``: cap-centroid distance ratio - 1; ``tips``:
    tip-to-tip distance ratio - 1.

    Args:
      reference: ``[n, 3]`` rest mesh (axis z, centred).
      vertices: ``[n, 3]`` unwrapped current vertices.
      middle, top, bottom: vertex index arrays; tips: the two tip vertices (bottom, top).
    """
    x = np.asarray(vertices, float)
    centre = x.mean(0)
    _, _, vt = np.linalg.svd(x - centre, full_matrices=False)
    axis = vt[0] * np.sign(vt[0] @ (x[tips[1]] - x[tips[0]]))
    z = (x - centre) @ axis
    radial = np.linalg.norm((x - centre) - z[:, None] * axis, axis=1)
    X = np.asarray(reference, float)
    slope = np.polyfit(X[middle, 2], z[middle], 1)[0]
    r0 = np.hypot(X[middle, 0], X[middle, 1])
    pole0 = X[top, 2].mean() - X[bottom, 2].mean()
    return {"eps_zz": float(slope - 1.0),
            "eps_phiphi": float(np.mean(radial[middle] / r0) - 1.0),
            "pole": float((z[top].mean() - z[bottom].mean()) / pole0 - 1.0),
            "tips": float((z[tips[1]] - z[tips[0]]) / (X[tips[1], 2] - X[tips[0], 2]) - 1.0)}


def _gv_groups(mesh):
    X = mesh.vertices
    cyl = np.zeros(mesh.n_vertices, bool)
    cyl[mesh.groups["cylinder"]] = True
    half = (X[cyl, 2].max() - X[cyl, 2].min()) / 2.0
    middle = np.flatnonzero(cyl & (np.abs(X[:, 2]) < half / 2.0))   # |z| < H_cyl / 4
    return (middle, np.asarray(mesh.groups["cap_top"]), np.asarray(mesh.groups["cap_bottom"]),
            np.asarray(mesh.groups["tips"]))


def gv_stretching(case: str, strains=GV_STRAINS, log=print, integrator=None) -> dict:
    """Smooth tweezers-force staircase on the GV in one run; E_l (S74), nu_lt (S75).
    ``integrator``: ``"dt:n"`` instead of the config's step (`with_integrator`)."""
    base = with_integrator(load_config(CONFIGS / CASES[case]), integrator)
    plan = plan_steps(PLANS[case], base)
    dt = base.run["dt"]
    chunk = base.run["chunk_steps"]
    shell_cfg = base.shell
    et, el, nu, g = (float(v) for v in elastic.orthotropic_constants(
        shell_cfg["area_modulus"], shell_cfg["shear_modulus"],
        shell_cfg["longitudinal_shear"], shell_cfg["anisotropic_stiffness"]))
    r0 = shell_cfg["diameter"] / 2.0
    forces = [0.0] + [eps * el * 2.0 * math.pi * r0 for eps in strains]      # S74 inverted
    ramps, windows = [], [(plan.equilibrate, plan.equilibrate + plan.measure)]
    step = plan.equilibrate + plan.measure
    for _ in forces[1:]:
        ramps.append((step, step + plan.ramp))
        step += plan.ramp + plan.settle
        windows.append((step, step + plan.measure))
        step += plan.measure
    total = step
    # the config's tweezers table resolves the cap groups and the axis (make_loads)
    load = ("\n[[load]]\ntype = \"tweezers\"\n"
            f"force = {forces[-1]!r}\ngroups = [\"cap_bottom\", \"cap_top\"]\n")
    never = chunk * (_NEVER // chunk)
    config = parse_config(base.source + load, base=CONFIGS).replace_run(
        **_integrator_of(base),
        steps=total, leak_every=never, checkpoint_every=never, frame_every=chunk)
    t0 = time.perf_counter()
    system, x, v = build_system(config)
    job = Job(system)
    (tweezers,) = job.params.loads
    # the staircase scales the config's force (the largest level) in the run's parameters,
    # before the start (its forces at step 0) and the first chunk use them
    scheduled = protocols.ScheduledLoad(tweezers, protocols.ForceSchedule(
        tuple(f / forces[-1] for f in forces), tuple(ramps), "smooth"))
    job.params = job.params.replace(loads=(cast_params(scheduled, job.dtype),))
    state = job.start(x, v)
    leaks0 = {k: w for k, w in job.leak_count(state).items() if k != "leaked"}
    log(f"  built {system.counts()}; leaks at start: {leaks0}")
    shell = system.shell
    mesh = shell.mesh
    groups = _gv_groups(mesh)
    middle, top, bottom, tips = groups
    X = mesh.vertices

    def frame_fn(job_, state_):
        return cylinder_strains(X, np.asarray(job_.sim.shell_vertices(state_.positions)),
                                *groups)

    recorder = io.MemoryWriter(frame_fn)
    leak_rows = []
    t1 = time.perf_counter()
    done = 0
    for k, (first, last) in enumerate(windows):    # advance window by window (leaks)
        result = job.advance(state, last - done, writer=recorder)
        if result.reason != "done":
            raise RuntimeError(f"GV run: {result.reason}: {result.message}")
        state, done = result.state, last
        leak_rows.append({k: w for k, w in job.leak_count(state).items() if k != "leaked"})
        log(f"  F = {forces[k]:.4g} done at step {last} ({time.perf_counter() - t1:.0f} s, "
            f"{result.steps_per_second:.1f} steps/s); T = "
            f"{recorder.last('temperature'):.3f}; leaks {leak_rows[-1]}")
    run_wall = time.perf_counter() - t0
    series = recorder.series()
    frame_steps = np.array([s_ for s_, _ in recorder.frames])
    frames = {key: np.array([f[key] for _, f in recorder.frames])
              for key in recorder.frames[0][1]}
    pole0 = float(X[top, 2].mean() - X[bottom, 2].mean())
    levels = []
    for force, window, leaks in zip(forces, windows, leak_rows):
        _, pole = _window(series, window, "pole_distance")
        keep = (frame_steps > window[0]) & (frame_steps <= window[1])
        row = {"force": force, "sigma_zz": force / (2.0 * math.pi * r0),
               "window": list(window), "samples": len(pole), "frames": int(keep.sum()),
               "leaks": leaks,
               "temperature": float(_window(series, window, "temperature")[1].mean()),
               # the shell's own kinetic temperature: above k_BT while the GV still rings
               "temperature_shell": float(_window(series, window,
                                                  "temperature_shell")[1].mean()),
               "temperature_water": float(_window(series, window,
                                                  "temperature_water")[1].mean())}
        row["pole_strain"], row["pole_strain_stderr"] = block_mean(pole / pole0 - 1.0)
        row["pole_strain_drift_sigma"] = _halves_drift(pole / pole0 - 1.0)
        for key in ("eps_zz", "eps_phiphi", "tips"):
            row[key], row[key + "_stderr"] = block_mean(frames[key][keep])
        row["eps_zz_drift_sigma"] = _halves_drift(frames["eps_zz"][keep])
        levels.append(row)
    # quasi-static, same mesh and forces: the cap shares of `qs.axial_cap_forces` (as
    # gv_mechanics.py), the least-norm correction of the tweezers' equal shares that puts
    # each cap's force centre on the axis (a free shell cannot balance the couple that
    # equal shares make on a mesh whose caps are not exactly symmetric; in the fluid it
    # only turns the GV, slowly)
    t2 = time.perf_counter()
    params = _membrane_params(shell)
    problem = qs.make_problem(mesh, params, model=shell.model)
    qs_rows = []
    for force in forces[1:]:
        f = qs.axial_cap_forces(mesh, force)
        equal = np.zeros_like(X)
        equal[top, 2], equal[bottom, 2] = force / len(top), -force / len(bottom)
        eq = qs.solve(problem, params, qs.make_load(problem, forces=f))
        qs_rows.append({"force": force, "sigma_zz": force / (2.0 * math.pi * r0),
                        **cylinder_strains(X, eq.positions, *groups),
                        "max_share_change_vs_equal": float(
                            np.abs(f - equal).max() * len(top) / force)})
    qs_wall = time.perf_counter() - t2
    # per level: the change from the F = 0 level (the fluctuating GV in water is not at
    # its rest shape at F = 0) against the quasi-static strain at the same force; the
    # secant E_l = sigma / d eps_zz (S74) and nu_lt = -d eps_phiphi / d eps_zz (S75), as
    # gv_mechanics.py computes them per force
    rest = levels[0]
    for row, q in zip(levels[1:], qs_rows):
        for key, qkey in (("eps_zz", "eps_zz"), ("eps_phiphi", "eps_phiphi"),
                          ("pole_strain", "pole"), ("tips", "tips")):
            d = row[key] - rest[key]
            row[f"d_{key}"] = d
            row[f"d_{key}_stderr"] = math.hypot(row[key + "_stderr"], rest[key + "_stderr"])
            row[f"d_{key}_quasi_static"] = q[qkey]
            row[f"d_{key}_rel_error_vs_quasi_static"] = d / q[qkey] - 1.0
        dz, ez = row["d_eps_zz"], row["d_eps_zz_stderr"]
        dp_, ep = row["d_eps_phiphi"], row["d_eps_phiphi_stderr"]
        row["E_l"] = row["sigma_zz"] / dz                                       # S74
        row["E_l_stderr"] = row["E_l"] * ez / abs(dz)
        row["E_l_quasi_static"] = row["sigma_zz"] / q["eps_zz"]
        row["nu_lt"] = -dp_ / dz                                                # S75
        row["nu_lt_stderr"] = (abs(row["nu_lt"]) * math.hypot(ep / dp_, ez / dz)
                               if dp_ else None)
        row["nu_lt_quasi_static"] = -q["eps_phiphi"] / q["eps_zz"]
    head = levels[-1]                 # the largest force: ~1 % strain
    out = {
        "config": str(CONFIGS / CASES[case]), "plan": dataclasses.asdict(plan), "dt": dt,
        "substeps": base.run["substeps"],
        "box": list(base.system["box"]), "beads": system.counts(),
        "vertices": mesh.n_vertices, "middle_vertices": len(middle),
        "edge_length": shell_cfg["edge_length"], "params": params._asdict(),
        "input": {"E_t": et, "E_l": el, "nu_lt": nu, "G": g}, "levels": levels,
        "E_l": head["E_l"], "E_l_stderr": head["E_l_stderr"],
        "E_l_quasi_static": head["E_l_quasi_static"],
        "nu_lt": head["nu_lt"], "nu_lt_stderr": head["nu_lt_stderr"],
        "nu_lt_quasi_static": head["nu_lt_quasi_static"],
        "strain_at_F0": {k: rest[k] for k in ("eps_zz", "eps_phiphi", "pole_strain", "tips")},
        "quasi_static": {"rows": qs_rows},
        "E_l_rel_error_vs_input": head["E_l"] / el - 1.0,
        "E_l_rel_error_vs_quasi_static": head["E_l"] / head["E_l_quasi_static"] - 1.0,
        "E_l_rel_stderr": head["E_l_stderr"] / head["E_l"],
        "quasi_static_E_l_rel_error_vs_input": head["E_l_quasi_static"] / el - 1.0,
        "pole_strain_rel_error_vs_quasi_static":
            head["d_pole_strain_rel_error_vs_quasi_static"],
        "pole_strain_rel_stderr": head["d_pole_strain_stderr"] / head["d_pole_strain"],
        "leaks_at_start": leaks0,
        "max_leaked": max(r["leaks"]["gas_outside"] + r["leaks"]["water_inside"]
                          for r in levels),
        "wall_s": {"dynamic": run_wall, "quasi_static": qs_wall},
        "steps": total, "steps_per_second": result.steps_per_second,
        "series": {"step": series["step"],
                   "pole_strain": series["pole_distance"] / pole0 - 1.0,
                   "temperature": series["temperature"]},
        "frames": {"step": frame_steps, "eps_zz": frames["eps_zz"]},
        "windows": windows, "ramps": ramps,
    }
    for row in levels[1:]:
        log(f"  {case}: F = {row['force']:.4g}: d eps_zz {row['d_eps_zz']:.4e} +- "
            f"{row['d_eps_zz_stderr']:.1e} (quasi-static {row['d_eps_zz_quasi_static']:.4e},"
            f" {row['d_eps_zz_rel_error_vs_quasi_static']:+.1%}); E_l {row['E_l']:.5g} +- "
            f"{row['E_l_stderr']:.2g} (input {el:.5g}, quasi-static "
            f"{row['E_l_quasi_static']:.5g}); cap-to-cap "
            f"{row['d_pole_strain_rel_error_vs_quasi_static']:+.1%} vs quasi-static; nu_lt "
            f"{row['nu_lt']:.3f} (quasi-static {row['nu_lt_quasi_static']:.3f})")
    return out


# ------------------------------------------------------------------ output
def _plot(path: pathlib.Path, res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 8.5))
    for col, (case, title) in enumerate((("emb", "EMB, Table S3 shell"),
                                         ("emb_soft", "EMB, K_a and mu / 30"))):
        a, b = ax[0, col], ax[1, col]
        if case not in res:
            a.axis("off")
            b.axis("off")
            continue
        r = res[case]
        lv = r["levels"]
        dp = np.array([x["dp"] for x in lv])
        a.errorbar(dp, [x["dV_over_V"] for x in lv], xerr=[x["dp_stderr"] for x in lv],
                   yerr=[x["dV_over_V_stderr"] for x in lv], fmt="o", capsize=3,
                   label="DPD (block errors)")
        line = np.linspace(0.0, dp.max() * 1.05, 20)
        a.plot(line, r["S71_slope"] * line, "k--", lw=1, label=r"S71, $R_{eff}=3V_0/A_0$")
        a.plot(dp, r["quasi_static"]["dV_over_V"], "s", mfc="none", label="quasi-static")
        f = r["fit"]
        a.plot(line, f["slope"] * line + f["intercept"], "C0-", lw=0.8,
               label=f"fit: slope {f['slope'] / r['S71_slope']:.2f} x S71")
        for x in lv:
            a.annotate(f"{x['a_ww']:g}", (x["dp"], x["dV_over_V"]), fontsize=7,
                       textcoords="offset points", xytext=(4, 4))
        a.set(xlabel=r"$\Delta p = p_{out} - p_{in}$ (wall) [$k_BT/r_c^3$]",
              ylabel=r"$\Delta V/V_0$", title=f"{title}: compression (labels: a_ww)")
        a.legend(fontsize=7)
        s = r["series"]
        t = np.array(s["step"]) * r["dt"]
        b.plot(t, np.array(s["volume"]) / r["V0"] - 1.0, lw=0.5, label=r"$\Delta V/V_0$")
        for w in r["windows"]:
            b.axvspan(w[0] * r["dt"], w[1] * r["dt"], color="0.9")
        b.set(xlabel=r"$t$ [$\tau$]", ylabel=r"$\Delta V/V_0$",
              title="volume vs time (grey: averaging windows)")
        b2 = b.twinx()
        b2.plot(t, s["a_ww"], "C3", lw=1)
        b2.set_ylabel(r"$a_{ww}$", color="C3")
    a, b = ax[0, 2], ax[1, 2]
    if "gv" in res:
        r = res["gv"]
        lv = r["levels"][1:]
        qrows = r["quasi_static"]["rows"]
        sigma = np.array([0.0] + [x["sigma_zz"] for x in lv])
        for key, qkey, fmt, name in (
                ("eps_zz", "eps_zz", "o", r"$\varepsilon_{zz}$ mid cylinder"),
                ("pole_strain", "pole", "^", "cap-to-cap")):
            a.errorbar(sigma, [0.0] + [x[f"d_{key}"] for x in lv],
                       yerr=[0.0] + [x[f"d_{key}_stderr"] for x in lv], fmt=fmt, capsize=3,
                       label=f"DPD {name}")
            a.plot(sigma, [0.0] + [q[qkey] for q in qrows], fmt, mfc="none", color="k",
                   label=f"quasi-static {name}")
        line = np.linspace(0, sigma.max() * 1.05, 10)
        a.plot(line, line / r["input"]["E_l"], "k--", lw=1, label=r"S74, input $E_l$")
        a.set(xlabel=r"$\sigma_{zz} = F/(2\pi R_0)$ [$k_BT/r_c^2$]",
              ylabel=r"strain change from $F = 0$",
              title=f"GV: E_l = {r['E_l']:.4g} +- {r['E_l_stderr']:.2g} at 1 %, "
                    f"{r['E_l_rel_error_vs_quasi_static']:+.1%} vs quasi-static")
        a.legend(fontsize=7)
        s = r["series"]
        b.plot(np.array(s["step"]) * r["dt"], s["pole_strain"], lw=0.5, label="cap-to-cap")
        fr = r["frames"]
        b.plot(np.array(fr["step"]) * r["dt"], fr["eps_zz"], ".", ms=2,
               label=r"$\varepsilon_{zz}$ mid cylinder")
        for w in r["windows"]:
            b.axvspan(w[0] * r["dt"], w[1] * r["dt"], color="0.9")
        b.set(xlabel=r"$t$ [$\tau$]", ylabel="strain",
              title="GV strain vs time (grey: averaging windows)")
        b.legend(fontsize=7)
    else:
        a.axis("off")
        b.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(parts=("emb", "emb_soft", "gv"), quick: bool = False, out_dir=None,
        plot: bool = True, log=print, integrators=None) -> dict:
    out = pathlib.Path(out_dir or ("out/dynamic_mechanics/quick" if quick
                                   else "out/dynamic_mechanics"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = {"quick": quick, "device": str(jax.devices()[0])}
    if quick:
        log("gv (quick)")
        res["gv"] = gv_stretching("gv_quick", strains=GV_STRAINS[-1:], log=log,
                                  integrator=(integrators or {}).get("gv"))
    else:
        for part in parts:
            log(part)
            integrator = (integrators or {}).get(part)
            if part in ("gv", "gv_cold"):
                res[part] = gv_stretching(part, log=log, integrator=integrator)
            else:
                res[part] = emb_compression(part, out, log=log, integrator=integrator)
    res["wall_s"] = time.perf_counter() - t0
    path = out / "dynamic_mechanics.json"
    if not quick and path.exists():
        # a run of some parts keeps the other parts of an earlier full run
        earlier = json.loads(path.read_text())
        if not earlier.get("quick"):
            for part in PARTS:
                if part not in res and part in earlier:
                    res[part] = earlier[part]
    res["parts_this_run"] = ["gv"] if quick else list(parts)
    path.write_text(json.dumps(jsonable(res), indent=1))
    if plot:
        _plot(out / "dynamic_mechanics.png", res)
    log(f"wrote {path} in {res['wall_s']:.0f} s")
    return res


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="GV only, coarse mesh, one force level (< 90 s)")
    parser.add_argument("--parts", default="emb,emb_soft,gv")
    parser.add_argument("--out", default=None, help="output folder (default "
                        "out/dynamic_mechanics, --quick: out/dynamic_mechanics/quick)")
    parser.add_argument("--integrator", action="append", default=[],
                        metavar="PART=DT:N", help="outer step and substeps of a part "
                        "instead of its config's (e.g. emb=2e-3:20), times kept")
    parser.add_argument("--measure-factor", type=int, default=1,
                        help="averaging windows this many times longer (error bars / "
                        "sqrt of it)")
    args = parser.parse_args(argv)
    integrators = dict(item.split("=", 1) for item in args.integrator)
    if args.measure_factor != 1:
        for key, plan in PLANS.items():
            PLANS[key] = dataclasses.replace(plan, measure=plan.measure * args.measure_factor)
    parts = tuple(p for p in args.parts.split(",") if p)
    unknown = set(parts) - set(PARTS)
    if unknown:
        parser.error(f"--parts: unknown {sorted(unknown)}; allowed: {', '.join(PARTS)}")
    return run(parts, args.quick, args.out, integrators=integrators)


if __name__ == "__main__":
    main()
    sys.exit(0)
