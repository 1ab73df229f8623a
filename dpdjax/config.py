"""Run configuration: TOML (stdlib ``tomllib``), validated once, here, at the edge.

A config is data. `load_config` / `parse_config` turn a TOML file or string into a frozen
`Config` of typed records, one per section (`SystemConfig`, `ShellConfig`,
`FluidConfig`, `DPDConfig`, `RunConfig`, `OutputConfig`, and a load record per
``[[load]]``: `PressureLoad`, `TweezersLoad`, `TorsionLoad`, `ForceLoad`); every problem
is a one-line `ConfigError` (a `ValueError`) that names the field and the allowed
values, raised before anything is built or written. The library below
(`dpdjax.system`, `dpdjax.protocols`, the run driver) trusts a `Config` and reads its
attributes (``config.run.dt``).

Each record's fields are its TOML keys: a field made by `toml_key` carries the key's
type, default, check and doc (`KeySpec`), and `check_section` validates a TOML table
against them. ``dpdjax fit`` validates its own sections with the same machinery
(`dpdjax.commands.fit`).

Layout (every section and key is listed in `SCHEMA`; see ``configs/*.toml``)::

    [system]  shell = "emb" | "gv" | "none"; box = [Lx, Ly, Lz] (r_c); kT; seed
    [shell]   geometry (radius/level or diameter/height/cone_height/edge_length, or a
              closed OFF/PLY ``mesh_file``), thickness, mass_density, moduli
              (area_modulus, shear_modulus, longitudinal_shear, anisotropic_stiffness,
              bending); defaults: Table S3 for the chosen shell (`dpdjax.units`)
    [fluid]   water_density, gas_density (number densities, 1/r_c^3; gas_density is
              the bulk density inside the shell, reached by gas_calibration_steps),
              gas_mass_density (m/r_c^3; default Table S3), exclusion (r_c)
    [dpd]     kernel_power; [dpd.conservative] / [dpd.dissipative]: "a_b" keys, e.g.
              water_shell = 100.0 (either order; every present pair defaults to
              `dpdjax.dpd.defaults`, where the defaults and their reasons are)
    [run]     steps, dt, substeps, dtype, chunk_steps, sample_every, frame_every,
              checkpoint_every, leak_every, equilibrate_steps, equilibrate_dt (fluid relaxation around the
              fixed shell before step 0, `dpdjax.runner.Job.relax_fluid`)
    [output]  path (HDF5; the XDMF and the plot sit beside it), plot
    [[load]]  protocol terms, see `dpdjax.protocols` (type = "pressure", "tweezers",
              "torsion", "force")

A ``mesh_file`` is read, checked (closed, inward-oriented) and measured (does it fit the
box) once, here: the `ShellConfig` carries the loaded `dpdjax.mesh.Mesh` to the builder,
so the run uses exactly the surface that was validated, and a restart or a fit that
builds the system again reads nothing more.

What a config stores (`Config.to_json`, the ``config_json`` of trajectories and
checkpoints) is every value with defaults filled in; `Config.same_system` compares a
stored one with a config for a restart.

Stability note (measured by power iteration on the membrane Hessian, `experiments`
README section): the highest membrane frequency of the Table S3 EMB on the level-4
icosphere is omega_max = 1.4e4 / tau, so dt = 1e-4 (Table S2) gives omega dt = 1.40,
below velocity-Verlet's limit of 2; level 3: 0.67; GV (edge 0.275): 0.77.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping
from typing import Any, Union

__all__ = [
    "ConfigError",
    "Config",
    "SystemConfig",
    "ShellConfig",
    "FluidConfig",
    "DPDConfig",
    "RunConfig",
    "OutputConfig",
    "PressureLoad",
    "TweezersLoad",
    "TorsionLoad",
    "ForceLoad",
    "Load",
    "SCHEMA",
    "LOAD_SCHEMA",
    "KeySpec",
    "REQUIRED",
    "NUMBER",
    "toml_key",
    "schema",
    "check_value",
    "check_section",
    "check_sections",
    "parse_toml",
    "read_text",
    "load_config",
    "parse_config",
    "SHELL_KINDS",
]

SHELL_KINDS = ("emb", "gv", "none")
_PAIR_DEFAULTS = ("DEFAULT_CONSERVATIVE", "DEFAULT_DISSIPATIVE", "DEFAULT_KERNEL_POWER")


def __getattr__(name):
    # DEFAULT_CONSERVATIVE, DEFAULT_DISSIPATIVE, DEFAULT_KERNEL_POWER for older importers.
    # Their home is dpdjax.dpd.defaults, imported on first use: the dpd package imports
    # jax, and the CLI's parser imports this module (`dpdjax params` must start fast).
    if name in _PAIR_DEFAULTS:
        from dpdjax.dpd import defaults

        return getattr(defaults, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class ConfigError(ValueError):
    """A config that cannot be run: one line naming the field and the allowed values."""


# --------------------------------------------------------------------------- key schema
REQUIRED = object()     # a key without a default: it must be given
NUMBER = (int, float)   # an int or a float (not a bool), stored as a float


@dataclasses.dataclass(frozen=True)
class KeySpec:
    """What a TOML key may hold.

    Attributes:
      kind: python type(s) accepted (``NUMBER`` for int or float), or ``"vec3"`` (3
        numbers), ``"list"`` (strings), ``"pairs"`` (a number or a table of ``"a_b"``
        keys).
      default: `REQUIRED`, or the value when the key is absent (None: optional).
      check: None, ``"positive"``, ``"nonnegative"``, ``"positive_int"``,
        ``"nonempty"``, ``"seed"``, or a tuple of the allowed values.
      doc: what the key is (shown when a required key is missing).
    """

    kind: Any
    default: Any = REQUIRED
    check: Any = None
    doc: str = ""


def toml_key(kind, default=REQUIRED, check=None, doc="") -> Any:
    """A record field that is a TOML key (`KeySpec` in the field's metadata)."""
    return dataclasses.field(metadata={"key": KeySpec(kind, default, check, doc)})


def schema(record) -> dict[str, KeySpec]:
    """``{key: KeySpec}`` of a record type (or instance), in field order."""
    return {f.name: f.metadata["key"] for f in dataclasses.fields(record)
            if "key" in f.metadata}


class _Section:
    """Base of the section records. ``record["key"]``, ``record.get("key")`` and
    ``record.keys()`` read the TOML keys as the dict sections that the records replaced
    did, for callers not yet moved to attributes."""

    def __getitem__(self, key: str):
        if key not in schema(self) and key != "type":
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        try:
            return self[key]
        except KeyError:
            return default

    def keys(self):
        return schema(self).keys()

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


_PAIR_KEYS = ("conservative", "dissipative", "kernel_power")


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

_SECTIONS = {"system": SystemConfig, "shell": ShellConfig, "fluid": FluidConfig,
             "dpd": DPDConfig, "run": RunConfig, "output": OutputConfig}
_LOADS = {cls.type: cls for cls in (PressureLoad, TweezersLoad, TorsionLoad, ForceLoad)}
# {section: {key: KeySpec}}, from the records
SCHEMA: dict[str, dict[str, KeySpec]] = {name: schema(cls) for name, cls in _SECTIONS.items()}
LOAD_SCHEMA: dict[str, dict[str, KeySpec]] = {name: schema(cls) for name, cls in _LOADS.items()}
# Sections that make the system: a restart must match them (and run.dtype).
_SYSTEM_SECTIONS = ("system", "shell", "fluid", "dpd", "load")


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated configuration.

    Attributes:
      system, shell, fluid, dpd, run, output: the section records, defaults filled in
        (shell values from Table S3 for the chosen kind; ``shell`` is None for
        ``system.shell = "none"``).
      loads: tuple of load records (`PressureLoad`, ...), in the file's order.
      source: TOML text that parses to this config: the file's (`replace_run` writes a
        new one).

    Properties: ``species`` (names present, ``water`` first, then gas, shell) and the pair
    tables ``conservative``, ``dissipative``, ``kernel_power`` of ``dpd``.
    """

    system: SystemConfig
    shell: ShellConfig | None
    fluid: FluidConfig
    dpd: DPDConfig
    run: RunConfig
    output: OutputConfig
    loads: tuple = ()
    source: str = ""

    @property
    def species(self) -> tuple[str, ...]:
        return _species(self.system.shell)

    @property
    def conservative(self) -> PairTable:
        return self.dpd.conservative

    @property
    def dissipative(self) -> PairTable:
        return self.dpd.dissipative

    @property
    def kernel_power(self) -> PairTable:
        return self.dpd.kernel_power

    def to_json(self) -> str:
        """Everything (defaults filled in) as JSON, for HDF5 attributes."""
        data = {"system": self.system.to_dict(),
                "shell": {} if self.shell is None else self.shell.to_dict(),
                "fluid": self.fluid.to_dict(), "run": self.run.to_dict(),
                "output": self.output.to_dict()}
        data["dpd"] = {k: v for k, v in self.dpd.to_dict().items() if k not in _PAIR_KEYS}
        for name in _PAIR_KEYS:
            data["dpd"][name] = {f"{a}_{b}": v for (a, b), v in getattr(self.dpd, name).items()}
        data["load"] = [load.to_dict() for load in self.loads]
        return json.dumps(data, default=list)

    def same_system(self, config_json: str) -> bool:
        """Whether a stored config (the ``config_json`` of a checkpoint or trajectory,
        `to_json`) describes this config's system: every section but ``[run]`` and
        ``[output]`` equal, and ``run.dtype`` too (a restart in another precision would
        not continue the same trajectory). Compared on the resolved JSON, not by
        re-parsing the saved TOML, so relative paths need not resolve from the current
        folder."""
        try:
            saved = json.loads(config_json)
        except ValueError:
            return False
        now = json.loads(self.to_json())
        return (isinstance(saved, dict) and isinstance(saved.get("run"), dict)
                and all(saved.get(k) == now[k] for k in _SYSTEM_SECTIONS)
                and saved["run"].get("dtype") == now["run"]["dtype"])

    def replace_run(self, **values) -> "Config":
        """A copy with some ``[run]`` values replaced (validated like the file's).

        Its `source` is the TOML with those values written in, so that a config parsed
        from it, e.g. with a ``[[load]]`` table appended, keeps them."""
        fields = schema(RunConfig)
        checked = {}
        for key, value in values.items():
            if key not in fields:
                raise ConfigError(f"run.{key}: unknown key; allowed: "
                                  f"{', '.join(sorted(fields))}")
            checked[key] = check_value("run", key, fields[key], value)
        run = dataclasses.replace(self.run, **checked)
        _check_run(run, self.system.shell)
        return dataclasses.replace(self, run=run, source=self._source_with_run(checked))

    def _source_with_run(self, values: Mapping) -> str:
        if not self.source:
            return ""
        raw = tomllib.loads(self.source)
        raw.setdefault("run", {}).update(values)
        if self.shell is not None and self.shell.mesh_file is not None:
            raw["shell"]["mesh_file"] = self.shell.mesh_file    # resolved: parses anywhere
        return ("# dpdjax.config: the config's TOML with [run] values replaced "
                "(Config.replace_run)\n" + _toml_text(raw))


def _species(kind: str) -> tuple[str, ...]:
    return ("water",) if kind == "none" else ("water", "gas", "shell")


# --------------------------------------------------------------------------- entry points
def read_text(path) -> str:
    """The text of a config file (`ConfigError` if it cannot be read)."""
    path = pathlib.Path(path)
    try:
        return path.read_text()
    except OSError as err:
        raise ConfigError(f"config: cannot read {path}: {err.strerror}") from None


def parse_toml(text: str) -> dict:
    """The tables of a TOML string (`ConfigError` if it is not TOML)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config: not valid TOML: {err}") from None


def load_config(path) -> Config:
    """Read and validate a TOML config file (`ConfigError` on any problem)."""
    path = pathlib.Path(path)
    return parse_config(read_text(path), base=path.parent)


def parse_config(text: str, base: pathlib.Path | None = None) -> Config:
    """Validate a TOML string; relative ``mesh_file`` paths resolve against ``base``."""
    raw = parse_toml(text)
    check_sections(raw, set(SCHEMA) | {"load"})
    sections = {name: check_section(name, cls, raw.get(name, {}))
                for name, cls in _SECTIONS.items()}
    kind = sections["system"]["shell"]
    if kind == "none" and any(v is not None for k, v in raw.get("shell", {}).items()):
        raise ConfigError("shell: a [shell] section needs system.shell = 'emb' or 'gv'; "
                          "allowed: omit [shell] for shell = 'none'")
    shell = _shell_record(kind, sections["shell"], base)
    fluid = sections["fluid"]
    if fluid["gas_mass_density"] is None:
        fluid["gas_mass_density"] = _table_s3(kind).get("gas_density", 1.0)
    run = RunConfig(**sections["run"])
    _check_run(run, kind)
    system = SystemConfig(**sections["system"])
    _check_shell_fits(kind, system, shell)
    dpd = _dpd_record(sections["dpd"], _species(kind))
    loads = _check_loads(raw.get("load", []), kind)
    return Config(system, shell, FluidConfig(**fluid), dpd, run,
                  OutputConfig(**sections["output"]), loads, text)


# --------------------------------------------------------------------------- checking
def _type_name(kind) -> str:
    if kind == "vec3":
        return "a list of 3 numbers"
    if kind == "list":
        return "a list of strings"
    if kind == "pairs":
        return "a number or a table of 'a_b' keys"
    if kind is NUMBER:
        return "a number"
    return {int: "an integer", str: "a string", bool: "true or false",
            dict: "a table"}[kind]


def check_value(section: str, key: str, spec: KeySpec, value):
    """``value`` of ``section.key`` checked against ``spec`` and normalised (numbers to
    float, vectors and lists to tuples); `ConfigError` naming ``section.key``."""
    where = f"{section}.{key}"
    kind = spec.kind
    if kind == "vec3":
        if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(
                isinstance(v, NUMBER) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        value = tuple(float(v) for v in value)
        if spec.check == "positive" and not all(v > 0 and math.isfinite(v) for v in value):
            raise ConfigError(f"{where}: {list(value)}; allowed: every entry > 0")
        return value
    if kind == "list":
        if not (isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        if spec.check == "nonempty" and not value:
            raise ConfigError(f"{where}: {list(value)}; allowed: a non-empty list of strings")
        return tuple(value)
    if kind == "pairs":
        if isinstance(value, dict):
            return dict(value)     # keys and values are checked by _pair_table
        if isinstance(value, bool) or not isinstance(value, NUMBER):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where}: {value}; allowed: {key} > 0")
        return float(value)
    if isinstance(value, bool) and kind is not bool:
        raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
    if not isinstance(value, kind):
        raise ConfigError(f"{where}: {value!r} ({type(value).__name__}); allowed: "
                          f"{_type_name(kind)}")
    if kind is NUMBER:
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {value}; allowed: a finite number")
    check = spec.check
    if isinstance(check, tuple) and value not in check:
        raise ConfigError(f"{where}: {value!r}; allowed: {', '.join(map(repr, check))}")
    if check == "positive" and not value > 0:
        raise ConfigError(f"{where}: {value}; allowed: {key} > 0")
    if check == "nonnegative" and not value >= 0:
        raise ConfigError(f"{where}: {value}; allowed: {key} >= 0")
    if check == "seed" and not 0 <= value < 2**32:
        # the pair noise is keyed on a uint32 seed (dpdjax.dpd.noise)
        raise ConfigError(f"{where}: {value}; allowed: 0 <= {key} < 2**32")
    if check == "positive_int" and not value >= 1:
        raise ConfigError(f"{where}: {value}; allowed: an integer >= 1")
    return value


def check_section(name: str, fields, given, unknown: str = "unknown key") -> dict:
    """The values of table ``name``: every key of ``fields`` (a record type or ``{key:
    KeySpec}``) checked (`check_value`) or defaulted; `ConfigError` on a key not in
    ``fields`` (``unknown`` says what it is not), a missing required key, or a
    ``given`` that is not a table."""
    if not isinstance(fields, Mapping):
        fields = schema(fields)
    if not isinstance(given, dict):
        raise ConfigError(f"{name}: must be a table [{name}]")
    for key in given:
        if key not in fields:
            raise ConfigError(f"{name}.{key}: {unknown}; allowed: "
                              f"{', '.join(sorted(fields))}")
    out = {}
    for key, spec in fields.items():
        if key in given:
            out[key] = check_value(name, key, spec, given[key])
        elif spec.default is REQUIRED:
            raise ConfigError(f"{name}.{key}: missing; allowed: {_type_name(spec.kind)}"
                              + (f" ({spec.doc})" if spec.doc else ""))
        else:
            out[key] = spec.default
    return out


def check_sections(raw: Mapping, allowed) -> None:
    """`ConfigError` if a TOML file has a section not in ``allowed``."""
    for key in raw:
        if key not in allowed:
            raise ConfigError(f"config: unknown section [{key}]; allowed: "
                              f"{', '.join(sorted(allowed))}")


def _table_s3(kind: str) -> dict:
    from dpdjax import units

    if kind == "emb":
        return {k: p.model for k, p in units.emb_parameters().items()}
    if kind == "gv":
        return {k: p.model for k, p in units.gv_parameters().items()}
    return {}


# Generator defaults that are not in Table S3.
_EMB_DEFAULT_LEVEL = 4       # 2,562 vertices, edge ~0.42 r_c (the resolution of the SI runs)


def _shell_record(kind: str, shell: dict, base) -> ShellConfig | None:
    """The `ShellConfig` of the checked ``[shell]`` values: Table S3 defaults of the
    kind, elastic stability, and the mesh file read and checked (None for no shell)."""
    if kind == "none":
        return None
    from dpdjax import elastic
    from dpdjax.mesh import GV_DEFAULT_EDGE_LENGTH

    table = _table_s3(kind)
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


def _check_run(run: RunConfig, kind: str) -> None:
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


def _check_shell_fits(kind: str, system: SystemConfig, shell: ShellConfig | None) -> None:
    if kind == "none":
        return
    for axis, side, size in zip("xyz", system.box, shell_extent(kind, shell)):
        need = size + SHELL_IMAGE_GAP
        if side < need:
            raise ConfigError(
                f"system.box: side {axis} = {side:g} is too small for the {kind} shell "
                f"(extent {size:g} r_c); allowed: box side >= extent + {SHELL_IMAGE_GAP:g} "
                f"= {need:g}")


def _dpd_record(dpd: dict, species: tuple[str, ...]) -> DPDConfig:
    """The `DPDConfig` of the checked ``[dpd]`` values: given pair values over the
    defaults (`dpdjax.dpd.defaults`), for every pair of ``species``."""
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
    return DPDConfig(**{**dpd, "conservative": conservative, "dissipative": dissipative,
                        "kernel_power": kernel_power})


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


def _check_loads(loads, kind: str) -> tuple:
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


# --------------------------------------------------------------------------- TOML out
def _toml_text(raw: Mapping) -> str:
    """TOML for parsed tables (``tomllib.loads`` gives ``raw`` back): a ``[name]`` per
    table, nested tables inline, arrays of tables (``[[load]]``) last."""
    lines = []
    for name, table in raw.items():
        if isinstance(table, dict):
            lines.append(f"[{_toml_key(name)}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    for name, tables in raw.items():
        if isinstance(tables, list):
            for table in tables:
                lines.append(f"[[{_toml_key(name)}]]")
                lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key,
                                                                        ensure_ascii=False)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)           # Python's float repr is TOML (1e-05, inf, nan)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)    # JSON's escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")
