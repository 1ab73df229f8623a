"""Stress-free reference geometry of a membrane (S35-S38, S33) and the parameter pytree.

Everything the energies need from the stress-free mesh is computed once here, on the
host, in float64; the energies then read it as a pytree of arrays. The reference mesh
may differ from the starting mesh (e.g. a sphere that starts compressed).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..mesh.core import Mesh

__all__ = ["Reference", "MembraneParams", "reference_geometry", "triangle_edges",
           "dihedral_angles"]


class MembraneParams(NamedTuple):
    """Membrane parameters (a pytree: every leaf can be differentiated).

    Attributes:
      area_modulus: K_a of S9 (k_BT0 / r_c^2).
      shear_modulus: mu of S9.
      a3, a4: nonlinear dilation coefficients of S9 (dimensionless).
      b1, b2: nonlinear shear coefficients of S9 (dimensionless).
      longitudinal_shear: mu_L of S14 (orthotropic only).
      anisotropic_stiffness: c of S14 (orthotropic only).
      bending: the Kantor kappa_b of S33 (k_BT0); with ``bending_anisotropy`` the
        stiffness of the hinges perpendicular to the anisotropy axis, kappa_perp.
      area_penalty: k_A of the global area penalty k_A (A - A0)^2 / (2 A0).
      volume_penalty: k_V of the global volume penalty k_V (V - V0)^2 / (2 V0).
      bending_anisotropy: Delta kappa_b of the anisotropic Kantor term
        (:mod:`dpdjax.membrane.kantor`): hinge ``e`` has the stiffness
        ``kappa_b + Delta kappa_b cos^2 phi_e``, ``phi_e`` the angle between its
        reference edge and the anisotropy axis, so kappa_par = kappa_b + Delta kappa_b
        for hinges along the axis (0: S33 as printed).
    """

    area_modulus: float = 0.0
    shear_modulus: float = 0.0
    a3: float = 0.0
    a4: float = 0.0
    b1: float = 0.0
    b2: float = 0.0
    longitudinal_shear: float = 0.0
    anisotropic_stiffness: float = 0.0
    bending: float = 0.0
    area_penalty: float = 0.0
    volume_penalty: float = 0.0
    bending_anisotropy: float = 0.0


@dataclasses.dataclass(frozen=True)
class Reference:
    """Per-triangle and per-dihedral stress-free quantities.

    Triangle ``t = (x1, x2, x3)``; ``xi_ij = x_j - x_i`` (S38 notation).

    Attributes:
      triangles: ``[t, 3]`` int vertex indices (inward normals).
      dihedrals: ``[d, 4]`` int, Fig. S2 order ``(x1, x2, x3, x4)``.
      dihedral_triangles: ``[d, 2]`` int, the two triangles of each pair (normals xi,
        zeta of Fig. S2).
      edge_length: ``[t]`` l0 = |xi_12^0|.
      edge_length_prime: ``[t]`` l0' = |xi_13^0|.
      edge_dot: ``[t]`` xi_12^0 . xi_13^0 (= l0 l0' cos phi0).
      cos_angle, sin_angle: ``[t]`` cos phi0, sin phi0 of the angle between xi_12^0, xi_13^0.
      area: ``[t]`` A0.
      cos_spontaneous, sin_spontaneous: ``[d]`` cos theta0, sin theta0 (S33).
      hinge_axis_cos2: ``[d]`` cos^2 of the angle between each pair's shared reference
        edge (x1 x3) and the reference anisotropy axis (the anisotropic Kantor term).
      total_area: A0 of the whole surface (for the area penalty).
      total_volume: V0 enclosed (for the volume penalty; 0 for open meshes).
      constant_axis: ``[3]`` the anisotropy axis when ``axis_vertices`` is None.
      axis_vertices: static ``(bottom, top)`` vertex indices whose difference is the
        anisotropy axis m* (the GV cone tips, S55), or None for ``constant_axis``.
      closed: static; whether the reference mesh encloses a volume (the volume penalty
        needs one).
    """

    triangles: jax.Array
    dihedrals: jax.Array
    dihedral_triangles: jax.Array
    edge_length: jax.Array
    edge_length_prime: jax.Array
    edge_dot: jax.Array
    cos_angle: jax.Array
    sin_angle: jax.Array
    area: jax.Array
    cos_spontaneous: jax.Array
    sin_spontaneous: jax.Array
    hinge_axis_cos2: jax.Array
    total_area: jax.Array
    total_volume: jax.Array
    constant_axis: jax.Array
    axis_vertices: tuple[int, int] | None = None
    closed: bool = True


_META_FIELDS = ["axis_vertices", "closed"]
_ARRAY_FIELDS = [f.name for f in dataclasses.fields(Reference) if f.name not in _META_FIELDS]
jax.tree_util.register_dataclass(Reference, data_fields=_ARRAY_FIELDS,
                                 meta_fields=_META_FIELDS)


def triangle_edges(positions, triangles):
    """``xi_12, xi_13`` of every triangle, each ``[t, 3]``."""
    x1, x2, x3 = (positions[triangles[:, k]] for k in range(3))
    return x2 - x1, x3 - x1


def dihedral_angles(positions, dihedrals):
    """cos theta and signed sin theta of every adjacent pair (S60-S63 text).

    ``xi = xi_12 x xi_13`` and ``zeta = xi_41 x xi_43`` are the (inward) normals of
    the two triangles; ``sin theta`` carries the SI's sign rule, positive when
    ``(xi - zeta) . xi_24 > 0``: for inward normals this is the sign of
    ``(xi x zeta) . xi_13``, a smooth expression (no branch) with the same sign.

    Returns:
      ``(cos_theta, sin_theta)``, each ``[d]``.
    """
    x1, x2, x3, x4 = (positions[dihedrals[:, k]] for k in range(4))
    xi = jnp.cross(x2 - x1, x3 - x1)
    zeta = jnp.cross(x1 - x4, x3 - x4)
    edge = x3 - x1
    norm_xi = jnp.linalg.norm(xi, axis=-1)
    norm_zeta = jnp.linalg.norm(zeta, axis=-1)
    norm_edge = jnp.linalg.norm(edge, axis=-1)
    cos_theta = jnp.sum(xi * zeta, axis=-1) / (norm_xi * norm_zeta)
    sin_theta = jnp.sum(jnp.cross(xi, zeta) * edge, axis=-1) / (norm_xi * norm_zeta * norm_edge)
    return cos_theta, sin_theta


def reference_geometry(mesh: Mesh, *, spontaneous_angle: float | None = None,
                       axis: str | tuple | None = None) -> Reference:
    """Stress-free geometry of ``mesh``.

    Args:
      mesh: the stress-free mesh (its vertex positions define l0, l0', phi0, A0).
      spontaneous_angle: None to take theta0 of every pair from ``mesh`` (S33); a number
        for one constant theta0 everywhere (Mirheo's convention).
      axis: the anisotropy axis for the orthotropic term and the anisotropic Kantor
        term (whose hinge angles are taken on the reference mesh): ``"tips"`` (the ``"tips"``
        vertex group, S55; default when the mesh has one), a 3-vector for a constant
        axis (e.g. ``(1, 0, 0)`` for the S3.1 sheet), or None (default: tips if present,
        else e_x).

    Returns:
      A :class:`Reference` of float64 NumPy-backed jax arrays.
    """
    x = np.asarray(mesh.vertices, dtype=np.float64)
    tri = mesh.triangles
    xi12, xi13 = triangle_edges(x, tri)
    l0 = np.linalg.norm(xi12, axis=1)
    l0p = np.linalg.norm(xi13, axis=1)
    dot0 = np.einsum("ij,ij->i", xi12, xi13)
    area = 0.5 * np.linalg.norm(np.cross(xi12, xi13), axis=1)
    if len(mesh.dihedrals):
        cos_t, sin_t = (np.asarray(v) for v in dihedral_angles(x, mesh.dihedrals))
    else:
        cos_t = sin_t = np.zeros(0)
    if spontaneous_angle is not None:
        cos_t = np.full_like(cos_t, np.cos(spontaneous_angle))
        sin_t = np.full_like(sin_t, np.sin(spontaneous_angle))
    if axis is None:
        axis = "tips" if "tips" in mesh.groups else (1.0, 0.0, 0.0)
    if isinstance(axis, str):
        if axis != "tips" or "tips" not in mesh.groups or len(mesh.groups["tips"]) != 2:
            raise ValueError(f"axis={axis!r} needs a 'tips' vertex group of two vertices; "
                             f"mesh '{mesh.name}' has groups {sorted(mesh.groups)}")
        axis_vertices = tuple(int(i) for i in mesh.groups["tips"])
        constant_axis = np.zeros(3)
    else:
        constant_axis = np.asarray(axis, dtype=np.float64)
        if constant_axis.shape != (3,) or not np.linalg.norm(constant_axis) > 0:
            raise ValueError(f"axis must be 'tips' or a nonzero 3-vector, got {axis!r}")
        axis_vertices = None
    hinge_cos2 = _hinge_axis_cos2(x, mesh.dihedrals, constant_axis if axis_vertices is None
                                  else x[axis_vertices[1]] - x[axis_vertices[0]])
    return Reference(
        triangles=jnp.asarray(tri), dihedrals=jnp.asarray(mesh.dihedrals),
        dihedral_triangles=jnp.asarray(mesh.dihedral_triangles),
        edge_length=jnp.asarray(l0), edge_length_prime=jnp.asarray(l0p),
        edge_dot=jnp.asarray(dot0), cos_angle=jnp.asarray(dot0 / (l0 * l0p)),
        sin_angle=jnp.asarray(2.0 * area / (l0 * l0p)), area=jnp.asarray(area),
        cos_spontaneous=jnp.asarray(cos_t), sin_spontaneous=jnp.asarray(sin_t),
        hinge_axis_cos2=jnp.asarray(hinge_cos2),
        total_area=jnp.asarray(area.sum()),
        total_volume=jnp.asarray(mesh.signed_volume() if mesh.closed else 0.0),
        constant_axis=jnp.asarray(constant_axis), axis_vertices=axis_vertices,
        closed=bool(mesh.closed))


def _hinge_axis_cos2(x, dihedrals, axis) -> np.ndarray:
    """``[d]`` cos^2 of the angle between each hinge (edge x1 x3 of the pair) and ``axis``."""
    if len(dihedrals) == 0:
        return np.zeros(0)
    edge = x[dihedrals[:, 2]] - x[dihedrals[:, 0]]
    cos = edge @ (axis / np.linalg.norm(axis)) / np.linalg.norm(edge, axis=1)
    return cos**2
