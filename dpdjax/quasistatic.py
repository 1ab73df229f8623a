"""Quasi-static equilibrium of a membrane under load, by energy minimisation.

The equilibrium shape minimises the total potential over the free degrees of freedom::

    Pi(x; params, load) = U(x; params) + dp V(x) - sum_i f_i . x_i

(``U`` the membrane energy, S9/S14 + S33; ``dp`` outside minus inside, positive
compresses, S66-S71; ``f_i`` dead nodal forces, S65, S74). This module is the public
face of :mod:`dpdjax.mechanics`, where each part lives with the docstring that explains
its numerics:

* :mod:`~dpdjax.mechanics.problem`: :class:`Problem`, :func:`make_problem` (the
  potential, prescribed DOFs eliminated, global terms as rank-one Hessian updates;
  float64 required);
* :mod:`~dpdjax.mechanics.loads`: :class:`Load`, :func:`make_load` and the loads of the
  S3 experiments; the rigid-body pins of a free shell;
* :mod:`~dpdjax.mechanics.solve`: :func:`solve` (sparse Newton or scipy), the
  convergence test, :class:`Equilibrium`, :class:`NotConvergedError`;
* :mod:`~dpdjax.mechanics.continuation`: :func:`continuation`, buckling and the
  post-buckled state;
* :mod:`~dpdjax.mechanics.volume`, :mod:`~dpdjax.mechanics.volume_path`: volume control
  (:func:`solve_volume`, :func:`volume_continuation` through snap-through);
* :mod:`~dpdjax.mechanics.linalg`: sparse Hessians, low-rank updates, eigenpairs,
  inertia;
* :mod:`~dpdjax.mechanics.measure`: strains of a sheet, line fits, the mirror-buckled
  start.
"""

from __future__ import annotations

from .geometry import enclosed_volume, surface_area
from .mechanics.continuation import Continuation, continuation
from .mechanics.linalg import (HessianPattern, LowRankHessian, hessian_pattern,
                               lowest_eigenpairs, negative_eigenvalue_count,
                               rigid_body_modes, sparse_hessian)
from .mechanics.loads import (Load, axial_cap_forces, dof_mask, edge_traction_forces,
                              group_forces, make_load, rotation_displacements)
from .mechanics.measure import (affine_fit, biot_strain, fit_line, fit_proportional,
                                mirror_buckled, sheet_strains)
from .mechanics.problem import Problem, make_problem
from .mechanics.solve import (DEFAULT_RTOL, ROUNDOFF_FORCE, Equilibrium,
                              NotConvergedError, solve)
from .mechanics.volume import DEFAULT_VTOL, solve_volume, volume_stiffness
from .mechanics.volume_path import VolumeContinuation, volume_continuation

__all__ = [
    "Load", "Problem", "Equilibrium", "Continuation", "NotConvergedError",
    "make_problem", "make_load", "dof_mask", "solve", "continuation",
    "solve_volume", "volume_continuation", "VolumeContinuation", "volume_stiffness",
    "mirror_buckled",
    "LowRankHessian",
    "rigid_body_modes", "sparse_hessian", "HessianPattern", "hessian_pattern",
    "lowest_eigenpairs", "negative_eigenvalue_count", "edge_traction_forces",
    "group_forces", "axial_cap_forces", "affine_fit", "biot_strain",
    "fit_line", "fit_proportional", "rotation_displacements", "sheet_strains",
    "enclosed_volume", "surface_area",
    "DEFAULT_RTOL", "DEFAULT_VTOL", "ROUNDOFF_FORCE",
]
