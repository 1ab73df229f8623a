"""``dpdjax fit CONFIG``: fit membrane parameters to targets through a simulated experiment.

The config is TOML (see ``configs/fit_*.toml``)::

    [fit]
    case = "sheet"            # "sheet" (S3.1), "nonlinear" (S9 a3/a4), "gv" (S3.3),
                              # "gv_collapse" (GV collapse pressure vs diameter),
                              # "dynamic" (a shell in DPD water under a pressure ramp)
    free = ["area_modulus", ...]   # MembraneParams fields to fit
    log_space = true          # fit log(p): keeps moduli positive
    max_iterations = 100
    out = "out/fit_sheet"     # JSON + PNG written here

    [start]                   # starting values of the free parameters
    [bounds]                  # optional: name = [low, high] (natural units)
    [base]                    # fixed MembraneParams values
    [targets]                 # case-specific: engineering constants, or "truth" values
    [case]                    # case-specific settings (mesh size, strain, steps, ...)

`load_fit_config` validates it into a `FitConfig` with the key machinery of the run
config (`dpdjax.config.check_section`: the same types, defaults and one-line messages),
prefixed by the file's path.

Progress is printed per iteration (iteration, loss, |grad|, parameters); the best
parameters so far are written to ``OUT/best.json`` after every evaluation, so a crash
or a NaN loss loses nothing.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Mapping
from typing import Any

from ..config import (NUMBER, REQUIRED, ConfigError, KeySpec, check_section, check_sections,
                      check_value, parse_toml, read_text, toml_key)

_CASES = ("sheet", "nonlinear", "gv", "gv_collapse", "dynamic")
_SECTIONS = ("fit", "start", "base", "targets", "case", "bounds")


class FitConfigError(ConfigError):
    """A fit config that cannot be run (one line, names the field)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class FitSettings:
    """``[fit]``."""

    case: str = toml_key(str, REQUIRED, _CASES, "the simulated experiment")
    free: tuple[str, ...] = toml_key("list", REQUIRED, "nonempty",
                                     "the MembraneParams fields to fit")
    log_space: bool = toml_key(bool, True, None, "fit log(p): keeps moduli positive")
    max_iterations: int = toml_key(int, 100, "positive_int", "optimizer iterations")
    out: str = toml_key(str, "out/fit", None, "folder of result.json, best.json, fit.png")


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """A validated fit config.

    Attributes:
      fit: the ``[fit]`` settings.
      start: start value of every free parameter (``[start]``).
      base: fixed `dpdjax.membrane.MembraneParams` values (``[base]``).
      bounds: ``{name: (low, high)}`` of free parameters (``[bounds]``).
      targets: case-specific target numbers (``[targets]``).
      case: case-specific settings (``[case]``), checked against the case's class when
        it is built (`build_case`).
    """

    fit: FitSettings
    start: Mapping[str, float]
    base: Mapping[str, float]
    bounds: Mapping[str, tuple[float, float]]
    targets: Mapping[str, float]
    case: Mapping[str, Any]


def fit_config(raw: Mapping) -> FitConfig:
    """Validate the tables of a fit config (parsed TOML) with the run config's key
    machinery (`dpdjax.config.check_section`); `ConfigError` naming the field."""
    from ..membrane import MembraneParams

    check_sections(raw, _SECTIONS)
    settings = FitSettings(**check_section("fit", FitSettings, raw.get("fit", {})))
    names = MembraneParams._fields
    for name in settings.free:
        if name not in names:
            raise ConfigError(f"fit.free: {name!r} is not a membrane parameter; allowed: "
                              f"{', '.join(sorted(names))}")
    numbers = {name: KeySpec(NUMBER, None) for name in names}

    def given_numbers(section):       # the membrane parameters the table names
        given = raw.get(section, {})
        values = check_section(section, numbers, given, unknown="not a membrane parameter")
        return {k: values[k] for k in given}

    start, base = given_numbers("start"), given_numbers("base")
    given = raw.get("bounds", {})
    if not isinstance(given, dict):
        raise ConfigError("bounds: must be a table [bounds]")
    bounds = {}
    for name, pair in given.items():
        if name not in settings.free:
            raise ConfigError(f"bounds.{name}: not a free parameter; allowed: "
                              f"{', '.join(settings.free)}")
        if not (isinstance(pair, list) and len(pair) == 2 and all(
                isinstance(v, NUMBER) and not isinstance(v, bool) for v in pair)
                and pair[0] < pair[1]):
            raise ConfigError(f"bounds.{name}: {pair!r}; allowed: [low, high] with low < high")
        if settings.log_space and pair[1] <= 0:
            raise ConfigError(f"bounds.{name}: {pair}; allowed: high > 0 (a log-space "
                              "parameter)")
        bounds[name] = (float(pair[0]), float(pair[1]))
    missing = [n for n in settings.free if n not in start]
    if missing:
        raise ConfigError(f"start: start values missing for free parameter(s) "
                          f"{', '.join(missing)}; allowed: a number for each name in fit.free")
    targets = raw.get("targets", {})
    if not isinstance(targets, dict):
        raise ConfigError("targets: must be a table [targets]")
    targets = {k: check_value("targets", k, KeySpec(NUMBER), v) for k, v in targets.items()}
    case = raw.get("case", {})
    if not isinstance(case, dict):
        raise ConfigError("case: must be a table [case]")
    return FitConfig(settings, start, base, bounds, targets, dict(case))


def load_fit_config(path) -> FitConfig:
    """Read and validate a fit config file (`FitConfigError`, prefixed by the path)."""
    try:
        text = read_text(path)
    except ConfigError as err:
        raise FitConfigError(str(err)) from None
    try:
        return fit_config(parse_toml(text))
    except ConfigError as err:
        raise FitConfigError(f"{path}: {err}") from None


def build_case(config: FitConfig | Mapping, base_dir=None):
    """The case object and a ``response(values) -> dict`` for plotting fitted vs target.

    Args:
      config: a `FitConfig`, or the parsed TOML of one (validated here).
      base_dir: where relative paths of the fit config resolve from.
    """
    from .. import elastic, fit_cases, units
    from ..membrane import MembraneParams

    if not isinstance(config, FitConfig):
        try:
            config = fit_config(config)
        except ConfigError as err:
            raise FitConfigError(str(err)) from None
    kind = config.fit.case
    base = MembraneParams(**config.base)
    targets = dict(config.targets)
    options = dict(config.case)
    if kind == "sheet":
        needed = {"E_t", "E_l", "nu_lt", "G"}
        if not set(targets) <= needed or not targets:
            raise FitConfigError(f"sheet targets must be a subset of {sorted(needed)}, got "
                                 f"{sorted(targets)}")
        if needed <= set(targets):
            elastic.check_stability(targets["E_t"], targets["E_l"], targets["nu_lt"],
                                    targets["G"])
        case = _construct(fit_cases.SheetCase, options, targets, base)
        return case, case.measure
    if kind == "nonlinear":
        strains = options.pop("strains", [0.02, 0.05, 0.1, 0.15])
        truth = base._replace(**targets)      # targets: the known a3, a4 (and moduli)
        reference = _construct(fit_cases.NonlinearSheetCase, options, truth, strains)
        case = fit_cases.NonlinearSheetCase(base, strains, **options,
                                            targets=reference.measure({}))
        return case, case.measure
    if kind == "gv":
        # Defaults: Table S3 in the GV unit set for the fixed moduli and the targets
        # (E_l = E_l^3D h f_scale, G = mu as the paper estimates it).
        table = units.gv_parameters()
        defaults = {k: table[k].model for k in ("area_modulus", "shear_modulus",
                                               "longitudinal_shear", "anisotropic_stiffness",
                                               "bending")}
        base = MembraneParams(**{**defaults, **config.base})
        el = units.GV_UNITS.to_model(
            units.GVInputs().young_l_3d * units.GVInputs().thickness * units.GV_UNITS.f_scale,
            "N/m")
        targets = {"E_l": el, "G": table["longitudinal_shear"].model, **targets}
        case = _construct(fit_cases.GasVesicleCase, options, targets, base)
        return case, case.measure
    if kind == "gv_collapse":
        from ..mechanics.collapse import gv_wall
        base = gv_wall(140.0)[1]._replace(**config.base)
        case = _construct(fit_cases.CollapseCase, options, targets, base)
        return case, case.measure
    # the coupled run: [case] system names its config (relative to the fit config);
    # [base] overrides the shell's membrane parameters, [targets] are the truth
    system = options.pop("system", None)
    if system is None:
        raise FitConfigError("case.system: missing; allowed: the path of a coupled run "
                             "config (a shell and a pressure load), e.g. "
                             "\"fit_dynamic_system.toml\"")
    path = pathlib.Path(system)
    if not path.is_absolute() and base_dir is not None:
        path = pathlib.Path(base_dir) / path
    from ..config import load_config

    system_config = load_config(path)       # read (and its mesh file) once, here
    fixed = {"config": system_config}
    if config.base:
        shell = system_config.shell
        fixed["base"] = MembraneParams(
            area_modulus=shell.area_modulus, shear_modulus=shell.shear_modulus,
            bending=shell.bending)._replace(**config.base)
    case = _construct(fit_cases.DynamicShellCase, options, **fixed)
    case.set_target(targets)
    return case, lambda values: {"volume": case.measure(values)["volume"]}


def _construct(cls, options, *args, **fixed):
    """``cls(*args, **options, **fixed)`` with an unknown [case] key reported as a config
    error (``fixed``: arguments the fit config sets elsewhere)."""
    import inspect
    allowed = [n for n in inspect.signature(cls).parameters
               if n not in ("targets", "base", "config")]
    unknown = set(options) - set(allowed)
    if unknown:
        raise FitConfigError(f"unknown key(s) case.{sorted(unknown)} for {cls.__name__}; "
                             f"allowed: {allowed}")
    return cls(*args, **options, **fixed)


def run_fit(config_path, out=None, quiet=False, force=False) -> dict:
    import jax
    # Equilibria are solved to ~1e-9 of the load and gradients checked at 1e-6:
    # fitting runs in float64.
    jax.config.update("jax_enable_x64", True)
    from .. import fit

    config = load_fit_config(config_path)
    settings = config.fit
    out_dir = pathlib.Path(out or settings.out)
    existing = [p for p in (out_dir / n for n in ("result.json", "best.json", "fit.png"))
                if p.exists()]
    if existing and not force:
        raise FitConfigError(f"output: {existing[0]} exists; allowed: a new --out, or "
                             "--force to overwrite")
    out_dir.mkdir(parents=True, exist_ok=True)
    case, response = build_case(config, pathlib.Path(config_path).parent)
    free = list(settings.free)
    start = {n: config.start[n] for n in free}
    result = fit.minimize(case.value_and_grad, start, bounds=dict(config.bounds),
                          log_space=free if settings.log_space else (),
                          max_iterations=settings.max_iterations,
                          progress=None if quiet else print,
                          checkpoint_path=out_dir / "best.json")
    summary = {"config": str(config_path), "case": settings.case, "start": start,
               "fitted": result.params, "loss": result.loss,
               "iterations": result.iterations, "evaluations": result.evaluations,
               "converged": result.converged, "message": result.message,
               "wall_time_s": result.wall_time,
               "targets": dict(config.targets)}
    if settings.case == "dynamic":
        summary["target_measurement"] = case.target_measurement
        summary["measured_at_fit"] = case.measure(result.params)
    if settings.case in ("sheet", "gv"):
        summary["measured_at_fit"] = response(result.params)
        summary["targets"] = case.targets
        summary["continuum_moduli_of_targets"] = _continuum(config, case)
    from ..io.jsonable import jsonable
    (out_dir / "result.json").write_text(json.dumps(
        jsonable({**summary, "history": result.history}), indent=2))
    _plot(out_dir, settings.case, result, case, response, start)
    if not quiet:
        print(f"{'converged' if result.converged else 'NOT converged'}: {result.message}")
        print(f"fitted {json.dumps(result.params)}  loss {result.loss:.3e}  "
              f"{result.iterations} iterations, {result.wall_time:.1f} s; wrote {out_dir}")
    return summary


def _continuum(config: FitConfig, case):
    """What S24-S27 give for the targets: the fit's distance from it is the cost of the
    discretisation (and of the finite strain of the measurement)."""
    from .. import fit_cases
    t = config.targets
    if {"E_t", "E_l", "nu_lt", "G"} <= set(t):
        return fit_cases.sheet_moduli_for(dict(t))
    if config.fit.case == "gv":
        from .. import elastic
        b = case.base
        et = float(elastic.orthotropic_constants(b.area_modulus, b.shear_modulus,
                                                 b.longitudinal_shear,
                                                 b.anisotropic_stiffness)[0])
        nu = float(elastic.orthotropic_constants(b.area_modulus, b.shear_modulus,
                                                 b.longitudinal_shear,
                                                 b.anisotropic_stiffness)[2])
        return fit_cases.sheet_moduli_for({"E_t": et, "E_l": case.targets["E_l"],
                                           "nu_lt": nu, "G": case.targets["G"]})
    return None


def _plot(out_dir, kind, result, case, response, start):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    losses = [h["loss"] for h in result.history]
    ax1.semilogy(np.arange(1, len(losses) + 1), losses, ".-")
    ax1.set_xlabel("evaluation")
    ax1.set_ylabel("loss")
    ax1.set_title(f"{kind}: loss history")
    keys = sorted(case.targets)
    fitted = response(result.params)
    initial = response(start)
    idx = np.arange(len(keys))
    ax2.bar(idx - 0.25, [initial[k] / case.targets[k] for k in keys], 0.25, label="start")
    ax2.bar(idx, [fitted[k] / case.targets[k] for k in keys], 0.25, label="fitted")
    ax2.axhline(1.0, color="k", lw=0.8)
    ax2.set_xticks(idx, keys, rotation=30)
    ax2.set_ylabel("measured / target")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "fit.png", dpi=120)
    plt.close(fig)


def add_fit_parser(subparsers) -> None:
    p = subparsers.add_parser("fit", help="fit membrane parameters to targets (configs/fit_*.toml)")
    p.add_argument("config", help="fit config (TOML)")
    p.add_argument("--out", default=None, help="output folder (default: fit.out of the config)")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    p.add_argument("--force", action="store_true", help="overwrite an earlier result")
    p.set_defaults(func=lambda args: (run_fit(args.config, args.out, args.quiet,
                                              args.force), 0)[1])
