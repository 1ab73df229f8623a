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
* :func:`kantor_lattice_bending`: the bending operator of the (anisotropic) Kantor term
  on the GV's ring lattice, and the rigidities D_z, D_theta it gives
  (:mod:`dpdjax.membrane.kantor`).
* :func:`donnell_buckling_pressure`: Donnell's critical hydrostatic pressure of a
  simply supported orthotropic cylinder.

The Table S3 shells as :class:`~dpdjax.membrane.MembraneParams` (:func:`emb_params`,
:func:`gv_params`; the derivation is :mod:`dpdjax.units`), and the GV's geometry
(:func:`gv_geometry`).
"""

from __future__ import annotations

import math

import numpy as np

from .. import elastic, units
from ..membrane import MembraneParams

__all__ = ["emb_params", "gv_params", "gv_geometry", "shell_constants",
           "stretched_diameter", "sphere_compression_slope", "classical_buckling_pressure",
           "orthotropic_sphere_compression", "orthotropic_constants",
           "cylinder_compression_slope", "RING_LATTICE_HINGES", "kantor_lattice_bending",
           "kantor_rigidities", "donnell_buckling_pressure"]


def emb_params() -> MembraneParams:
    """The Table S3 EMB shell in the EMB unit set (K_a, mu, kappa_b; isotropic)."""
    table = units.emb_parameters()
    return MembraneParams(area_modulus=table["area_modulus"].model,
                          shear_modulus=table["shear_modulus"].model,
                          bending=table["bending"].model)


def gv_params(inputs: units.GVInputs = units.GVInputs()) -> MembraneParams:
    """The Table S3 GV shell in the GV unit set (K_a, mu, mu_L, c, kappa_b; orthotropic);
    ``inputs`` another vesicle (the same wall on another size gives the same values)."""
    table = units.gv_parameters(inputs)
    return MembraneParams(
        area_modulus=table["area_modulus"].model, shear_modulus=table["shear_modulus"].model,
        longitudinal_shear=table["longitudinal_shear"].model,
        anisotropic_stiffness=table["anisotropic_stiffness"].model,
        bending=table["bending"].model)


def gv_geometry(inputs: units.GVInputs = units.GVInputs()) -> dict:
    """D_0, H, H_cone of Table S3 (or ``inputs``; GV unit set), with R_0 = D_0 / 2 and
    H_cyl = H - 2 H_cone."""
    table = units.gv_parameters(inputs)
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


RING_LATTICE_HINGES = (math.pi / 2, math.pi / 6, -math.pi / 6)
"""The angles between the three edge families and the axis on the GV's cylinder lattice
(rings of vertices: one family along the hoop, two at +-30 deg to the axis)."""


def kantor_lattice_bending(params: MembraneParams, alpha, beta,
                           hinges=RING_LATTICE_HINGES):
    """The bending operator B(alpha, beta) of the Kantor term on an equilateral lattice.

    A mode ``w = W sin(alpha x) sin(beta y)`` (x along the axis m, y across) stores
    ``W^2 B / 8`` per area; for an isotropic plate B = D (alpha^2 + beta^2)^2. From the
    hinge fold of :mod:`dpdjax.membrane.kantor`, ``theta_k = l (3 n_k.C.n_k -
    t_k.C.t_k) / (2 sqrt 3)`` with 2 / (sqrt(3) l^2) hinges per area per family, the
    energy density of a curvature tensor C is ``Q(C) = sum_k kappa_k (3 n.C.n -
    t.C.t)^2 / (12 sqrt 3)``, and B = 2 [Q(diag(alpha^2, beta^2)) + Q(offdiag(alpha
    beta))] (the mode's normal and twist curvatures are out of phase).

    Args:
      params: ``bending`` (kappa_perp) and ``bending_anisotropy`` (Delta kappa_b).
      alpha, beta: axial and circumferential wave numbers (arrays broadcast).
      hinges: the angles of the edge families to the axis.
    """
    alpha, beta = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    total = 0.0
    for phi in hinges:
        kappa = float(params.bending) + float(params.bending_anisotropy) * math.cos(phi)**2
        t = (math.cos(phi), math.sin(phi))
        n = (-math.sin(phi), math.cos(phi))
        # 3 n.C.n - t.C.t for C = diag(alpha^2, beta^2) and for C = [[0, ab], [ab, 0]]
        normal = (3 * n[0]**2 - t[0]**2) * alpha**2 + (3 * n[1]**2 - t[1]**2) * beta**2
        twist = 2 * (3 * n[0] * n[1] - t[0] * t[1]) * alpha * beta
        total = total + kappa * (normal**2 + twist**2)
    return 2.0 * total / (12.0 * math.sqrt(3.0))


def kantor_rigidities(params: MembraneParams, hinges=RING_LATTICE_HINGES) -> dict:
    """D_z (curvature along the axis) and D_theta (across it, hoop bending) of the Kantor
    term on the lattice (:func:`kantor_lattice_bending` of a cylinder, B = D k^4):
    isotropic, both are (sqrt 3 / 2) kappa_b; on the ring lattice D_theta =
    (sqrt 3 / 2) kappa_b + Delta kappa_b / sqrt 3 and D_z = (sqrt 3 / 2) kappa_b."""
    return {"D_z": float(kantor_lattice_bending(params, 1.0, 0.0, hinges)),
            "D_theta": float(kantor_lattice_bending(params, 0.0, 1.0, hinges))}


def donnell_buckling_pressure(params: MembraneParams, radius: float, length: float, *,
                              hydrostatic: bool = True, n_max: int = 20,
                              m_max: int = 10) -> dict:
    """Donnell's critical pressure of a simply supported orthotropic cylinder.

    Mode ``w = sin(m pi x / L) cos(n y / R)``, alpha = m pi / L, beta = n / R; the
    compressive resultants of a pressure p are N_theta = p R and, with closed ends
    (``hydrostatic``), N_x = p R / 2. Donnell's equations give

        p R (alpha^2 / 2 + beta^2) = B(alpha, beta) + alpha^4 / (R^2 J(alpha, beta)),
        J = alpha^4 / E_t + (1 / G - 2 nu_lt / E_l) alpha^2 beta^2 + beta^4 / E_l,

    with the 2D moduli of S28-S31 (:func:`orthotropic_constants`, E_l along the axis)
    and the Kantor bending operator B of :func:`kantor_lattice_bending` (isotropic: B =
    (sqrt 3 / 2) kappa_b (alpha^2 + beta^2)^2). Minimised over n >= 2, m >= 1.
    Donnell's shallow-shell form overestimates the n = 2 ring mode (4 D / R^3 where ring
    theory has 3 D / R^3); it is good for n >= 3.

    Returns:
      ``{"pressure", "n", "m"}`` in the units of ``params``, ``radius`` and ``length``.
    """
    c = orthotropic_constants(params)
    n, m = np.meshgrid(np.arange(2, n_max + 1), np.arange(1, m_max + 1), indexing="ij")
    alpha, beta = m * math.pi / length, n / radius
    compliance = (alpha**4 / c["E_t"] + (1 / c["G"] - 2 * c["nu_lt"] / c["E_l"])
                  * alpha**2 * beta**2 + beta**4 / c["E_l"])
    load = radius * ((alpha**2 / 2 if hydrostatic else 0.0) + beta**2)
    p = (kantor_lattice_bending(params, alpha, beta) + alpha**4 / (radius**2 * compliance)) / load
    i, j = np.unravel_index(np.argmin(p), p.shape)
    return {"pressure": float(p[i, j]), "n": int(n[i, j]), "m": int(m[i, j])}
