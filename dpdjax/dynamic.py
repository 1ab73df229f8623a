"""Shell mechanics measured dynamically in DPD water (S3.2, S3.3; issue 6).

The loads of the quasi-static experiments act through the coupled simulator
(`dpdjax.runner.Job`: shell + gas inside + DPD water outside), and the time-averaged
response is compared with the quasi-static solver (`dpdjax.quasistatic`) on the same
mesh and with the analytic line.

* `emb_compression` (S71, S4.4): the water pressure raised by stepping ``a_ww`` through
  ``levels`` (each change a linear ramp, then a hold; stages chained by
  `dpdjax.runner.run_stages`); per level the volume V and the pressure difference felt
  by the shell, dp = p_out - p_in (the wall pressures,
  `dpdjax.shell_observables.wall_pressures`), averaged over the hold after a settling
  time. The slope of dV/V_0 vs dp (straight line with errors in both,
  `dpdjax.observables.fit_line_errors`) against S71, dV/V = -3 R dp / (4 K_a) with
  R_eff = 3 V_0 / A_0, and against the quasi-static solution at each measured dp.
* `gv_stretching` (S74, S75): tweezers forces +-F along the axis on the cap groups, F
  taken through 0 and ``strains`` x (2 pi R_0 E_l) in one run by smooth ramps
  (`dpdjax.protocols.ScheduledLoad`; a step would ring in the axial mode and heat the
  fluid), each level held and averaged. The axial and hoop strains of the middle half of
  the cylinder (`dpdjax.mechanics.measure.cylinder_strains`, in the GV's own
  principal-axis frame), as changes from the F = 0 level, give per force the secant
  E_l = sigma / d eps_zz (S74, sigma = F / (2 pi R_0)) and nu_lt = -d eps_phiphi /
  d eps_zz (S75), compared with the quasi-static solution for the same forces and with
  the input E_l (S28-S31, `dpdjax.elastic`); the cap-to-cap strain likewise.

Times are physical (a `Plan` in tau, turned into whole chunks of the config's step by
`plan_steps`), so `with_integrator` runs the same schedule at another step. The errors
are block errors (`dpdjax.observables.block_mean`, ``BLOCKS`` blocks a window).
``experiments/dynamic_mechanics.py`` runs the cases of ``configs/dynamic_*.toml`` and
plots them.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import elastic, io, protocols, quasistatic as qs
from dpdjax import shell_observables as so
from dpdjax.config import Config
from dpdjax.mechanics.measure import cylinder_strains, gv_strain_groups
from dpdjax.membrane import MembraneParams
from dpdjax.observables import block_mean, fit_line_errors
from dpdjax.runner import Job, off_interval, run_stages, with_load
from dpdjax.simulate import cast_params
from dpdjax.system import build_system

__all__ = ["Plan", "PLANS", "EMB_LEVELS", "GV_STRAINS", "BLOCKS", "plan_steps",
           "with_integrator", "emb_compression", "gv_stretching"]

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
"""The plans of the cases of ``configs/dynamic_*.toml`` (``gv_cold``: the GV at
k_BT = 0.25)."""


def plan_steps(plan: Plan, config: Config) -> Plan:
    """``plan`` in steps of the config's dt, each a whole number of chunks."""
    dt, chunk = config.run.dt, config.run.chunk_steps

    def steps(name, t):
        n = t / dt
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) % chunk:
            raise ValueError(f"plan.{name}: {t} tau is {n:g} steps of dt = {dt:g}; allowed: "
                             f"a whole number of chunks of {chunk} steps")
        return int(round(n))

    return Plan(*(steps(f.name, getattr(plan, f.name)) for f in dataclasses.fields(Plan)))


def with_integrator(base: Config, integrator: str | None) -> Config:
    """The config at another ``"dt:n"`` (outer step, substeps; `dpdjax.simulate`): the
    chunk and the sample interval keep their physical times (the sample interval the
    finest that divides the chunk when the step grows past it)."""
    if not integrator:
        return base
    dt_text, _, n = integrator.partition(":")
    dt, n = float(dt_text), int(n or 1)
    run = base.run
    ratio = dt / run.dt
    chunk = run.chunk_steps / ratio
    if abs(chunk - round(chunk)) > 1e-6 or round(chunk) < 1:
        raise ValueError(f"integrator: {integrator} makes the chunk of {run.chunk_steps} "
                         f"steps {chunk:g} steps; allowed: an outer step whose ratio to "
                         f"dt = {run.dt:g} divides it")
    sample = max(1, int(round(run.sample_every / ratio)))
    while round(chunk) % sample:
        sample -= 1
    return base.replace_run(dt=dt, substeps=n, chunk_steps=int(round(chunk)),
                            sample_every=sample)


def _window(series, window, key):
    steps = series["step"]
    keep = (steps > window[0]) & (steps <= window[1])
    return steps[keep], series[key][keep]


def _records_series(records, key):
    return np.concatenate([r.series[key] for r in records]).tolist()


def _mean(x) -> tuple[float, float]:
    return block_mean(x, BLOCKS)


def _halves_drift(x) -> float:
    """(second half - first half) of a window over the combined block error."""
    a, sa = block_mean(x[: len(x) // 2], BLOCKS // 2)
    b, sb = block_mean(x[len(x) // 2:], BLOCKS // 2)
    return (b - a) / math.hypot(sa, sb) if sa or sb else 0.0


def _membrane_params(shell) -> MembraneParams:
    return MembraneParams(*(float(v) for v in shell.params))


def emb_compression(base: Config, plan: Plan, work, levels=EMB_LEVELS, log=print) -> dict:
    """a_ww staircase (S4.4) on an EMB; dV/V vs dp against S71 and the quasi-static solver.

    Args:
      base: the EMB case's `Config` (no ``[[load]]``: each stage adds its a_ww ramp).
      plan: its `Plan` (tau).
      work: folder for the checkpoints between the stages (`dpdjax.runner.run_stages`).
      levels: the a_ww of the levels, the first the config's own.
      log: ``str -> None`` for progress lines.

    Returns:
      A JSON-able dict: per level the window means with block errors (``levels``), the
      fitted line (``fit``), S71's and the quasi-static slope, the series and timings.
    """
    plan = plan_steps(plan, base)
    dt = base.run.dt
    stages, previous = [], levels[0]
    t_now = 0
    stages.append((f"a_ww={previous:g}", "", plan.equilibrate + plan.measure,
                   plan.equilibrate))
    t_now += plan.equilibrate + plan.measure
    for level in levels[1:]:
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
    a_levels, levels = levels, []
    for level, rec in zip(a_levels, records):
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
            row[name], row[name + "_stderr"] = _mean(x)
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
    problem = qs.make_problem(mesh, model=shell.model)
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
        "plan": dataclasses.asdict(plan), "dt": dt, "substeps": base.run.substeps,
        "box": list(base.system.box), "beads": system.counts(),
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
    log(f"  slope {slope:.4g} +- {err:.2g} (S71 {s71:.4g}, quasi-static "
        f"{qs_slope:.4g}): {out['slope_rel_error_vs_S71']:+.1%} vs S71, "
        f"{out['slope_rel_error_vs_quasi_static']:+.1%} vs quasi-static, "
        f"stderr {out['slope_rel_stderr']:.1%}; offset dV/V(dp=0) {fit['intercept']:.3g}")
    return out


def gv_stretching(base: Config, plan: Plan, strains=GV_STRAINS, log=print) -> dict:
    """Smooth tweezers-force staircase on the GV in one run; E_l (S74), nu_lt (S75).

    Args:
      base: the GV case's `Config` (no ``[[load]]``: the tweezers are added here).
      plan: its `Plan` (tau).
      strains: the axial strains aimed at (F = eps 2 pi R_0 E_l, S74 inverted).
      log: ``str -> None`` for progress lines.

    Returns:
      A JSON-able dict: per force level the window means with block errors and, from
      the F = 0 level, the strain changes, E_l and nu_lt against the quasi-static ones
      (``levels``); the head values at the largest force; leaks, series and timings.
    """
    plan = plan_steps(plan, base)
    dt = base.run.dt
    chunk = base.run.chunk_steps
    shell_cfg = base.shell
    et, el, nu, g = (float(v) for v in elastic.orthotropic_constants(
        shell_cfg.area_modulus, shell_cfg.shear_modulus,
        shell_cfg.longitudinal_shear, shell_cfg.anisotropic_stiffness))
    r0 = shell_cfg.diameter / 2.0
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
    never = off_interval(chunk)
    config = with_load(base, load).replace_run(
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
    groups = gv_strain_groups(mesh)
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
        row["pole_strain"], row["pole_strain_stderr"] = _mean(pole / pole0 - 1.0)
        row["pole_strain_drift_sigma"] = _halves_drift(pole / pole0 - 1.0)
        for key in ("eps_zz", "eps_phiphi", "tips"):
            row[key], row[key + "_stderr"] = _mean(frames[key][keep])
        row["eps_zz_drift_sigma"] = _halves_drift(frames["eps_zz"][keep])
        levels.append(row)
    # quasi-static, same mesh and forces: the cap shares of `qs.axial_cap_forces` (as
    # dpdjax.mechanics.gv), the least-norm correction of the tweezers' equal shares that puts
    # each cap's force centre on the axis (a free shell cannot balance the couple that
    # equal shares make on a mesh whose caps are not exactly symmetric; in the fluid it
    # only turns the GV, slowly)
    t2 = time.perf_counter()
    params = _membrane_params(shell)
    problem = qs.make_problem(mesh, model=shell.model)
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
    # dpdjax.mechanics.gv computes them per force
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
        "plan": dataclasses.asdict(plan), "dt": dt, "substeps": base.run.substeps,
        "box": list(base.system.box), "beads": system.counts(),
        "vertices": mesh.n_vertices, "middle_vertices": len(middle),
        "edge_length": shell_cfg.edge_length, "params": params._asdict(),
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
        log(f"  F = {row['force']:.4g}: d eps_zz {row['d_eps_zz']:.4e} +- "
            f"{row['d_eps_zz_stderr']:.1e} (quasi-static {row['d_eps_zz_quasi_static']:.4e},"
            f" {row['d_eps_zz_rel_error_vs_quasi_static']:+.1%}); E_l {row['E_l']:.5g} +- "
            f"{row['E_l_stderr']:.2g} (input {el:.5g}, quasi-static "
            f"{row['E_l_quasi_static']:.5g}); cap-to-cap "
            f"{row['d_pole_strain_rel_error_vs_quasi_static']:+.1%} vs quasi-static; nu_lt "
            f"{row['nu_lt']:.3f} (quasi-static {row['nu_lt_quasi_static']:.3f})")
    return out


