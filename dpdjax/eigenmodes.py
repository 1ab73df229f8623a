"""Vibration eigenmodes of a membrane at its stress-free state, by autodiff Hessian.

The stiffness is the Hessian ``K = d^2 U / dx^2`` of the membrane energy (S9/S14 +
S33) at the reference shape, computed by JAX:

* ``method="dense"``: ``jax.hessian`` (``[3n, 3n]``), then ``scipy.linalg.eigh`` of
  the mass-weighted matrix: every mode, fine up to ~1,000 vertices;
* ``method="sparse"``: the exact sparse Hessian from Hessian-vector products on a
  distance-2 colouring of the mesh (:func:`dpdjax.mechanics.linalg.sparse_hessian`), then
  shift-invert Lanczos (``scipy.sparse.linalg.eigsh``) for the lowest ``k`` modes.

The mass is lumped: vertex ``i`` carries ``rho_s h A_i`` with ``A_i`` a third of the
area of its triangles (its area share), so the total is the shell mass
``rho_s h A``. Modes solve ``K phi = omega^2 M phi``; ``omega`` in 1/tau, and the
frequency ``f = omega / (2 pi)`` in Hz through :class:`dpdjax.units.UnitSet`. The
elastic moduli of Table S3 are scaled down by ``f_scale``, so the model's frequencies
are those of the scaled shell; the unscaled (physical) shell's are
``f / sqrt(f_scale)`` (stiffness enters as its square root), reported separately.

A free shell has six rigid-body modes (three translations, three rotations) at
omega = 0; at the stress-free state ``K`` annihilates them exactly, so their computed
eigenvalues are round-off: :data:`RIGID_TOLERANCE` relative to the first elastic one.

:func:`shell_modes` runs both Table S3 shells (:func:`emb_modes`, :func:`gv_modes`)
and classifies the GV's modes (circumferential bending the softer, SI S1 after S32).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from .membrane import MembraneModel, MembraneParams, membrane_energy, reference_geometry
from .mesh.core import Mesh
from .geometry import vertex_area_shares
from .mechanics.linalg import (hessian_products, lowest_eigenpairs, membrane_pattern,
                               rigid_body_modes, sparse_hessian)
from .mechanics import shells
from .mesh import gas_vesicle, icosphere
from .units import EMB_UNITS, GV_UNITS, UnitSet, emb_parameters, gv_parameters

__all__ = ["Modes", "lumped_mass", "stiffness", "eigenmodes", "classify_cylinder_modes",
           "rigid_overlap", "emb_modes", "gv_modes", "describe", "shell_modes",
           "RIGID_TOLERANCE", "DENSE_LIMIT"]

RIGID_TOLERANCE = 1e-8
"""|omega^2| of the six rigid modes relative to the first elastic omega^2. The Hessian's
round-off is ~eps x (stiffest eigenvalue) ~ 1e-16 x 1e7 here, against soft bending
eigenvalues ~1e-2..1: 1e-8 leaves two orders of margin."""

DENSE_LIMIT = 1200
"""Vertex count up to which ``method="auto"`` takes the dense path."""


@dataclasses.dataclass
class Modes:
    """Eigenmodes of a membrane.

    Attributes:
      omega2: ``[k]`` eigenvalues omega^2 (1/tau^2), ascending; the first six rigid.
      shapes: ``[k, n, 3]`` mode shapes (M-orthonormal).
      mass: ``[n]`` lumped vertex masses (m).
      frequency_model: ``[k]`` f = sqrt(max(omega^2, 0)) / 2 pi in 1/tau.
      frequency_si: ``[k]`` the same in Hz (scaled shell), or None without units.
      frequency_physical: ``[k]`` Hz of the unscaled shell (f / sqrt(f_scale)), or None.
      rigid_ratio: max |omega^2| of the six lowest over the seventh (rigid-mode check).
      method: "dense" or "sparse".
    """

    omega2: np.ndarray
    shapes: np.ndarray
    mass: np.ndarray
    frequency_model: np.ndarray
    frequency_si: np.ndarray | None
    frequency_physical: np.ndarray | None
    rigid_ratio: float
    method: str


def lumped_mass(mesh: Mesh, shell_density: float, thickness: float) -> np.ndarray:
    """``[n]`` vertex masses rho_s h A_i (A_i: a third of the adjacent triangles' area)."""
    return shell_density * thickness * vertex_area_shares(mesh.vertices, mesh.triangles)


def stiffness(mesh: Mesh, params: MembraneParams, model: MembraneModel = MembraneModel(),
              *, method: str = "dense", **reference_kwargs):
    """Hessian of U at the stress-free ``mesh``: dense ndarray or sparse CSR, ``[3n, 3n]``."""
    ref = reference_geometry(mesh, **reference_kwargs)
    x = jnp.asarray(mesh.vertices).reshape(-1)
    params = jax.tree.map(jnp.asarray, params)

    def energy(y):
        return membrane_energy(y.reshape(-1, 3), ref, params, model)

    if method == "dense":
        return np.asarray(jax.jit(jax.hessian(energy))(x))
    batch = jax.jit(hessian_products(jax.grad(energy)))
    return sparse_hessian(batch, x, membrane_pattern(mesh, ref, model))


def eigenmodes(mesh: Mesh, params: MembraneParams, model: MembraneModel = MembraneModel(),
               *, shell_density: float, thickness: float, k: int = 20,
               units: UnitSet | None = None, method: str = "auto",
               **reference_kwargs) -> Modes:
    """The ``k`` lowest eigenmodes (six rigid ones included) of the free membrane.

    Args:
      mesh: the stress-free mesh.
      params, model: the membrane energy.
      shell_density, thickness: rho_s and h (model units) for the lumped mass.
      k: number of modes.
      units: a unit set for the SI frequencies (None: model units only).
      method: "dense", "sparse" or "auto" (dense up to DENSE_LIMIT vertices).
      **reference_kwargs: for reference_geometry (e.g. ``axis=``).
    """
    if method == "auto":
        method = "dense" if mesh.n_vertices <= DENSE_LIMIT else "sparse"
    mass = lumped_mass(mesh, shell_density, thickness)
    m3 = np.repeat(mass, 3)
    hess = stiffness(mesh, params, model, method=method, **reference_kwargs)
    if method == "dense":
        scale = 1.0 / np.sqrt(m3)
        values, vectors = scipy.linalg.eigh(hess * scale[:, None] * scale[None, :],
                                            subset_by_index=(0, k - 1))
        vectors = vectors * scale[:, None]
    else:
        # Shift below zero: the six rigid eigenvalues sit at round-off around 0.
        diag = np.abs(hess.diagonal() / m3)
        values, vectors = lowest_eigenpairs(hess, k, mass=m3,
                                            shift=-1e-6 * float(np.median(diag)))
    rigid = np.max(np.abs(values[:6])) / abs(values[6]) if k > 6 else float("nan")
    f_model = np.sqrt(np.maximum(values, 0.0)) / (2.0 * math.pi)
    f_si = f_phys = None
    if units is not None:
        f_si = units.to_si(f_model, "1/s")
        f_phys = f_si / math.sqrt(units.f_scale)
    shapes = vectors.T.reshape(k, -1, 3)
    return Modes(omega2=values, shapes=shapes, mass=mass, frequency_model=f_model,
                 frequency_si=f_si, frequency_physical=f_phys, rigid_ratio=float(rigid),
                 method=method)


def rigid_overlap(mesh: Mesh, modes: Modes) -> float:
    """Largest M-weighted fraction of any of the first six modes outside the rigid
    subspace (0 when the six lowest modes span exactly the rigid motions)."""
    basis = rigid_body_modes(mesh.vertices)
    m3 = np.repeat(modes.mass, 3)
    worst = 0.0
    for shape in modes.shapes[:6]:
        v = shape.reshape(-1) * np.sqrt(m3)
        w = shape.reshape(-1)
        # project w on the rigid span in the M inner product
        gram = basis.T @ (m3[:, None] * basis)
        coef = np.linalg.solve(gram, basis.T @ (m3 * w))
        rest = (w - basis @ coef) * np.sqrt(m3)
        worst = max(worst, float(np.linalg.norm(rest) / np.linalg.norm(v)))
    return worst


def classify_cylinder_modes(mesh: Mesh, shapes, cylinder: np.ndarray,
                            axis_index: int = 2) -> list[dict]:
    """Circumferential vs axial character of modes of a cylinder-like shell (GV).

    On the cylinder vertices, the radial displacement u_r(phi, z) is decomposed in
    azimuthal harmonics cos/sin(n phi). A mode is "circumferential" when most of its
    radial motion is in n >= 2 (the cross-section deforms: hoop bending, which the
    transverse E_t governs), "axial" when it is in n = 0 (breathing/axial stretch) or
    n = 1 (beam bending along the axis, governed by E_l) or the mode is mostly axial
    displacement u_z.

    Returns:
      per mode ``{"n": dominant harmonic, "fraction_n_ge_2", "axial_fraction", "kind"}``.
    """
    x = mesh.vertices[cylinder]
    phi = np.arctan2(x[:, 1], x[:, 0])
    out = []
    for shape in shapes:
        u = shape[cylinder]
        ur = u[:, 0] * np.cos(phi) + u[:, 1] * np.sin(phi)
        uphi = -u[:, 0] * np.sin(phi) + u[:, 1] * np.cos(phi)
        uz = u[:, axis_index]
        total = float(np.sum(ur**2 + uphi**2 + uz**2)) or 1.0
        power = []
        for n in range(0, 9):
            c, s = np.cos(n * phi), np.sin(n * phi)
            # least-squares amplitude of each harmonic, weighted by count
            pc = (ur @ c) ** 2 / max(c @ c, 1e-300)
            ps = (ur @ s) ** 2 / max(s @ s, 1e-300) if n else 0.0
            power.append(pc + ps)
        power = np.asarray(power)
        radial = float(np.sum(ur**2)) or 1.0
        n_dom = int(np.argmax(power))
        frac = float(power[2:].sum() / max(power.sum(), 1e-300))
        axial_fraction = float(np.sum(uz**2) / total)
        kind = "circumferential" if (frac > 0.5 and axial_fraction < 0.5) else "axial"
        out.append({"n": n_dom, "fraction_n_ge_2": frac, "axial_fraction": axial_fraction,
                    "radial_fraction": radial / total, "kind": kind})
    return out


# --------------------------------------------------------------------------- Table S3 shells
def emb_modes(level: int, k: int) -> tuple[Mesh, Modes]:
    """The ``k`` lowest modes of the free Table S3 EMB (EMB unit set, R_0 = 4 r_c) on a
    level-``level`` icosphere."""
    table = emb_parameters()
    mesh = icosphere(table["radius"].model, level)
    modes = eigenmodes(mesh, shells.emb_params(), shell_density=table["shell_density"].model,
                       thickness=table["thickness"].model, k=k, units=EMB_UNITS)
    return mesh, modes


def gv_modes(edge_length: float, k: int) -> tuple[Mesh, Modes]:
    """The ``k`` lowest modes of the free Table S3 GV (GV unit set, orthotropic S14 +
    S33) meshed at ``edge_length``."""
    table = gv_parameters()
    geo = shells.gv_geometry()
    mesh = gas_vesicle(geo["diameter"], geo["height"], geo["cone_height"],
                       edge_length=edge_length)
    modes = eigenmodes(mesh, shells.gv_params(), MembraneModel(elasticity="orthotropic"),
                       shell_density=table["shell_density"].model,
                       thickness=table["thickness"].model, k=k, units=GV_UNITS)
    return mesh, modes


def describe(modes: Modes, n_show: int) -> list[dict]:
    """omega^2 and the frequencies (1/tau, Hz scaled and physical) of the first modes."""
    return [{"index": i, "omega2": float(modes.omega2[i]),
             "f_model_per_tau": float(modes.frequency_model[i]),
             "f_Hz_scaled": float(modes.frequency_si[i]),
             "f_Hz_physical": float(modes.frequency_physical[i])} for i in range(n_show)]


def shell_modes(emb_level: int, gv_edge: float, k: int) -> tuple[dict, dict]:
    """The lowest modes of both Table S3 shells, and whether the GV's circumferential
    bending is the softer (SI S1, after S32: E_t < E_l).

    Each GV mode is classified (:func:`classify_cylinder_modes`) as circumferential
    (cross-section deforms, azimuthal harmonic n >= 2) or axial (n = 0, 1 or mostly
    u_z); the six rigid ones are checked against :data:`RIGID_TOLERANCE`.

    Returns:
      ``(summary, data)``: ``summary`` JSON-able (``{"emb": ..., "gv": ...,
      "tolerance_rigid"}``); ``data`` the meshes, modes and GV kinds
      (``{"emb": (mesh, modes), "gv": (mesh, modes), "gv_kinds": [...]}``).
    """
    mesh_e, modes_e = emb_modes(emb_level, k)
    res = {"emb": {"vertices": mesh_e.n_vertices, "method": modes_e.method,
                   "rigid_ratio": modes_e.rigid_ratio,
                   "rigid_outside_span": rigid_overlap(mesh_e, modes_e),
                   "shell_mass": float(modes_e.mass.sum()), "modes": describe(modes_e, k)}}
    mesh_g, modes_g = gv_modes(gv_edge, k)
    cylinder = np.zeros(mesh_g.n_vertices, dtype=bool)
    cylinder[mesh_g.groups["cylinder"]] = True
    kinds = classify_cylinder_modes(mesh_g, modes_g.shapes, cylinder)
    elastic = list(range(6, k))
    circ = [i for i in elastic if kinds[i]["kind"] == "circumferential"]
    axial = [i for i in elastic if kinds[i]["kind"] == "axial"]

    def lowest(indices):
        return None if not indices else {
            "index": indices[0], "f_model": float(modes_g.frequency_model[indices[0]]),
            "n": kinds[indices[0]]["n"]}

    res["gv"] = {"vertices": mesh_g.n_vertices, "method": modes_g.method,
                 "rigid_ratio": modes_g.rigid_ratio,
                 "rigid_outside_span": rigid_overlap(mesh_g, modes_g),
                 "shell_mass": float(modes_g.mass.sum()),
                 "modes": [{**d, **kinds[d["index"]]} for d in describe(modes_g, k)],
                 "lowest_circumferential": lowest(circ), "lowest_axial": lowest(axial),
                 # no axial mode among the k lowest: all axial ones are stiffer still
                 "circumferential_softer": bool(circ and (not axial or circ[0] < axial[0])),
                 "elastic_modes_computed": len(elastic), "circumferential_count": len(circ)}
    res["tolerance_rigid"] = RIGID_TOLERANCE
    return res, {"emb": (mesh_e, modes_e), "gv": (mesh_g, modes_g), "gv_kinds": kinds}
