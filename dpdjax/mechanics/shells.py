"""Thin-shell theory the S3 measurements compare with, and the Table S3 shells.

Closed forms of SI S3 (no solver here), in model units:

* :func:`shell_constants`: 2D Young's modulus E and Poisson's ratio nu of the
  isotropic Lim shell (S20, S21), the Kantor rigidity kappa = (sqrt 3 / 2) kappa_b
  (S33) and the equivalent thickness h_eff = sqrt(12 (1 - nu^2) kappa / E) with
  E^3D = E / h_eff (S6, S7).
* :func:`stretched_diameter`: the optical-tweezers sphere, D = D_0 - F / (2 pi mu)
  (S65; the equator's hoop stress is -F / (2 pi R), S64).
* :func:`sphere_compression_slope`: dV/V per unit dp of an isotropic sphere,
  -3 R / (4 K_a) (S71).
* :func:`classical_buckling_pressure`: S73 with C = 1.
* :func:`orthotropic_sphere_compression`: the orthotropic sphere (S66, S22, S70 and
  S72 as printed).
* :func:`orthotropic_constants`: E_t, E_l, nu_lt, G of the orthotropic S14 shell
  (S28-S31, :mod:`dpdjax.elastic`).
* :func:`cylinder_compression_slope`: dV/V per unit dp of the GV cylinder (S78).

The Table S3 shells as :class:`~dpdjax.membrane.MembraneParams` (:func:`emb_params`,
:func:`gv_params`; the derivation is :mod:`dpdjax.units`), and the GV's geometry
(:func:`gv_geometry`).
"""

from __future__ import annotations

import math

from .. import elastic, units
from ..membrane import MembraneParams

__all__ = ["emb_params", "gv_params", "gv_geometry", "shell_constants",
           "stretched_diameter", "sphere_compression_slope", "classical_buckling_pressure",
           "orthotropic_sphere_compression", "orthotropic_constants",
           "cylinder_compression_slope"]


def emb_params() -> MembraneParams:
    """The Table S3 EMB shell in the EMB unit set (K_a, mu, kappa_b; isotropic)."""
    table = units.emb_parameters()
    return MembraneParams(area_modulus=table["area_modulus"].model,
                          shear_modulus=table["shear_modulus"].model,
                          bending=table["bending"].model)


def gv_params() -> MembraneParams:
    """The Table S3 GV shell in the GV unit set (K_a, mu, mu_L, c, kappa_b; orthotropic)."""
    table = units.gv_parameters()
    return MembraneParams(
        area_modulus=table["area_modulus"].model, shear_modulus=table["shear_modulus"].model,
        longitudinal_shear=table["longitudinal_shear"].model,
        anisotropic_stiffness=table["anisotropic_stiffness"].model,
        bending=table["bending"].model)


def gv_geometry() -> dict:
    """D_0, H, H_cone of Table S3 (GV unit set), with R_0 = D_0 / 2 and H_cyl = H - 2 H_cone."""
    table = units.gv_parameters()
    d, h, hc = table["diameter"].model, table["height"].model, table["cone_height"].model
    return {"diameter": d, "height": h, "cone_height": hc, "radius": d / 2,
            "cylinder_height": h - 2 * hc}


def shell_constants(params: MembraneParams) -> dict:
    """2D E and nu (S20, S21), Kantor kappa (S33), h_eff and E^3D (S6, S7).

    Returns:
      ``{"E_2d", "nu", "kappa", "h_eff", "E_3d"}``.
    """
    young, poisson = (float(v) for v in elastic.isotropic_constants(
        params.area_modulus, params.shear_modulus))
    kappa = math.sqrt(3.0) / 2.0 * params.bending
    h = math.sqrt(12.0 * (1.0 - poisson**2) * kappa / young)
    return {"E_2d": young, "nu": poisson, "kappa": kappa, "h_eff": h, "E_3d": young / h}


def stretched_diameter(diameter: float, force: float, shear_modulus: float) -> float:
    """S65: the equatorial diameter of a sphere pulled apart by ``force`` at its poles."""
    return diameter - force / (2.0 * math.pi * shear_modulus)


def sphere_compression_slope(radius: float, area_modulus: float) -> float:
    """S71: dV/V per unit dp of an isotropic sphere, ``-3 R / (4 K_a)``."""
    return -3.0 * radius / (4.0 * area_modulus)


def classical_buckling_pressure(params: MembraneParams, radius: float) -> float:
    """S73 with C = 1: 2 E^3D / sqrt(3 (1 - nu^2)) (h / R)^2 = 4 sqrt(kappa E) / R^2."""
    c = shell_constants(params)
    return 2.0 * c["E_3d"] / math.sqrt(3.0 * (1.0 - c["nu"]**2)) * (c["h_eff"] / radius)**2


def orthotropic_constants(params: MembraneParams) -> dict:
    """E_t, E_l, nu_lt, G of the orthotropic shell (S28-S31, S30 corrected)."""
    et, el, nu, g = (float(v) for v in elastic.orthotropic_constants(
        params.area_modulus, params.shear_modulus, params.longitudinal_shear,
        params.anisotropic_stiffness))
    return {"E_t": et, "E_l": el, "nu_lt": nu, "G": g}


def orthotropic_sphere_compression(params: MembraneParams, radius: float) -> dict:
    """dV/V per unit dp of an orthotropic sphere, two ways.

    Membrane equilibrium of a closed sphere under pressure is statically determinate:
    sigma_tt = sigma_ll = sigma = -R dp / 2 (S66) whatever the material. Then
    eps_l = (1 - nu_lt) sigma / E_l, eps_t = (1/E_t - nu_lt/E_l) sigma (S22), and the
    axisymmetric membrane displacement (meridional v ~ sin(th) ln tan(th/2)) gives
    dV/V = (3/2)(eps_l + eps_t) exactly: the areal strain, as in S70 ("membrane").
    S72 as printed, (1/E_l)(1 - 3 nu_lt + 2 E_l/E_t) sigma, is eps_l + 2 eps_t: the
    cylinder's volume strain (compare S78); the two agree when E_l = E_t.

    Returns:
      ``{"E_t", "E_l", "nu_lt", "membrane", "S72_printed"}`` (the last two per unit dp).
    """
    c = orthotropic_constants(params)
    et, el, nu = c["E_t"], c["E_l"], c["nu_lt"]
    sigma = -radius / 2.0
    eps_l = (1.0 - nu) * sigma / el
    eps_t = (1.0 / et - nu / el) * sigma
    return {"E_t": et, "E_l": el, "nu_lt": nu, "membrane": 1.5 * (eps_l + eps_t),
            "S72_printed": (1.0 - 3.0 * nu + 2.0 * el / et) * sigma / el}


def cylinder_compression_slope(radius: float, constants: dict) -> float:
    """S78: dV/V per unit dp of a long orthotropic cylinder (axis along m),
    ``-(R / (2 E_l)) (1 - 4 nu_lt + 4 E_l / E_t)``; ``constants`` from
    :func:`orthotropic_constants`."""
    el, et, nu = constants["E_l"], constants["E_t"], constants["nu_lt"]
    return -radius / (2 * el) * (1 - 4 * nu + 4 * el / et)
