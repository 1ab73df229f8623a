"""The section and load records of a run config, and their validation.

One frozen record per TOML section (`SystemConfig`, `ShellConfig`, `FluidConfig`,
`DPDConfig`, `RunConfig`, `OutputConfig`) and per ``[[load]]`` type (`PressureLoad`,
`TweezersLoad`, `TorsionLoad`, `ForceLoad`); each field is a TOML key (`toml_key`). The
checks that span keys or sections sit here too: Table S3 defaults and elastic stability
of the shell (`shell_record`), the mesh file read once, the chunking of ``[run]``
(`check_run`), the shell's fit in the box (`check_shell_fits`), the pair tables over
`dpdjax.dpd.defaults` (`dpd_record`) and the loads (`check_loads`).
`dpdjax.config.parse_config` calls them in order.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Mapping
from typing import Any, Union

from .boundary import BoundaryConfig
from .keys import NUMBER, REQUIRED, ConfigError, KeySpec, check_section, schema, toml_key

SHELL_KINDS = ("emb", "gv", "none")


class _Section:
    """Base of the section records."""

    def to_dict(self) -> dict:
        """``{key: value}`` of the TOML keys (what `Config.to_json` stores)."""
        return {key: getattr(self, key) for key in schema(self)}


# --------------------------------------------------------------------------- records
Vec3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SystemConfig(_Section):
    """``[system]``."""

    shell: str = toml_key(str, REQUIRED, SHELL_KINDS, "which shell sits in the box")
    box: Vec3 = toml_key("vec3", REQUIRED, "positive", "box sides in r_c (Table S2: 25)")
    kT: float = toml_key(NUMBER, 1.0, "positive", "k_BT_0 (energy unit)")
    seed: int = toml_key(int, 0, "seed", "seed of placement, velocities and noise")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ShellConfig(_Section):
    """``[shell]`` with every value resolved (Table S3 defaults for the kind filled in;
    keys of the other kind None). ``mesh``: the closed mesh read from ``mesh_file``
    (None for a generated shell), read once by the validator."""

    center: Vec3 | None = toml_key("vec3", None, None, "shell centre (default: box centre)")
    mesh_file: str | None = toml_key(str, None, None,
                                     "closed OFF/PLY mesh instead of the generator")
    radius: float | None = toml_key(NUMBER, None, "positive", "EMB radius R_0")
    level: int | None = toml_key(int, None, "nonnegative", "EMB icosphere subdivision level")
    diameter: float | None = toml_key(NUMBER, None, "positive", "GV diameter D_0")
    height: float | None = toml_key(NUMBER, None, "positive", "GV height H")
    cone_height: float | None = toml_key(NUMBER, None, "positive", "GV cone height H_cone")
    edge_length: float | None = toml_key(NUMBER, None, "positive", "GV mesh edge length")
    thickness: float = toml_key(NUMBER, None, "positive", "shell thickness h")
    mass_density: float = toml_key(NUMBER, None, "positive", "shell mass density rho_s")
    area_modulus: float = toml_key(NUMBER, None, None, "K_a")
    shear_modulus: float = toml_key(NUMBER, None, None, "mu")
    longitudinal_shear: float | None = toml_key(NUMBER, None, None, "mu_L (GV)")
    anisotropic_stiffness: float = toml_key(NUMBER, None, None, "c (GV)")
    bending: float = toml_key(NUMBER, None, "nonnegative", "Kantor kappa_b")
    bending_anisotropy: float = toml_key(NUMBER, 0.0, "nonnegative",
                                         "Delta kappa_b: hinge stiffness kappa_b + Delta "
                                         "kappa_b cos^2 phi, phi the hinge's angle to the "
                                         "axis (dpdjax.membrane.kantor)")
    spontaneous_angle: float | None = toml_key(NUMBER, None, None,
                                               "one theta0 (rad) for every pair, Mirheo's "
                                               "convention (default: each pair's from the "
                                               "mesh, S33)")
    hold_axis: bool = toml_key(bool, False, None, "GV: differentiate with m held (S39)")
    mesh: Any = dataclasses.field(default=None, compare=False, repr=False)


@dataclasses.dataclass(frozen=True, kw_only=True)
class FluidConfig(_Section):
    """``[fluid]`` (``gas_mass_density`` resolved from Table S3)."""

    water_density: float = toml_key(NUMBER, 3.0, "positive", "water number density")
    gas_density: float = toml_key(NUMBER, 3.0, "positive", "gas number density")
    gas_mass_density: float = toml_key(NUMBER, None, "positive",
                                       "gas mass density (Table S3)")
    exclusion: float = toml_key(NUMBER, 0.8, "nonnegative",
                                "no fluid bead closer than this to a shell vertex at build "
                                "time")
    gas_calibration_steps: int = toml_key(int, 300, "nonnegative",
                                          "relaxation steps before the gas count is scaled "
                                          "to give gas_density in the shell's bulk (0: off)")


PairTable = Mapping[tuple[str, str], float]


@dataclasses.dataclass(frozen=True, kw_only=True)
class DPDConfig(_Section):
    """``[dpd]``. ``kernel_power``, ``conservative``, ``dissipative``: resolved
    ``{(name_a, name_b): value}`` tables (sorted names) of every pair of the species
    present, the given values over `dpdjax.dpd.defaults`."""

    kernel_power: PairTable = toml_key("pairs", None, None,
                                       "k of S80: a number (every pair) or a table of "
                                       "'a_b' keys")
    conservative: PairTable = toml_key(dict, None, None, "a_ab by 'a_b' key")
    dissipative: PairTable = toml_key(dict, None, None, "gamma_ab by 'a_b' key")
    skin: float = toml_key(NUMBER, 0.3, "nonnegative", "neighbor-list skin")
    neighbor_builder: str = toml_key(str, "cells", ("cells", "jax-md"),
                                     "neighbor-list builder (dpdjax.dpd.neighbors)")
    noise: str = toml_key(str, "gaussian", ("gaussian", "uniform", "threefry-gaussian",
                                            "threefry-uniform"),
                          "pair noise: distribution and generator (dpdjax.dpd.noise)")
    viscosity_scaling: str = toml_key(str, "f_scale", ("f_scale", "sqrt_f_scale", "none"),
                                      "how gamma_ww and gamma_gg follow the physical "
                                      "viscosities (dpdjax.viscosity)")


PAIR_KEYS = ("conservative", "dissipative", "kernel_power")


@dataclasses.dataclass(frozen=True, kw_only=True)
class RunConfig(_Section):
    """``[run]``."""

    steps: int = toml_key(int, REQUIRED, "positive_int", "number of steps")
    dt: float = toml_key(NUMBER, REQUIRED, "positive", "time step (Table S2: 1e-4)")
    substeps: int = toml_key(int, 1, "positive_int",
                             "shell substeps per step (impulse multiple time stepping)")
    dtype: str = toml_key(str, "float64", ("float64", "float32"), "float precision")
    chunk_steps: int = toml_key(int, 100, "positive_int", "steps per compiled chunk")
    sample_every: int = toml_key(int, 100, "positive_int", "observable interval (steps)")
    frame_every: int = toml_key(int, 1000, "positive_int", "trajectory frame interval")
    checkpoint_every: int = toml_key(int, 10000, "positive_int", "checkpoint interval")
    leak_every: int = toml_key(int, 1000, "positive_int", "leak count interval")
    equilibrate_steps: int = toml_key(int, 400, "nonnegative",
                                      "fluid relaxation around the fixed shell before the "
                                      "run")
    equilibrate_dt: float = toml_key(NUMBER, 0.005, "positive", "time step of that relaxation")
    stability_check: bool = toml_key(bool, True, None,
                                     "refuse a dt above the stability bound at the start "
                                     "(dpdjax.step_bounds); false: run and report a blow-up")


@dataclasses.dataclass(frozen=True, kw_only=True)
class OutputConfig(_Section):
    """``[output]``."""

    path: str = toml_key(str, "out/run.h5", None, "HDF5 output file")
    plot: bool = toml_key(bool, True, None, "write a PNG of volume and pressure vs time")


class _Load(_Section):
    """Base of the ``[[load]]`` records; ``type`` is the TOML ``type`` of each."""

    type = ""

    def to_dict(self) -> dict:
        return {**super().to_dict(), "type": self.type}


@dataclasses.dataclass(frozen=True, kw_only=True)
class PressureLoad(_Load):
    """``type = "pressure"``: a_ww(t) (`dpdjax.protocols.PressureSchedule`)."""

    type = "pressure"
    schedule: str = toml_key(str, REQUIRED, ("ramp", "step", "sinusoid"), "a_ww(t) shape")
    a_start: float = toml_key(NUMBER, 25.0, None, "a_ww before the load")
    a_end: float | None = toml_key(NUMBER, None, None, "ramp/step: a_ww after")
    amplitude: float | None = toml_key(NUMBER, None, None, "sinusoid: amplitude of a_ww")
    period: float | None = toml_key(NUMBER, None, "positive", "sinusoid: period (tau)")
    t_start: float = toml_key(NUMBER, 0.0, "nonnegative", "start time (tau)")
    t_end: float | None = toml_key(NUMBER, None, "nonnegative", "ramp: end time (tau)")


@dataclasses.dataclass(frozen=True, kw_only=True)
class TweezersLoad(_Load):
    """``type = "tweezers"`` (`dpdjax.protocols.Tweezers`, S65)."""

    type = "tweezers"
    force: float = toml_key(NUMBER, REQUIRED, None, "total force F_tot on each pole (S65)")
    groups: tuple[str, ...] | None = toml_key("list", None, None,
                                              "two vertex groups (default: the poles)")
    fraction: float = toml_key(NUMBER, 0.05, "positive",
                               "default poles: this fraction of the vertices at each end")
    axis: Vec3 = toml_key("vec3", (0.0, 0.0, 1.0), None, "pulling direction")


@dataclasses.dataclass(frozen=True, kw_only=True)
class TorsionLoad(_Load):
    """``type = "torsion"`` (`dpdjax.protocols.Torsion`, S3.3)."""

    type = "torsion"
    angle: float = toml_key(NUMBER, REQUIRED, None, "total twist theta (radians), S3.3")
    stiffness: float = toml_key(NUMBER, 1e4, "positive", "spring holding the twisted ends")
    groups: tuple[str, ...] = toml_key("list", ("cap_bottom", "cap_top"), None,
                                       "the two end groups")
    axis: Vec3 = toml_key("vec3", (0.0, 0.0, 1.0), None, "twist axis")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ForceLoad(_Load):
    """``type = "force"`` (`dpdjax.protocols.ConstantForce`)."""

    type = "force"
    group: str = toml_key(str, REQUIRED, None, "vertex group")
    force: Vec3 = toml_key("vec3", REQUIRED, None, "total force on the group")


Load = Union[PressureLoad, TweezersLoad, TorsionLoad, ForceLoad]

SECTIONS = {"system": SystemConfig, "shell": ShellConfig, "fluid": FluidConfig,
            "dpd": DPDConfig, "run": RunConfig, "output": OutputConfig,
            "boundary": BoundaryConfig}
_LOADS = {cls.type: cls for cls in (PressureLoad, TweezersLoad, TorsionLoad, ForceLoad)}
# {section: {key: KeySpec}}, from the records
SCHEMA: dict[str, dict[str, KeySpec]] = {name: schema(cls) for name, cls in SECTIONS.items()}
LOAD_SCHEMA: dict[str, dict[str, KeySpec]] = {name: schema(cls) for name, cls in _LOADS.items()}


def species_of(kind: str) -> tuple[str, ...]:
    """The species of a system with shell ``kind``: ``water`` first, then gas, shell."""
    return ("water",) if kind == "none" else ("water", "gas", "shell")


def table_s3(kind: str) -> dict:
    """``{name: model value}`` of Table S3 for shell ``kind`` (`dpdjax.units`)."""
    from dpdjax import units

    if kind == "emb":
        return {k: p.model for k, p in units.emb_parameters().items()}
    if kind == "gv":
        return {k: p.model for k, p in units.gv_parameters().items()}
    return {}


# Generator defaults that are not in Table S3.
_EMB_DEFAULT_LEVEL = 4       # 2,562 vertices, edge ~0.42 r_c (the resolution of the SI runs)


def shell_record(kind: str, shell: dict, base) -> ShellConfig | None:
    """The `ShellConfig` of the checked ``[shell]`` values: Table S3 defaults of the
    kind, elastic stability, and the mesh file read and checked (None for no shell)."""
    if kind == "none":
        return None
    from dpdjax import elastic
    from dpdjax.mesh import GV_DEFAULT_EDGE_LENGTH

    table = table_s3(kind)
    wanted = {"thickness": "thickness", "mass_density": "shell_density",
              "area_modulus": "area_modulus", "shear_modulus": "shear_modulus",
              "bending": "bending"}
    if kind == "emb":
        wanted.update(radius="radius")
        if shell["level"] is None:
            shell["level"] = _EMB_DEFAULT_LEVEL
        for key in ("diameter", "height", "cone_height", "edge_length",
                    "longitudinal_shear", "anisotropic_stiffness"):
            if shell[key] is not None:
                raise ConfigError(f"shell.{key}: a GV key given for shell = 'emb'; allowed: "
                                  "radius, level, thickness, mass_density, area_modulus, "
                                  "shear_modulus, bending, center, mesh_file")
        shell["longitudinal_shear"] = None
        shell["anisotropic_stiffness"] = 0.0
    else:
        wanted.update(diameter="diameter", height="height", cone_height="cone_height",
                      longitudinal_shear="longitudinal_shear",
                      anisotropic_stiffness="anisotropic_stiffness")
        for key in ("radius", "level"):
            if shell[key] is not None:
                raise ConfigError(f"shell.{key}: an EMB key given for shell = 'gv'; allowed: "
                                  "diameter, height, cone_height, edge_length, thickness, "
                                  "mass_density, area_modulus, shear_modulus, "
                                  "longitudinal_shear, anisotropic_stiffness, bending, "
                                  "hold_axis, center, mesh_file")
        if shell["edge_length"] is None:
            shell["edge_length"] = GV_DEFAULT_EDGE_LENGTH
    for key, table_key in wanted.items():
        if shell.get(key) is None:
            shell[key] = float(table[table_key])
    ka, mu = shell["area_modulus"], shell["shear_modulus"]
    try:
        if kind == "emb":
            young, poisson = elastic.isotropic_constants(ka, mu)
            if not (ka > 0 and mu > 0):
                raise ValueError(f"unstable isotropic material: need K_a > 0 and mu > 0, got "
                                 f"K_a = {ka}, mu = {mu}")
            elastic.check_isotropic_stability(float(young), float(poisson))
        else:
            et, el, nu, g = (float(v) for v in elastic.orthotropic_constants(
                ka, mu, shell["longitudinal_shear"], shell["anisotropic_stiffness"]))
            elastic.check_stability(et, el, nu, g)
    except ValueError as err:
        keys = "area_modulus, shear_modulus" + (
            ", longitudinal_shear, anisotropic_stiffness" if kind == "gv" else "")
        raise ConfigError(f"shell.{{{keys}}}: {err}; allowed: stable elastic constants "
                          "(SI text after S31)") from None
    mesh = None
    if shell["mesh_file"] is not None:
        path = pathlib.Path(shell["mesh_file"])
        if not path.is_absolute() and base is not None:
            path = pathlib.Path(base) / path
        # resolved, so a checkpoint's copy of the config finds the same file from anywhere
        shell["mesh_file"] = str(path.resolve())
        mesh = _read_mesh_file(path)
    return ShellConfig(**shell, mesh=mesh)


def _read_mesh_file(path: pathlib.Path):
    """The closed, inward-oriented mesh of ``shell.mesh_file`` (the one read of it)."""
    from dpdjax import mesh as meshlib

    if not path.exists():
        raise ConfigError(f"shell.mesh_file: {path} does not exist; allowed: an OFF or PLY "
                          "file")
    try:
        surface = meshlib.read_mesh(path)
    except (ValueError, OSError) as err:
        raise ConfigError(f"shell.mesh_file: {err}") from None
    if not surface.closed:
        raise ConfigError(f"shell.mesh_file: {path} is an open mesh "
                          f"({len(surface.boundary_edges)} boundary edges); allowed: a "
                          "closed surface")
    try:
        meshlib.validate(surface, closed=True)
    except ValueError as err:
        raise ConfigError(f"shell.mesh_file: {err}; allowed: a closed, inward-oriented "
                          "surface") from None
    return surface


def check_run(run: RunConfig, kind: str) -> None:
    """`ConfigError` unless ``[run]`` substeps and intervals fit the chunking."""
    if kind == "none" and run.substeps > 1:
        raise ConfigError(f"run.substeps: {run.substeps} without a shell; "
                          "allowed: 1 (the substeps integrate the shell's own force)")
    chunk = run.chunk_steps
    if run.steps % chunk:
        raise ConfigError(f"run.steps: {run.steps}; allowed: a multiple of "
                          f"run.chunk_steps = {chunk}")
    if chunk % run.sample_every:
        raise ConfigError(f"run.sample_every: {run.sample_every} does not divide "
                          f"run.chunk_steps = {chunk}; allowed: a divisor of chunk_steps")
    for key in ("frame_every", "checkpoint_every", "leak_every"):
        if getattr(run, key) % chunk:
            raise ConfigError(f"run.{key}: {getattr(run, key)}; allowed: a multiple of "
                              f"run.chunk_steps = {chunk}")


# Gap kept between a shell and its periodic image, in r_c: beyond r_c they cannot
# interact, and the fluid needs room to flow between them.
SHELL_IMAGE_GAP = 2.0


def shell_extent(kind: str, shell: ShellConfig) -> tuple[float, float, float]:
    """Size of the shell's bounding box (x, y, z) in r_c from its config values (the
    mesh file's own when there is one)."""
    if kind == "none":
        return (0.0, 0.0, 0.0)
    if shell.mesh is not None:
        v = shell.mesh.vertices
        return tuple(float(e) for e in v.max(0) - v.min(0))
    if kind == "emb":
        d = 2.0 * shell.radius
        return (d, d, d)
    return (shell.diameter, shell.diameter, shell.height)


def check_shell_fits(kind: str, system: SystemConfig, shell: ShellConfig | None) -> None:
    """`ConfigError` unless the shell and its periodic image keep `SHELL_IMAGE_GAP`."""
    if kind == "none":
        return
    for axis, side, size in zip("xyz", system.box, shell_extent(kind, shell)):
        need = size + SHELL_IMAGE_GAP
        if side < need:
            raise ConfigError(
                f"system.box: side {axis} = {side:g} is too small for the {kind} shell "
                f"(extent {size:g} r_c); allowed: box side >= extent + {SHELL_IMAGE_GAP:g} "
                f"= {need:g}")


def dpd_record(dpd: dict, species: tuple[str, ...], kind: str = "none") -> DPDConfig:
    """The `DPDConfig` of the checked ``[dpd]`` values: given pair values over the
    defaults (`dpdjax.dpd.defaults`), for every pair of ``species``. With a shell
    (``kind`` "emb" or "gv") the default ``gamma_ww`` and ``gamma_gg`` are the frictions
    that give the fluids their scaled physical viscosities in that unit set
    (`dpdjax.viscosity.phase_frictions`, at the pairs' ``a`` and ``k``); a pair given
    in ``[dpd.dissipative]`` keeps its value."""
    from dpdjax.dpd import defaults

    conservative = _pair_table("dpd.conservative", dpd["conservative"],
                               defaults.DEFAULT_CONSERVATIVE, species, signed=True)
    dissipative = _pair_table("dpd.dissipative", dpd["dissipative"],
                              defaults.DEFAULT_DISSIPATIVE, species, signed=False)
    given_k = dpd["kernel_power"]
    kernel_power = _pair_table("dpd.kernel_power",
                               None if isinstance(given_k, float) else given_k,
                               defaults.DEFAULT_KERNEL_POWER, species, signed=False,
                               positive=True)
    if isinstance(given_k, float):   # one number: every pair
        kernel_power = dict.fromkeys(kernel_power, given_k)
    if kind in ("emb", "gv"):
        _viscous_defaults(kind, dpd, conservative, dissipative, kernel_power)
    return DPDConfig(**{**dpd, "conservative": conservative, "dissipative": dissipative,
                        "kernel_power": kernel_power})


def _viscous_defaults(kind: str, dpd: dict, conservative: dict, dissipative: dict,
                      kernel_power: dict) -> None:
    """Put the viscosity-matched gamma_ww, gamma_gg into ``dissipative`` where not given."""
    from dpdjax import viscosity

    given = {tuple(sorted(key.split("_"))) for key in (dpd["dissipative"] or {})}
    ww, gg = ("water", "water"), ("gas", "gas")
    missing = [p for p in (ww, gg) if p in dissipative and p not in given]
    if not missing:
        return
    # an unreachable target comes back as a note (phase_frictions), refused below
    frictions = viscosity.phase_frictions(
        kind, dpd["viscosity_scaling"], a_ww=conservative[ww],
        a_gg=conservative.get(gg, 25.0), k_ww=kernel_power[ww],
        k_gg=kernel_power.get(gg, 1.0))
    for f in frictions:
        pair = tuple(sorted(f.pair.split("_")))
        if pair not in missing:
            continue
        if f.gamma is None:
            raise ConfigError(f"dpd.dissipative.{f.pair}: no viscosity-matched default "
                              f"({dpd['viscosity_scaling']} scaling): {f.note}; set it "
                              "explicitly")
        dissipative[pair] = round(f.gamma, 4)


def _pair_table(where: str, given, defaults, species, signed: bool,
                positive: bool = False) -> dict:
    table = {}
    present = [(a, b) for i, a in enumerate(species) for b in species[i:]]
    for a, b in present:
        key = tuple(sorted((a, b)))
        table[key] = defaults[key]
    if given:
        allowed = sorted({f"{a}_{b}" for a, b in present} | {f"{b}_{a}" for a, b in present})
        for key, value in given.items():
            parts = key.split("_")
            pair = tuple(sorted(parts)) if len(parts) == 2 else None
            if pair not in table:
                raise ConfigError(f"{where}.{key}: unknown species pair; allowed: "
                                  f"{', '.join(allowed)}")
            if isinstance(value, bool) or not isinstance(value, NUMBER) or not math.isfinite(
                    value):
                raise ConfigError(f"{where}.{key}: {value!r}; allowed: a finite number")
            if positive and not value > 0:
                raise ConfigError(f"{where}.{key}: {value}; allowed: k > 0")
            if not signed and value < 0:
                raise ConfigError(f"{where}.{key}: {value}; allowed: gamma >= 0")
            table[pair] = float(value)
    return table


def check_loads(loads, kind: str) -> tuple:
    """The load records of the ``[[load]]`` tables, in order (`ConfigError` on any)."""
    if not (isinstance(loads, list) and all(isinstance(x, dict) for x in loads)):
        raise ConfigError("load: must be an array of tables [[load]]")
    out = []
    for n, load in enumerate(loads):
        where = f"load[{n}]"
        load = dict(load)
        kind_ = load.pop("type", None)
        if kind_ not in _LOADS:
            raise ConfigError(f"{where}.type: {kind_!r}; allowed: "
                              f"{', '.join(map(repr, _LOADS))}")
        values = check_section(where, _LOADS[kind_], load)
        if kind_ == "pressure":
            _check_pressure_load(where, values)
        elif kind == "none":
            raise ConfigError(f"{where}.type: {kind_!r} acts on shell vertices; allowed "
                              "with system.shell = 'none': 'pressure'")
        out.append(_LOADS[kind_](**values))
    return tuple(out)


def _check_pressure_load(where: str, values: dict) -> None:
    schedule = values["schedule"]
    needs = {"ramp": ("a_end", "t_end"), "step": ("a_end",),
             "sinusoid": ("amplitude", "period")}[schedule]
    for key in needs:
        if values[key] is None:
            raise ConfigError(f"{where}.{key}: missing for schedule = '{schedule}'; "
                              "allowed: a number")
    if schedule == "ramp" and values["t_end"] <= values["t_start"]:
        raise ConfigError(f"{where}.t_end: {values['t_end']}; allowed: t_end > t_start = "
                          f"{values['t_start']}")
