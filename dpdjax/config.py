"""Run configuration: TOML (stdlib ``tomllib``), validated once, here, at the edge.

A config is data. `load_config` / `parse_config` turn a TOML file or string into a frozen
`Config`; every problem is a one-line `ConfigError` (a `ValueError`) that names the field
and the allowed values, raised before anything is built or written. The library below
(`dpdjax.system`, `dpdjax.protocols`, the run driver) trusts a `Config`.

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
              water_shell = 100.0 (either order; every present pair defaults below)
    [run]     steps, dt, substeps, dtype, chunk_steps, sample_every, frame_every,
              checkpoint_every, leak_every, equilibrate_steps, equilibrate_dt (fluid relaxation around the
              fixed shell before step 0, `dpdjax.runner.Job.relax_fluid`)
    [output]  path (HDF5; the XDMF and the plot sit beside it), plot
    [[load]]  protocol terms, see `dpdjax.protocols` (type = "pressure", "tweezers",
              "torsion", "force")

Default DPD pair parameters (the paper's Table 1 is not available; DESIGN.md)
----------------------------------------------------------------------------
Species: water (w), gas (g), shell vertices (s). Kernel power (S80) k = 1
(Groot-Warren) between fluid beads, k = 1/4 between shell vertices and fluid beads (the
RBC-model choice of the SI's S80 reference, for no-slip; see gamma_ws below).

* ``a_ww = 25, gamma_ww = 4.5``: Groot & Warren water at rho = 3 (p = 23.6, measured by
  the DPD engine's tests).
* ``a_gg = 25`` with gas number density 3: the gas has the water's equation of state, so
  at rest the pressures inside and outside match and the shell starts unloaded (the
  gas *mass* density is Table S3's, carried by light beads: m_g = 1.30e-3 m for the
  EMB, 3.73e-3 m for the GV). ``gamma_gg = 0.45``: a gas is far less viscous than water;
  more importantly the light beads make the friction rate ``gamma / m_g`` ~200x the
  water's, and ``gamma_gg = 4.5`` would put ``gamma dt / m_g`` near the velocity-Verlet
  limit at dt = 1e-4.
* ``a_ws = a_gs = 100`` (impermeability). A fluid bead that reaches the shell plane sees
  the soft repulsion of every vertex within r_c; for an area density n_s of vertices the
  barrier is ``n_s a pi / 12`` at the plane, ~330 k_BT for the level-4 EMB mesh (n_s =
  12.7 / r_c^2) and ~85 k_BT at a triangle's centroid of the coarse level-3 mesh used
  in ``configs/quick.toml``. Measured (``experiments/emb_impermeability.py``, README):
  zero leaked beads over 20,000 steps at dt = 1e-4 in the 25^3 box; a_ws = 25 also
  showed none over short runs, 100 is the margin for pressure loads (a_ww up to ~100).
* ``gamma_ws = 50, k_ws = 1/4`` (no-slip). The repulsion keeps the first water layer at
  ~0.8 r_c from the vertex plane, where the k = 1 kernel w_D = (1 - r)^2 ~ 0.04 hardly
  couples it: with k = 1 and gamma_ws = 20 the measured slip length (planar Couette
  flow between walls of beads at the level-4 EMB spacing, ``experiments/no_slip.py``)
  was tens of r_c, a nearly perfect-slip wall. With k = 1/4 (w_D = (1 - r)^(1/2) ~ 0.45
  there) the slip length is b = +0.42 +- 0.03 r_c at gamma_ws = 20 and -0.06 +- 0.03
  (dt = 0.01) to -0.20 +- 0.03 r_c (dt = 0.002) at gamma_ws = 50, i.e. no-slip within
  0.2 r_c of the bead plane (gamma_ws = 100 is unstable at dt = 0.01). For the 0.0156 m vertices
  ``gamma_ws w_D dt / m_v`` ~ 0.14 per water neighbour at dt = 1e-4 (stable).
  ``gamma_gs = 0.45, k_gs = 1/4``: the light gas beads limit gamma as for gamma_gg.
* ``a_wg = 25, gamma_wg = 0.45``: only met by a bead that has leaked.
* ``a_ss = gamma_ss = 0``: vertex beads do not interact through DPD; their spacing (~0.4
  r_c) is held by the membrane energy, and DPD repulsion between them would add a
  spurious tension.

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
import tomllib
from collections.abc import Mapping
from typing import Any

__all__ = [
    "ConfigError",
    "Config",
    "SCHEMA",
    "DEFAULT_CONSERVATIVE",
    "DEFAULT_DISSIPATIVE",
    "DEFAULT_KERNEL_POWER",
    "load_config",
    "parse_config",
    "SHELL_KINDS",
]

SHELL_KINDS = ("emb", "gv", "none")


class ConfigError(ValueError):
    """A config that cannot be run: one line naming the field and the allowed values."""


# Pair defaults documented in the module docstring (keys: sorted species names).
DEFAULT_CONSERVATIVE = {
    ("water", "water"): 25.0, ("gas", "gas"): 25.0, ("gas", "water"): 25.0,
    ("shell", "water"): 100.0, ("gas", "shell"): 100.0, ("shell", "shell"): 0.0,
}
DEFAULT_DISSIPATIVE = {
    ("water", "water"): 4.5, ("gas", "gas"): 0.45, ("gas", "water"): 0.45,
    ("shell", "water"): 50.0, ("gas", "shell"): 0.45, ("shell", "shell"): 0.0,
}
DEFAULT_KERNEL_POWER = {
    ("water", "water"): 1.0, ("gas", "gas"): 1.0, ("gas", "water"): 1.0,
    ("shell", "water"): 0.25, ("gas", "shell"): 0.25, ("shell", "shell"): 1.0,
}

_REQUIRED = object()
_NUMBER = (int, float)


@dataclasses.dataclass(frozen=True)
class _Field:
    kind: Any                  # python type(s) accepted, or "vec3" / "list"
    default: Any = _REQUIRED   # _REQUIRED: must be given; None: optional
    check: str | None = None   # "positive", "nonnegative", "positive_int", choices tuple
    doc: str = ""


def _f(kind, default=_REQUIRED, check=None, doc=""):
    return _Field(kind, default, check, doc)


# Shell defaults that depend on the shell kind are filled from Table S3 (units.py) in
# `_shell_defaults`; None below means "take the kind's default".
SCHEMA: dict[str, dict[str, _Field]] = {
    "system": {
        "shell": _f(str, _REQUIRED, SHELL_KINDS, "which shell sits in the box"),
        "box": _f("vec3", _REQUIRED, "positive", "box sides in r_c (Table S2: 25)"),
        "kT": _f(_NUMBER, 1.0, "positive", "k_BT_0 (energy unit)"),
        "seed": _f(int, 0, "seed", "seed of placement, velocities and noise"),
    },
    "shell": {
        "center": _f("vec3", None, None, "shell centre (default: box centre)"),
        "mesh_file": _f(str, None, None, "closed OFF/PLY mesh instead of the generator"),
        "radius": _f(_NUMBER, None, "positive", "EMB radius R_0"),
        "level": _f(int, None, "nonnegative", "EMB icosphere subdivision level"),
        "diameter": _f(_NUMBER, None, "positive", "GV diameter D_0"),
        "height": _f(_NUMBER, None, "positive", "GV height H"),
        "cone_height": _f(_NUMBER, None, "positive", "GV cone height H_cone"),
        "edge_length": _f(_NUMBER, None, "positive", "GV mesh edge length"),
        "thickness": _f(_NUMBER, None, "positive", "shell thickness h"),
        "mass_density": _f(_NUMBER, None, "positive", "shell mass density rho_s"),
        "area_modulus": _f(_NUMBER, None, None, "K_a"),
        "shear_modulus": _f(_NUMBER, None, None, "mu"),
        "longitudinal_shear": _f(_NUMBER, None, None, "mu_L (GV)"),
        "anisotropic_stiffness": _f(_NUMBER, None, None, "c (GV)"),
        "bending": _f(_NUMBER, None, "nonnegative", "Kantor kappa_b"),
        "hold_axis": _f(bool, False, None, "GV: differentiate with m held (S39)"),
    },
    "fluid": {
        "water_density": _f(_NUMBER, 3.0, "positive", "water number density"),
        "gas_density": _f(_NUMBER, 3.0, "positive", "gas number density"),
        "gas_mass_density": _f(_NUMBER, None, "positive", "gas mass density (Table S3)"),
        "exclusion": _f(_NUMBER, 0.8, "nonnegative",
                        "no fluid bead closer than this to a shell vertex at build time"),
        "gas_calibration_steps": _f(int, 300, "nonnegative",
                                    "relaxation steps before the gas count is scaled to "
                                    "give gas_density in the shell's bulk (0: off)"),
    },
    "dpd": {
        "kernel_power": _f("pairs", None, None,
                           "k of S80: a number (every pair) or a table of 'a_b' keys"),
        "conservative": _f(dict, None, None, "a_ab by 'a_b' key"),
        "dissipative": _f(dict, None, None, "gamma_ab by 'a_b' key"),
        "skin": _f(_NUMBER, 0.3, "nonnegative", "neighbor-list skin"),
        "neighbor_builder": _f(str, "cells", ("cells", "jax-md"),
                               "neighbor-list builder (dpdjax.dpd.neighbors)"),
        "noise": _f(str, "gaussian", ("gaussian", "uniform", "threefry-gaussian",
                                      "threefry-uniform"),
                    "pair noise: distribution and generator (dpdjax.dpd.noise)"),
    },
    "run": {
        "steps": _f(int, _REQUIRED, "positive_int", "number of steps"),
        "dt": _f(_NUMBER, _REQUIRED, "positive", "time step (Table S2: 1e-4)"),
        "substeps": _f(int, 1, "positive_int",
                       "shell substeps per step (impulse multiple time stepping)"),
        "dtype": _f(str, "float64", ("float64", "float32"), "float precision"),
        "chunk_steps": _f(int, 100, "positive_int", "steps per compiled chunk"),
        "sample_every": _f(int, 100, "positive_int", "observable interval (steps)"),
        "frame_every": _f(int, 1000, "positive_int", "trajectory frame interval"),
        "checkpoint_every": _f(int, 10000, "positive_int", "checkpoint interval"),
        "leak_every": _f(int, 1000, "positive_int", "leak count interval"),
        "equilibrate_steps": _f(int, 400, "nonnegative",
                                "fluid relaxation around the fixed shell before the run"),
        "equilibrate_dt": _f(_NUMBER, 0.005, "positive", "time step of that relaxation"),
        "stability_check": _f(bool, True, None,
                              "refuse a dt above the stability bound at the start "
                              "(dpdjax.step_bounds); false: run and report a blow-up"),
    },
    "output": {
        "path": _f(str, "out/run.h5", None, "HDF5 output file"),
        "plot": _f(bool, True, None, "write a PNG of volume and pressure vs time"),
    },
}

LOAD_SCHEMA: dict[str, dict[str, _Field]] = {
    "pressure": {
        "schedule": _f(str, _REQUIRED, ("ramp", "step", "sinusoid"), "a_ww(t) shape"),
        "a_start": _f(_NUMBER, 25.0, None, "a_ww before the load"),
        "a_end": _f(_NUMBER, None, None, "ramp/step: a_ww after"),
        "amplitude": _f(_NUMBER, None, None, "sinusoid: amplitude of a_ww"),
        "period": _f(_NUMBER, None, "positive", "sinusoid: period (tau)"),
        "t_start": _f(_NUMBER, 0.0, "nonnegative", "start time (tau)"),
        "t_end": _f(_NUMBER, None, "nonnegative", "ramp: end time (tau)"),
    },
    "tweezers": {
        "force": _f(_NUMBER, _REQUIRED, None, "total force F_tot on each pole (S65)"),
        "groups": _f("list", None, None, "two vertex groups (default: the poles)"),
        "fraction": _f(_NUMBER, 0.05, "positive",
                       "default poles: this fraction of the vertices at each end"),
        "axis": _f("vec3", (0.0, 0.0, 1.0), None, "pulling direction"),
    },
    "torsion": {
        "angle": _f(_NUMBER, _REQUIRED, None, "total twist theta (radians), S3.3"),
        "stiffness": _f(_NUMBER, 1e4, "positive", "spring holding the twisted ends"),
        "groups": _f("list", ("cap_bottom", "cap_top"), None, "the two end groups"),
        "axis": _f("vec3", (0.0, 0.0, 1.0), None, "twist axis"),
    },
    "force": {
        "group": _f(str, _REQUIRED, None, "vertex group"),
        "force": _f("vec3", _REQUIRED, None, "total force on the group"),
    },
}


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated configuration.

    Attributes:
      system, shell, fluid, dpd, run, output: dicts of the section values with defaults
        filled in (shell values from Table S3 for the chosen kind).
      loads: tuple of load dicts, each with its ``type`` and values.
      conservative, dissipative: ``{(name_a, name_b): value}`` pair tables (sorted names)
        for the species present.
      species: tuple of species names present (``water`` first, then gas, shell).
      source: the TOML text.
      kernel_power: ``{(name_a, name_b): k}`` S80 kernel power of every present pair.
    """

    system: Mapping[str, Any]
    shell: Mapping[str, Any]
    fluid: Mapping[str, Any]
    dpd: Mapping[str, Any]
    run: Mapping[str, Any]
    output: Mapping[str, Any]
    loads: tuple
    conservative: Mapping[tuple[str, str], float]
    dissipative: Mapping[tuple[str, str], float]
    species: tuple[str, ...]
    source: str = ""
    kernel_power: Mapping[tuple[str, str], float] = dataclasses.field(default_factory=dict)

    def to_json(self) -> str:
        """Everything (defaults filled in) as JSON, for HDF5 attributes."""
        data = {k: dict(getattr(self, k)) for k in ("system", "shell", "fluid", "run",
                                                     "output")}
        data["dpd"] = {k: v for k, v in self.dpd.items()
                       if k not in ("conservative", "dissipative", "kernel_power")}
        data["dpd"]["conservative"] = {f"{a}_{b}": v for (a, b), v in self.conservative.items()}
        data["dpd"]["dissipative"] = {f"{a}_{b}": v for (a, b), v in self.dissipative.items()}
        data["dpd"]["kernel_power"] = {f"{a}_{b}": v
                                       for (a, b), v in self.kernel_power.items()}
        data["load"] = [dict(x) for x in self.loads]
        return json.dumps(data, default=list)

    def replace_run(self, **values) -> "Config":
        """A copy with some ``[run]`` values replaced (validated like the file's)."""
        run = dict(self.run)
        for key, value in values.items():
            run[key] = _check_value("run", key, SCHEMA["run"][key], value)
        _check_run(run)
        return dataclasses.replace(self, run=run)


def load_config(path) -> Config:
    """Read and validate a TOML config file (`ConfigError` on any problem)."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"config: cannot read {path}: {err.strerror}") from None
    return parse_config(text, base=path.parent)


def parse_config(text: str, base: pathlib.Path | None = None) -> Config:
    """Validate a TOML string; relative ``mesh_file`` paths resolve against ``base``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config: not valid TOML: {err}") from None
    allowed = set(SCHEMA) | {"load"}
    for key in raw:
        if key not in allowed:
            raise ConfigError(f"config: unknown section [{key}]; allowed: "
                              f"{', '.join(sorted(allowed))}")
    sections = {}
    for name, fields in SCHEMA.items():
        given = raw.get(name, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{name}: must be a table [{name}]")
        sections[name] = _check_section(name, fields, given)
    kind = sections["system"]["shell"]
    if kind == "none" and any(v is not None for k, v in raw.get("shell", {}).items()):
        raise ConfigError("shell: a [shell] section needs system.shell = 'emb' or 'gv'; "
                          "allowed: omit [shell] for shell = 'none'")
    if kind == "none" and sections["run"]["substeps"] > 1:
        raise ConfigError(f"run.substeps: {sections['run']['substeps']} without a shell; "
                          "allowed: 1 (the substeps integrate the shell's own force)")
    sections["shell"] = _shell_defaults(kind, sections["shell"], base)
    if sections["fluid"]["gas_mass_density"] is None:
        sections["fluid"]["gas_mass_density"] = _table_s3(kind).get("gas_density", 1.0)
    _check_run(sections["run"])
    _check_shell_fits(kind, sections)
    species = ("water",) if kind == "none" else ("water", "gas", "shell")
    conservative = _pair_table("dpd.conservative", sections["dpd"]["conservative"],
                               DEFAULT_CONSERVATIVE, species, signed=True)
    dissipative = _pair_table("dpd.dissipative", sections["dpd"]["dissipative"],
                              DEFAULT_DISSIPATIVE, species, signed=False)
    given_k = sections["dpd"]["kernel_power"]
    kernel_power = _pair_table("dpd.kernel_power",
                               None if isinstance(given_k, float) else given_k,
                               DEFAULT_KERNEL_POWER, species, signed=False, positive=True)
    if isinstance(given_k, float):   # one number: every pair
        kernel_power = dict.fromkeys(kernel_power, given_k)
    loads = _check_loads(raw.get("load", []), kind, sections)
    return Config(sections["system"], sections["shell"], sections["fluid"], sections["dpd"],
                  sections["run"], sections["output"], loads, conservative, dissipative,
                  species, text, kernel_power)


# --------------------------------------------------------------------------- helpers
def _type_name(kind) -> str:
    if kind == "vec3":
        return "a list of 3 numbers"
    if kind == "list":
        return "a list of strings"
    if kind == "pairs":
        return "a number or a table of 'a_b' keys"
    if kind is _NUMBER:
        return "a number"
    return {int: "an integer", str: "a string", bool: "true or false",
            dict: "a table"}[kind]


def _check_value(section: str, key: str, field: _Field, value):
    where = f"{section}.{key}"
    kind = field.kind
    if kind == "vec3":
        if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(
                isinstance(v, _NUMBER) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        value = tuple(float(v) for v in value)
        if field.check == "positive" and not all(v > 0 and math.isfinite(v) for v in value):
            raise ConfigError(f"{where}: {list(value)}; allowed: every entry > 0")
        return value
    if kind == "list":
        if not (isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        return tuple(value)
    if kind == "pairs":
        if isinstance(value, dict):
            return dict(value)     # keys and values are checked by _pair_table
        if isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where}: {value}; allowed: {key} > 0")
        return float(value)
    if isinstance(value, bool) and kind is not bool:
        raise ConfigError(f"{where}: {value!r}; allowed: {_type_name(kind)}")
    if not isinstance(value, kind):
        raise ConfigError(f"{where}: {value!r} ({type(value).__name__}); allowed: "
                          f"{_type_name(kind)}")
    if kind is _NUMBER:
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {value}; allowed: a finite number")
    check = field.check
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


def _check_section(name: str, fields: Mapping[str, _Field], given: Mapping) -> dict:
    for key in given:
        if key not in fields:
            raise ConfigError(f"{name}.{key}: unknown key; allowed: "
                              f"{', '.join(sorted(fields))}")
    out = {}
    for key, field in fields.items():
        if key in given:
            out[key] = _check_value(name, key, field, given[key])
        elif field.default is _REQUIRED:
            raise ConfigError(f"{name}.{key}: missing; allowed: {_type_name(field.kind)}"
                              + (f" ({field.doc})" if field.doc else ""))
        else:
            out[key] = field.default
    return out


def _table_s3(kind: str) -> dict:
    from dpdjax import units

    if kind == "emb":
        return {k: p.model for k, p in units.emb_parameters().items()}
    if kind == "gv":
        return {k: p.model for k, p in units.gv_parameters().items()}
    return {}


# Generator defaults that are not in Table S3.
_EMB_DEFAULT_LEVEL = 4       # 2,562 vertices, edge ~0.42 r_c (the resolution of the SI runs)


def _shell_defaults(kind: str, shell: dict, base) -> dict:
    if kind == "none":
        return {}
    from dpdjax import elastic
    from dpdjax.mesh import GV_DEFAULT_EDGE_LENGTH

    table = _table_s3(kind)
    wanted = {"thickness": "thickness", "mass_density": "shell_density",
              "area_modulus": "area_modulus", "shear_modulus": "shear_modulus",
              "bending": "bending"}
    if kind == "emb":
        wanted.update(radius="radius")
        shell.setdefault("level", None)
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
    if shell["mesh_file"] is not None:
        path = pathlib.Path(shell["mesh_file"])
        if not path.is_absolute() and base is not None:
            path = pathlib.Path(base) / path
        # resolved, so a checkpoint's copy of the config finds the same file from anywhere
        shell["mesh_file"] = str(path.resolve())
        _check_mesh_file(path)
    return shell


def _check_mesh_file(path: pathlib.Path) -> None:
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


def _check_run(run: Mapping) -> None:
    chunk = run["chunk_steps"]
    if run["steps"] % chunk:
        raise ConfigError(f"run.steps: {run['steps']}; allowed: a multiple of "
                          f"run.chunk_steps = {chunk}")
    for key in ("sample_every",):
        if chunk % run[key]:
            raise ConfigError(f"run.{key}: {run[key]} does not divide run.chunk_steps = "
                              f"{chunk}; allowed: a divisor of chunk_steps")
    for key in ("frame_every", "checkpoint_every", "leak_every"):
        if run[key] % chunk:
            raise ConfigError(f"run.{key}: {run[key]}; allowed: a multiple of "
                              f"run.chunk_steps = {chunk}")


# Gap kept between a shell and its periodic image, in r_c: beyond r_c they cannot
# interact, and the fluid needs room to flow between them.
SHELL_IMAGE_GAP = 2.0


def shell_extent(kind: str, shell: Mapping) -> tuple[float, float, float]:
    """Size of the shell's bounding box (x, y, z) in r_c from its config values."""
    if kind == "emb":
        d = 2.0 * shell["radius"]
        return (d, d, d)
    if kind == "gv":
        return (shell["diameter"], shell["diameter"], shell["height"])
    return (0.0, 0.0, 0.0)


def _check_shell_fits(kind: str, sections: Mapping) -> None:
    if kind == "none":
        return
    box = sections["system"]["box"]
    shell = sections["shell"]
    if shell["mesh_file"] is not None:
        from dpdjax import mesh as meshlib

        v = meshlib.read_mesh(shell["mesh_file"]).vertices
        extent = tuple(float(e) for e in v.max(0) - v.min(0))
    else:
        extent = shell_extent(kind, shell)
    for axis, side, size in zip("xyz", box, extent):
        need = size + SHELL_IMAGE_GAP
        if side < need:
            raise ConfigError(
                f"system.box: side {axis} = {side:g} is too small for the {kind} shell "
                f"(extent {size:g} r_c); allowed: box side >= extent + {SHELL_IMAGE_GAP:g} "
                f"= {need:g}")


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
            if isinstance(value, bool) or not isinstance(value, _NUMBER) or not math.isfinite(
                    value):
                raise ConfigError(f"{where}.{key}: {value!r}; allowed: a finite number")
            if positive and not value > 0:
                raise ConfigError(f"{where}.{key}: {value}; allowed: k > 0")
            if not signed and value < 0:
                raise ConfigError(f"{where}.{key}: {value}; allowed: gamma >= 0")
            table[pair] = float(value)
    return table


def _check_loads(loads, kind: str, sections: Mapping) -> tuple:
    if not isinstance(loads, list):
        raise ConfigError("load: must be an array of tables [[load]]")
    out = []
    for n, load in enumerate(loads):
        where = f"load[{n}]"
        load = dict(load)
        kind_ = load.pop("type", None)
        if kind_ not in LOAD_SCHEMA:
            raise ConfigError(f"{where}.type: {kind_!r}; allowed: "
                              f"{', '.join(map(repr, LOAD_SCHEMA))}")
        values = _check_section(where, LOAD_SCHEMA[kind_], load)
        values["type"] = kind_
        if kind_ == "pressure":
            _check_pressure_load(where, values, sections["run"])
        elif kind == "none":
            raise ConfigError(f"{where}.type: {kind_!r} acts on shell vertices; allowed "
                              "with system.shell = 'none': 'pressure'")
        out.append(values)
    return tuple(out)


def _check_pressure_load(where: str, values: dict, run: Mapping) -> None:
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
