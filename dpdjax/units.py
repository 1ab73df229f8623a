"""Unit sets of Table S1, SI <-> model conversion, and the Table S3 derivation.

A model unit set is fixed by three scales: length ``r_c``, energy ``eps = k_B T0`` and
mass ``m``; the time scale follows as ``tau = r_c sqrt(m / eps)`` (Table S1). The mass
scale is *derived*, not copied: it is the mass of water per DPD bead at number density
``rho_n = 3``, ``m = rho_water r_c^3 / 3``.

Two choices reproduce the printed tables and are named constants below:

* ``PAPER_BOLTZMANN = 1.38e-23 J/K``. Table S3's bending parameters (16.14 and 204.3
  k_B T0) come out to their printed digits only with k_B rounded to 1.38e-23; the
  CODATA value 1.380649e-23 gives 16.13 and 204.2 (every other entry agrees either
  way). The unit sets default to the paper's value; pass ``boltzmann=CODATA_BOLTZMANN``
  for the exact one (a 0.05 % change of the energy scale).
* ``WATER_DENSITY_300K = 996.5 kg/m^3`` (water at T0 = 300 K), which gives m = 5.19e-18
  kg and 1.42e-20 kg as printed in Table S1.

2D moduli (Table S3, "below the dashed line"): ``E_2D = E_3D h``, then S18/S19 or
S24-S27, then multiplied by the down-scaling factor ``f_scale`` of Table S1; the
table's "physical" column of K_a, mu, mu_L, c and kappa_C already includes f_scale.
The bending parameter is the Kantor kappa_b of S33: ``kappa_b = (2/sqrt 3) kappa`` with
the thin-shell flexural rigidity ``kappa = f_scale E h^3 / (12 (1 - nu^2))`` (S7; for the
GV with E = E_t and nu = nu_lt, which is what reproduces the printed 6.68e-20 J).
For GVs the paper estimates ``G`` (hence mu_L, S26) by the isotropic mu (S4.3).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from . import elastic

__all__ = [
    "PAPER_BOLTZMANN", "CODATA_BOLTZMANN", "WATER_DENSITY_300K", "Dimension", "DIMENSIONS",
    "UnitSet", "EMB_UNITS", "GV_UNITS", "GVInputs", "EMBInputs", "Parameter",
    "gv_parameters", "emb_parameters", "derive_parameters",
]

PAPER_BOLTZMANN = 1.38e-23      # J/K; see module docstring for the evidence
CODATA_BOLTZMANN = 1.380649e-23  # J/K, exact since 2019
WATER_DENSITY_300K = 996.5      # kg/m^3
BEAD_NUMBER_DENSITY = 3.0       # beads per r_c^3 defining the mass scale (Table S1)


class Dimension(NamedTuple):
    """Exponents of (metre, kilogram, second)."""
    length: int = 0
    mass: int = 0
    time: int = 0


DIMENSIONS = {
    "1": Dimension(), "m": Dimension(1), "kg": Dimension(0, 1), "s": Dimension(0, 0, 1),
    "J": Dimension(2, 1, -2), "N": Dimension(1, 1, -2), "Pa": Dimension(-1, 1, -2),
    "N/m": Dimension(0, 1, -2), "kg/m^3": Dimension(-3, 1, 0), "m/s": Dimension(1, 0, -1),
    "Pa s": Dimension(-1, 1, -1), "m^2/s": Dimension(2, 0, -1), "1/s": Dimension(0, 0, -1),
    "m^2": Dimension(2), "m^3": Dimension(3), "kg/s": Dimension(0, 1, -1),
}
"""SI unit strings accepted by :meth:`UnitSet.to_model` / :meth:`UnitSet.to_si`."""

# How each SI unit reads in model units (for printing).
MODEL_UNIT_NAMES = {
    "1": "", "m": "r_c", "kg": "m", "s": "tau", "J": "k_BT0", "N": "k_BT0/r_c",
    "Pa": "k_BT0/r_c^3", "N/m": "k_BT0/r_c^2", "kg/m^3": "m/r_c^3", "m/s": "r_c/tau",
    "Pa s": "m/(r_c tau)", "m^2/s": "r_c^2/tau", "1/s": "1/tau", "m^2": "r_c^2",
    "m^3": "r_c^3", "kg/s": "m/tau",
}


@dataclasses.dataclass(frozen=True)
class UnitSet:
    """A DPD unit set (Table S1).

    Attributes:
      name: label.
      length: r_c in metres.
      f_scale: the elastic-coefficient down-scaling factor of Table S1.
      temperature: T0 in kelvin.
      boltzmann: k_B in J/K (see module docstring).
      water_density: kg/m^3, defines the mass scale with ``BEAD_NUMBER_DENSITY``.
    """

    name: str
    length: float
    f_scale: float
    temperature: float = 300.0
    boltzmann: float = PAPER_BOLTZMANN
    water_density: float = WATER_DENSITY_300K

    def __post_init__(self):
        for field in ("length", "f_scale", "temperature", "boltzmann", "water_density"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"UnitSet.{field} must be a finite number > 0, got {value!r}")

    @property
    def energy(self) -> float:
        """eps = k_B T0 in joules."""
        return self.boltzmann * self.temperature

    @property
    def mass(self) -> float:
        """m = rho_water r_c^3 / 3 in kilograms."""
        return self.water_density * self.length**3 / BEAD_NUMBER_DENSITY

    @property
    def time(self) -> float:
        """tau = r_c sqrt(m / eps) in seconds."""
        return self.length * math.sqrt(self.mass / self.energy)

    def scale(self, unit: str | Dimension) -> float:
        """The SI value of one model unit of the given dimension."""
        dim = DIMENSIONS[unit] if isinstance(unit, str) else Dimension(*unit)
        return self.length**dim.length * self.mass**dim.mass * self.time**dim.time

    def to_model(self, value, unit: str | Dimension):
        """SI value -> model units. ``unit`` is a key of DIMENSIONS or a Dimension."""
        return value / self.scale(_check_unit(unit))

    def to_si(self, value, unit: str | Dimension):
        """Model value -> SI value in ``unit``."""
        return value * self.scale(_check_unit(unit))


def _check_unit(unit):
    if isinstance(unit, str) and unit not in DIMENSIONS:
        raise ValueError(f"unknown unit {unit!r}; allowed: {sorted(DIMENSIONS)} "
                         "or a Dimension(length, mass, time)")
    return unit


EMB_UNITS = UnitSet("EMB", length=0.25e-6, f_scale=0.0074)
GV_UNITS = UnitSet("GV", length=35e-9, f_scale=0.079)


# --- physical inputs (Table S3, above the dashed line) ---------------------------------

@dataclasses.dataclass(frozen=True)
class GVInputs:
    """Physical gas-vesicle parameters (Table S3), SI units."""
    height: float = 500e-9
    cone_height: float = 75e-9
    diameter: float = 140e-9
    thickness: float = 2e-9
    shell_density: float = 1320.0
    gas_density: float = 3.72
    young_t_3d: float = 1.0e9
    young_l_3d: float = 4.0e9
    poisson_lt: float = 0.3
    shear_3d: float | None = None
    """None: estimate G by the isotropic mu of S25, as the paper does (S4.3)."""


@dataclasses.dataclass(frozen=True)
class EMBInputs:
    """Physical protein-shelled microbubble parameters (Table S3), SI units."""
    radius: float = 1e-6
    thickness: float = 15e-9
    shell_density: float = 1100.0
    gas_density: float = 1.293
    young_3d: float = 264e6
    poisson: float = 0.5


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One derived row: ``model`` in model units equals ``si`` in ``unit`` (SI)."""
    key: str
    description: str
    model: float
    si: float
    unit: str

    @property
    def model_unit(self) -> str:
        return MODEL_UNIT_NAMES[self.unit]


# Table S3's rows, each described once: key -> (description, SI unit). Each system lists
# the keys it has, in the table's order (`_table`).
_TABLE_S3 = {
    "height": ("H = H_cyl + 2 H_cone, GV height", "m"),
    "cone_height": ("H_cone, cone height", "m"),
    "diameter": ("D_0, diameter", "m"),
    "radius": ("R_0, radius", "m"),
    "thickness": ("h, shell thickness", "m"),
    "shell_density": ("rho_s, shell mass density", "kg/m^3"),
    "gas_density": ("rho_gas, gas mass density", "kg/m^3"),
    "young_t_3d": ("E_t^3D, transverse Young's modulus", "Pa"),
    "young_l_3d": ("E_l^3D, longitudinal Young's modulus", "Pa"),
    "young_3d": ("E_3D, Young's modulus", "Pa"),
    "poisson_lt": ("nu_lt, Poisson's ratio", "1"),
    "poisson": ("nu, Poisson's ratio", "1"),
    "area_modulus": ("K_a, bulk modulus (x f_scale)", "N/m"),
    "shear_modulus": ("mu, shear modulus (x f_scale)", "N/m"),
    "longitudinal_shear": ("mu_L, shear modulus (x f_scale)", "N/m"),
    "anisotropic_stiffness": ("c, anisotropic stiffness (x f_scale)", "N/m"),
    "bending": ("kappa_C = kappa_b, Kantor bending parameter", "J"),
}


def _table(units, si_values):
    """``{key: SI value}`` -> ``{key: Parameter}`` in the same order."""
    rows = {}
    for key, si_value in si_values.items():
        description, unit = _TABLE_S3[key]
        rows[key] = Parameter(key, description, units.to_model(si_value, unit), si_value, unit)
    return rows


def _kantor_bending(units, young_2d, thickness, poisson):
    """kappa_b = (2/sqrt 3) f_scale E h^2 / (12 (1 - nu^2)) with E = E_2D = E_3D h (S7, S33)."""
    return 2.0 / math.sqrt(3.0) * units.f_scale * young_2d * thickness**2 / (
        12.0 * (1.0 - poisson**2))


def gv_parameters(inputs: GVInputs = GVInputs(), units: UnitSet = GV_UNITS):
    """Derive the GV block of Table S3 from physical inputs.

    Returns:
      ``dict[key, Parameter]`` in Table S3's order.
    """
    h = inputs.thickness
    et, el = inputs.young_t_3d * h, inputs.young_l_3d * h
    nu = inputs.poisson_lt
    if inputs.shear_3d is None:
        shear = elastic.orthotropic_moduli(et, el, nu, 1.0)[1]   # G estimated by mu (S4.3)
    else:
        shear = inputs.shear_3d * h
    ka, mu, mul, c = (float(v) * units.f_scale
                      for v in elastic.orthotropic_moduli(et, el, nu, float(shear)))
    return _table(units, {
        "height": inputs.height, "cone_height": inputs.cone_height,
        "diameter": inputs.diameter, "thickness": h,
        "shell_density": inputs.shell_density, "gas_density": inputs.gas_density,
        "young_t_3d": inputs.young_t_3d, "young_l_3d": inputs.young_l_3d, "poisson_lt": nu,
        "area_modulus": ka, "shear_modulus": mu, "longitudinal_shear": mul,
        "anisotropic_stiffness": c, "bending": _kantor_bending(units, et, h, nu)})


def emb_parameters(inputs: EMBInputs = EMBInputs(), units: UnitSet = EMB_UNITS):
    """Derive the EMB block of Table S3 from physical inputs (``dict[key, Parameter]``)."""
    h = inputs.thickness
    e2d = inputs.young_3d * h
    ka, mu = (float(v) * units.f_scale for v in elastic.isotropic_moduli(e2d, inputs.poisson))
    return _table(units, {
        "radius": inputs.radius, "thickness": h,
        "shell_density": inputs.shell_density, "gas_density": inputs.gas_density,
        "young_3d": inputs.young_3d, "poisson": inputs.poisson,
        "area_modulus": ka, "shear_modulus": mu,
        "bending": _kantor_bending(units, e2d, h, inputs.poisson)})


def derive_parameters(kind: str):
    """``"gv"`` or ``"emb"`` -> (UnitSet, dict of Parameter) with the paper's inputs."""
    if kind == "gv":
        return GV_UNITS, gv_parameters()
    if kind == "emb":
        return EMB_UNITS, emb_parameters()
    raise ValueError(f"unknown system kind {kind!r}; allowed: 'gv', 'emb'")
