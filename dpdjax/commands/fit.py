"""``dpdjax fit CONFIG``: fit membrane parameters to targets through a simulated experiment.

The config is TOML (see ``configs/fit_*.toml``)::

    [fit]
    case = "sheet"            # "sheet" (S3.1), "nonlinear" (S9 a3/a4), "gv" (S3.3),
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

Progress is printed per iteration (iteration, loss, |grad|, parameters); the best
parameters so far are written to ``OUT/best.json`` after every evaluation, so a crash
or a NaN loss loses nothing.
"""

from __future__ import annotations

import json
import pathlib
import tomllib

_FIT_KEYS = {"case", "free", "log_space", "max_iterations", "out"}
_SECTIONS = {"fit", "start", "base", "targets", "case", "bounds"}
_CASES = ("sheet", "nonlinear", "gv", "dynamic")


class FitConfigError(ValueError):
    """A fit config that cannot be run (one line, names the field)."""


def load_fit_config(path) -> dict:
    try:
        raw = tomllib.loads(pathlib.Path(path).read_text())
    except FileNotFoundError:
        raise FitConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise FitConfigError(f"{path}: not valid TOML ({err})") from None
    unknown = set(raw) - _SECTIONS
    if unknown:
        raise FitConfigError(f"{path}: unknown section(s) {sorted(unknown)}; allowed: "
                             f"{sorted(_SECTIONS)}")
    fit = raw.get("fit")
    if fit is None:
        raise FitConfigError(f"{path}: missing section [fit]")
    unknown = set(fit) - _FIT_KEYS
    if unknown:
        raise FitConfigError(f"{path}: unknown key(s) fit.{sorted(unknown)}; allowed: "
                             f"{sorted(_FIT_KEYS)}")
    if fit.get("case") not in _CASES:
        raise FitConfigError(f"{path}: fit.case = {fit.get('case')!r}; allowed: {_CASES}")
    free = fit.get("free")
    if not (isinstance(free, list) and free and all(isinstance(n, str) for n in free)):
        raise FitConfigError(f"{path}: fit.free must be a non-empty list of parameter names")
    from ..membrane import MembraneParams
    for section in ("start", "base"):
        for name, value in raw.get(section, {}).items():
            if name not in MembraneParams._fields:
                raise FitConfigError(f"{path}: {section}.{name} is not a membrane parameter; "
                                     f"allowed: {list(MembraneParams._fields)}")
            if not isinstance(value, (int, float)):
                raise FitConfigError(f"{path}: {section}.{name} must be a number, got {value!r}")
    for name, pair in raw.get("bounds", {}).items():
        if name not in free:
            raise FitConfigError(f"{path}: bounds.{name} is not a free parameter; free: {free}")
        if not (isinstance(pair, list) and len(pair) == 2
                and all(isinstance(v, (int, float)) for v in pair) and pair[0] < pair[1]):
            raise FitConfigError(f"{path}: bounds.{name} must be [low, high] with low < high, "
                                 f"got {pair!r}")
        if fit.get("log_space", True) and pair[1] <= 0:
            raise FitConfigError(f"{path}: bounds.{name} = {pair}: a log-space parameter "
                                 "needs high > 0")
    missing = [n for n in free if n not in raw.get("start", {})]
    if missing:
        raise FitConfigError(f"{path}: start values missing for free parameter(s) {missing}")
    for name in free:
        if name not in MembraneParams._fields:
            raise FitConfigError(f"{path}: fit.free names unknown parameter {name!r}")
    return raw


def build_case(raw: dict, base_dir=None):
    """The case object and a ``response(values) -> dict`` for plotting fitted vs target
    (``base_dir``: where relative paths of the fit config resolve from)."""
    from .. import elastic, fit_cases, units
    from ..membrane import MembraneParams

    kind = raw["fit"]["case"]
    base = MembraneParams(**{k: float(v) for k, v in raw.get("base", {}).items()})
    targets = {k: float(v) for k, v in raw.get("targets", {}).items()}
    options = raw.get("case", {})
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
        base = MembraneParams(**{**defaults, **raw.get("base", {})})
        el = units.GV_UNITS.to_model(
            units.GVInputs().young_l_3d * units.GVInputs().thickness * units.GV_UNITS.f_scale,
            "N/m")
        targets = {"E_l": el, "G": table["longitudinal_shear"].model, **targets}
        case = _construct(fit_cases.GasVesicleCase, options, targets, base)
        return case, case.measure
    # the coupled run: [case] system names its config (relative to the fit config);
    # [base] overrides the shell's membrane parameters, [targets] are the truth
    options = dict(options)
    system = options.pop("system", None)
    if system is None:
        raise FitConfigError("case.system: missing; allowed: the path of a coupled run "
                             "config (a shell and a pressure load), e.g. "
                             "\"fit_dynamic_system.toml\"")
    path = pathlib.Path(system)
    if not path.is_absolute() and base_dir is not None:
        path = pathlib.Path(base_dir) / path
    fixed = {"config": path}
    if raw.get("base"):
        from ..config import load_config

        shell = load_config(path).shell
        fixed["base"] = MembraneParams(
            area_modulus=shell["area_modulus"], shear_modulus=shell["shear_modulus"],
            bending=shell["bending"])._replace(**{k: float(v) for k, v in raw["base"].items()})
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

    raw = load_fit_config(config_path)
    settings = raw["fit"]
    out_dir = pathlib.Path(out or settings.get("out", "out/fit"))
    existing = [p for p in (out_dir / n for n in ("result.json", "best.json", "fit.png"))
                if p.exists()]
    if existing and not force:
        raise FitConfigError(f"output: {existing[0]} exists; allowed: a new --out, or "
                             "--force to overwrite")
    out_dir.mkdir(parents=True, exist_ok=True)
    case, response = build_case(raw, pathlib.Path(config_path).parent)
    free = settings["free"]
    start = {n: float(raw["start"][n]) for n in free}
    bounds = {n: tuple(float(v) for v in pair) for n, pair in raw.get("bounds", {}).items()}
    result = fit.minimize(case.value_and_grad, start, bounds=bounds,
                          log_space=free if settings.get("log_space", True) else (),
                          max_iterations=int(settings.get("max_iterations", 100)),
                          progress=None if quiet else print,
                          checkpoint_path=out_dir / "best.json")
    summary = {"config": str(config_path), "case": settings["case"], "start": start,
               "fitted": result.params, "loss": result.loss,
               "iterations": result.iterations, "evaluations": result.evaluations,
               "converged": result.converged, "message": result.message,
               "wall_time_s": result.wall_time,
               "targets": raw.get("targets", {})}
    if settings["case"] == "dynamic":
        summary["target_measurement"] = case.target_measurement
        summary["measured_at_fit"] = case.measure(result.params)
    if settings["case"] in ("sheet", "gv"):
        summary["measured_at_fit"] = response(result.params)
        summary["targets"] = case.targets
        summary["continuum_moduli_of_targets"] = _continuum(raw, case)
    from ..io.jsonable import jsonable
    (out_dir / "result.json").write_text(json.dumps(
        jsonable({**summary, "history": result.history}), indent=2))
    _plot(out_dir, settings["case"], result, case, response, start)
    if not quiet:
        print(f"{'converged' if result.converged else 'NOT converged'}: {result.message}")
        print(f"fitted {json.dumps(result.params)}  loss {result.loss:.3e}  "
              f"{result.iterations} iterations, {result.wall_time:.1f} s; wrote {out_dir}")
    return summary


def _continuum(raw, case):
    """What S24-S27 give for the targets: the fit's distance from it is the cost of the
    discretisation (and of the finite strain of the measurement)."""
    from .. import fit_cases
    t = raw.get("targets", {})
    if {"E_t", "E_l", "nu_lt", "G"} <= set(t):
        return fit_cases.sheet_moduli_for(t)
    if raw["fit"]["case"] == "gv":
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
