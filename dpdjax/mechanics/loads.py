"""Loads of a quasi-static problem, and the pins that hold a free shell in place.

A load (:class:`Load`, a pytree) is a pressure difference dp, constant ("dead") nodal
forces and prescribed displacements; the helpers below build the forces and
displacements of the S3 experiments: a total force spread over a vertex group
(:func:`group_forces`; optical tweezers on an EMB, S65), the equal and opposite axial
pull on the two cone caps of a GV (:func:`axial_cap_forces`, S74-S75), the caps turned
rigidly for GV torsion (:func:`rotation_displacements`, S3.3), and the consistent edge
loads of a stretched sheet (:func:`edge_traction_forces`, S3.1). Prescribed DOFs are a
boolean ``[n, 3]`` mask (:func:`dof_mask`).

Rigid-body modes. If the fixed DOFs leave some rigid motions free (a force- or
pressure-loaded shell: all six), :func:`~dpdjax.mechanics.problem.make_problem` pins a
minimal set of DOFs (:func:`rigid_pins`) so that the pinned set is statically
determinate: it fixes exactly the rigid motions, no deformation. For a balanced load the
support reactions at the pins vanish at equilibrium (invariance of ``Pi`` under rigid
motions); the solver reports them (``Equilibrium.pin_reaction``) and flags a load that
is not balanced.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
import scipy.linalg

from ..geometry import vertex_area_shares
from ..mesh.core import Mesh
from .linalg import rigid_body_modes

__all__ = ["Load", "make_load", "dof_mask", "group_forces", "edge_traction_forces",
           "axial_cap_forces", "rotation_displacements", "rigid_pins"]

_PIN_INDEPENDENCE = 0.3
"""A pinned DOF's rigid-motion row must have at least 30 % of its norm outside the span
of the rows already pinned (see rigid_pins); the 3-2-1 DOFs on principal axes have
~100 %, a DOF along the line joining two pinned vertices ~0."""


class Load(NamedTuple):
    """A load (a pytree: every leaf may be traced or differentiated).

    Attributes:
      pressure: dp, outside minus inside (positive compresses); scalar. Under volume
        control (:func:`~dpdjax.mechanics.volume.solve_volume`) the multiplier
        estimate lambda.
      forces: ``[n, 3]`` constant nodal forces.
      displacements: ``[n, 3]`` prescribed displacements, read at the fixed DOFs only
        (relative to :attr:`Problem.reference_positions`).
      volume_stiffness: rho of the augmented-Lagrangian volume term
        ``(rho / 2) (V - target_volume)^2`` (0: pressure control).
      target_volume: the prescribed volume of that term.
    """

    pressure: Any
    forces: Any
    displacements: Any
    volume_stiffness: Any = 0.0
    target_volume: Any = 0.0


def make_load(problem_or_n, pressure=0.0, forces=None, displacements=None, *,
              volume_stiffness=0.0, target_volume=0.0) -> Load:
    """A :class:`Load` with arrays of the right shape (zeros where not given)."""
    n = problem_or_n if isinstance(problem_or_n, int) else problem_or_n.n_vertices
    zeros = np.zeros((n, 3))
    forces = zeros if forces is None else np.asarray(forces, dtype=np.float64)
    displacements = zeros if displacements is None else np.asarray(displacements, np.float64)
    for name, value in (("forces", forces), ("displacements", displacements)):
        if value.shape != (n, 3):
            raise ValueError(f"Load.{name} must have shape ({n}, 3), got {value.shape}")

    def scalar(v):
        return jnp.asarray(float(v)) if np.ndim(v) == 0 else v

    return Load(scalar(pressure), jnp.asarray(forces), jnp.asarray(displacements),
                scalar(volume_stiffness), scalar(target_volume))


def dof_mask(mesh: Mesh, spec: Mapping[Any, str]) -> np.ndarray:
    """Boolean ``[n, 3]`` mask of fixed DOFs from ``{group: components}``.

    Args:
      mesh: the mesh (its ``groups`` name vertex sets).
      spec: keys are group names, index arrays, or ``"all"``; values are strings of
        components, e.g. ``{"cap_top": "xyz", "all": "z"}``.
    """
    mask = np.zeros((mesh.n_vertices, 3), dtype=bool)
    for key, components in spec.items():
        if isinstance(key, str):
            index = np.arange(mesh.n_vertices) if key == "all" else mesh.groups[key]
        else:
            index = np.asarray(key)
        for c in components:
            mask[index, "xyz".index(c)] = True
    return mask


def group_forces(mesh: Mesh, groups: Mapping[str, Sequence[float]], *,
                 weights: str = "equal") -> np.ndarray:
    """``[n, 3]`` nodal forces: a total force per group, spread over its vertices.

    Args:
      mesh: the mesh.
      groups: ``{group: total force 3-vector}``.
      weights: ``"equal"`` (same force on each vertex of the group) or ``"area"``
        (proportional to each vertex's area share, a third of its triangles' areas).
    """
    forces = np.zeros((mesh.n_vertices, 3))
    share = (vertex_area_shares(mesh.vertices, mesh.triangles) if weights == "area"
             else np.ones(mesh.n_vertices))
    for name, total in groups.items():
        index = mesh.groups[name]
        w = share[index] / share[index].sum()
        forces[index] += w[:, None] * np.asarray(total, dtype=np.float64)
    return forces


def edge_traction_forces(mesh: Mesh, group: str, traction) -> np.ndarray:
    """Consistent nodal forces of a uniform traction on a boundary side of an open mesh.

    Each boundary edge with both ends in ``group`` carries ``traction * length``
    (traction per unit *reference* length, i.e. a nominal stress times the unit
    thickness of a 2D sheet), split half to each end. This is the work-consistent load
    of the linear (CST) element: with it a uniform stress state is an exact discrete
    equilibrium (patch test), so the strain field of a stretched sheet is uniform up to
    the boundary. Equal forces per vertex would overload the corners.

    Returns:
      ``[n, 3]`` forces.
    """
    members = np.zeros(mesh.n_vertices, dtype=bool)
    members[mesh.groups[group]] = True
    edges = mesh.boundary_edges
    edges = edges[members[edges[:, 0]] & members[edges[:, 1]]]
    if not len(edges):
        raise ValueError(f"group {group!r} of mesh '{mesh.name}' holds no boundary edge")
    length = np.linalg.norm(mesh.vertices[edges[:, 1]] - mesh.vertices[edges[:, 0]], axis=1)
    forces = np.zeros((mesh.n_vertices, 3))
    load = 0.5 * length[:, None] * np.asarray(traction, dtype=np.float64)[None, :]
    np.add.at(forces, edges[:, 0], load)
    np.add.at(forces, edges[:, 1], load)
    return forces


def axial_cap_forces(mesh: Mesh, force: float, top: str = "cap_top",
                     bottom: str = "cap_bottom", axis: int = 2) -> np.ndarray:
    """``[n, 3]`` forces +-F along coordinate ``axis`` on two vertex groups (GV pull, S74).

    Shares are as equal as possible subject to each group's force centre lying on the
    axis (least-norm correction of equal shares): equal shares on a relaxed mesh put the
    centres ~1e-3 r_c off the axis, a couple that a free shell cannot balance.
    """
    f = np.zeros_like(mesh.vertices)
    others = [k for k in range(3) if k != axis]
    for name, sign in ((top, 1.0), (bottom, -1.0)):
        idx = mesh.groups[name]
        a = np.vstack([np.ones(len(idx)), mesh.vertices[idx][:, others].T])
        w0 = np.full(len(idx), 1.0 / len(idx))
        w = w0 - a.T @ np.linalg.solve(a @ a.T, a @ w0 - np.array([1.0, 0.0, 0.0]))
        f[idx, axis] = sign * force * w
    return f


def rotation_displacements(positions, index, angle, axis=(0.0, 0.0, 1.0),
                           centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``[n, 3]`` displacements that turn the vertices ``index`` rigidly by ``angle``.

    Zero elsewhere. Used for GV torsion (S3.3): the two caps turned by +-theta/2.
    """
    x = np.asarray(positions, dtype=np.float64)
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx  # Rodrigues
    out = np.zeros_like(x)
    rel = x[index] - np.asarray(centre, dtype=np.float64)
    out[index] = rel @ rot.T - rel
    return out


# --------------------------------------------------------------------------- rigid pins
def rigid_pins(positions, fixed_flat: np.ndarray, which: str = "all",
               candidates=None) -> np.ndarray:
    """Flat indices of a minimal statically determinate set of DOFs to pin.

    The rigid motions that the fixed DOFs leave free are ``R z`` with ``z`` in the null
    space of ``R[fixed]``. The 3-2-1 rule on a symmetry axis: A is the vertex at one end
    of the longest principal axis (a GV cone tip; any vertex of a sphere), B the vertex
    farthest from A (the other tip; the antipode), C the vertex farthest from the line
    AB. A is pinned in all directions, B across AB, C normal to the plane ABC; then a
    deformation symmetric about the axis AB (axial stretch, pressure) moves no pinned
    DOF except by a rigid translation along AB, and the pins carry no reaction. DOFs are
    taken greedily in that order (:func:`_greedy_pins`).

    Args:
      positions: ``[n, 3]`` the vertices.
      fixed_flat: ``[3n]`` bool, the DOFs already prescribed.
      which: ``"all"`` (the six rigid motions) or ``"translations"``.
      candidates: ``(A, B, C)`` instead of the automatic choice.
    """
    x = np.asarray(positions, dtype=np.float64)
    modes = rigid_body_modes(x)
    if which == "translations":
        modes = np.tile(np.eye(3), (len(x), 1))
    if fixed_flat.any():
        modes = modes @ scipy.linalg.null_space(modes[fixed_flat], rcond=1e-9)
    k = modes.shape[1]
    if k == 0:
        return np.zeros(0, dtype=np.int64)
    if candidates is not None:
        candidates = [int(v) for v in candidates]
    else:
        candidates = _axis_candidates(x)
    return _greedy_pins(modes, fixed_flat, candidates, k, len(x))


def _axis_candidates(x):
    """The 3-2-1 vertices ``[A, B, C]`` of :func:`rigid_pins`."""
    centre = x.mean(axis=0)
    _, _, axes = np.linalg.svd(x - centre, full_matrices=False)
    along = (x - centre) @ axes[0]
    radial = np.linalg.norm((x - centre) - along[:, None] * axes[0][None, :], axis=1)
    end = along >= along.max() - 1e-9 * (np.ptp(along) + 1.0)
    first = int(np.flatnonzero(end)[np.argmin(radial[end])])   # nearest the axis, one end
    second = int(np.argmax(np.linalg.norm(x - x[first], axis=1)))     # the far end
    line = x[second] - x[first]
    line = line / (np.linalg.norm(line) or 1.0)
    rel = x - x[first]
    third = int(np.argmax(np.linalg.norm(rel - (rel @ line)[:, None] * line[None, :], axis=1)))
    return [first, second, third]


def _greedy_pins(modes, fixed_flat, candidates, k, n):
    # Greedy Gram-Schmidt over the candidates' DOFs: take the DOF whose rigid-motion row
    # has the largest part outside the span of the rows already taken, if that part is
    # at least _PIN_INDEPENDENCE of the row. A DOF that is nearly a combination of the
    # others (e.g. the second vertex's DOF along the line joining it to the first) would
    # pin a *deformation* (the distance between the two), so it is refused.
    chosen, basis = [], np.zeros((0, k))
    for pool in [[3 * v + c for c in range(3)] for v in dict.fromkeys(candidates)] + [
            list(range(3 * n))]:
        pool = [d for d in pool if not fixed_flat[d]]
        while pool and len(chosen) < k:
            rows = modes[pool]
            norms = np.linalg.norm(rows, axis=1)
            rest = rows - (rows @ basis.T) @ basis
            part = np.linalg.norm(rest, axis=1) / np.where(norms > 0, norms, 1.0)
            best = int(np.argmax(part))
            if part[best] < _PIN_INDEPENDENCE:
                break
            chosen.append(pool.pop(best))
            basis = np.vstack([basis, rest[best] / np.linalg.norm(rest[best])])
        if len(chosen) == k:
            break
    if len(chosen) < k:
        raise ValueError("could not find DOFs that pin the rigid-body motions "
                         "(degenerate vertex cloud?)")
    return np.sort(np.asarray(chosen, dtype=np.int64))
