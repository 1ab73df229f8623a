"""The potential of a loaded membrane on its free degrees of freedom: :class:`Problem`.

The equilibrium shape minimises the total potential (membrane energy plus load
potential) over the free degrees of freedom (DOFs)::

    Pi(x; params, load) = U(x; params) + dp V(x) - sum_i f_i . x_i

* ``U`` is the membrane energy of :func:`dpdjax.membrane.membrane_energy` (S9/S14 + S33).
* ``dp`` is the pressure *difference* outside minus inside: the work done on the shell
  by an external excess pressure is ``-dp dV``, so the load potential is ``+dp V``
  (``V`` the enclosed volume); positive ``dp`` compresses (S66-S71 convention).
* ``f_i`` are constant ("dead") nodal forces, e.g. on vertex groups (tweezers, S65;
  axial pull of a GV, S74).
* Prescribed displacements: a boolean ``[n, 3]`` mask of fixed DOFs, whose positions are
  ``reference + displacement`` exactly; they are *eliminated* (only the free DOFs are
  unknowns), so the constraint holds to the last bit. Rigid-body pins
  (:func:`~dpdjax.mechanics.loads.rigid_pins`) are eliminated the same way.

Global terms. A term ``phi(G(x))`` of a global sum over triangles (the enclosed volume
with the pressure, volume penalty and volume-control terms; the total area with the area
penalty, :mod:`dpdjax.membrane.penalties`) has a dense Hessian, ``phi'(G) d2G + phi''(G)
g g^T``: the first part is local and comes from the coloured products, the second is
rank one (:class:`~dpdjax.mechanics.linalg.LowRankHessian`).

For inverse fitting (implicit differentiation of the equilibrium w.r.t. the
parameters), :attr:`Problem.potential` is the pure, jax-transformable
``Pi(free, params, load)``; at a converged ``free``, ``d free / d params =
-H^-1 d^2 Pi / d free d params`` with ``H`` from :meth:`Problem.hessian`.

The solver's tolerances and Hessians assume float64 (:func:`require_x64`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse

from ..geometry import enclosed_volume, surface_area
from ..membrane import MembraneModel, MembraneParams, Reference, membrane_energy, \
    reference_geometry
from ..mesh.core import Mesh
from .linalg import (HessianPattern, LowRankHessian, hessian_products, lowest_eigenpairs,
                     membrane_pattern, sparse_hessian)
from .loads import Load, dof_mask, rigid_pins

__all__ = ["Problem", "make_problem", "effective_pressure", "require_x64"]

_FORCE_MODULI = ("area_modulus", "shear_modulus", "longitudinal_shear",
                 "anisotropic_stiffness")
"""The in-plane moduli (force per length) that, times the mean edge, size the force unit."""


def require_x64(what: str = "the quasi-static solver") -> None:
    """Raise unless jax runs in float64: the force tolerance (1e-9 of the load), the
    round-off floors and the sparse factorisations of the stiff shells (condition
    numbers 1e6-1e8) are sized for double precision; in float32 the solver would stall
    far above its tolerance or return round-off as an answer."""
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(f"{what} needs float64: call "
                           'jax.config.update("jax_enable_x64", True) at start-up, '
                           "before any jax array is made")


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """A membrane, its constraints and the compiled functions of its potential.

    Build with :func:`make_problem`. Hashable by identity (a valid jit static argument).

    Attributes:
      ref: the stress-free :class:`~dpdjax.membrane.Reference`.
      model: the static :class:`~dpdjax.membrane.MembraneModel`.
      reference_positions: ``[n, 3]`` positions from which displacements are measured
        (usually the stress-free mesh); pinned DOFs stay at these values.
      fixed: ``[n, 3]`` bool, the DOFs eliminated (prescribed ones and pins).
      prescribed: ``[n, 3]`` bool, the user's prescribed DOFs (a subset of ``fixed``).
      free_index: flat indices of the free DOFs (the unknowns), ``[m]``.
      pin_index: flat indices of the rigid-body pins, ``[p]``, ``p <= 6``.
      pattern: the Hessian sparsity and colouring.
      mean_edge: mean edge length of the mesh; with the moduli it gives the force unit
        (:meth:`force_unit`) and it caps the length of shifted Newton steps.
      closed: whether the mesh encloses a volume (pressure loads need it).

    Global terms. The potential's terms of a global scalar ``G`` (:attr:`global_terms`:
    the enclosed volume, carrying the pressure, the volume-control term and the volume
    penalty; the total area, carrying the area penalty) enter as ``phi(G(x))``; their
    Hessian is split into a local part and a rank-one part (:class:`LowRankHessian`).
    """

    ref: Reference
    model: MembraneModel
    reference_positions: np.ndarray
    fixed: np.ndarray
    prescribed: np.ndarray
    free_index: np.ndarray
    pin_index: np.ndarray
    pattern: HessianPattern
    mean_edge: float
    closed: bool
    _fns: dict = dataclasses.field(default_factory=dict, repr=False)

    @property
    def n_vertices(self) -> int:
        return len(self.reference_positions)

    @property
    def n_free(self) -> int:
        return len(self.free_index)

    def force_unit(self, params: MembraneParams) -> float:
        """The membrane's force unit, moduli x mean edge + kappa_b / mean edge, at
        ``params``: the scale of the round-off floor of the solver's tolerance
        (``ROUNDOFF_FORCE``) and of the round-off of ``Pi``."""
        moduli = sum(abs(float(getattr(params, k))) for k in _FORCE_MODULI)
        return moduli * self.mean_edge + abs(float(params.bending)) / self.mean_edge

    # -- pure functions (jax-transformable) --------------------------------------------
    def positions(self, free, load: Load):
        """``[n, 3]`` positions from the free DOFs: fixed DOFs at reference +
        prescribed displacement (pins: reference)."""
        base = jnp.asarray(self.reference_positions) + jnp.where(
            jnp.asarray(self.prescribed), load.displacements, 0.0)
        return base.reshape(-1).at[jnp.asarray(self.free_index)].set(free).reshape(-1, 3)

    def full_potential(self, x, params: MembraneParams, load: Load):
        """``Pi`` of full ``[n, 3]`` positions (module docstring)."""
        value = self._local_terms(x, params, load)
        for _, measure, phi in self.global_terms:
            value = value + phi(measure(x, self.ref.triangles), self.ref, params, load)
        return value

    def local_potential(self, x, params: MembraneParams, load: Load, coefficients):
        """``Pi`` with each global term ``phi(G)`` replaced by ``c G`` (``c`` from
        ``coefficients``, ``[r]``): at ``c = phi'(G(x0))`` its Hessian at ``x0`` is the
        local part of the Hessian of ``Pi`` (:class:`LowRankHessian`)."""
        value = self._local_terms(x, params, load)
        for k, (_, measure, _) in enumerate(self.global_terms):
            value = value + coefficients[k] * measure(x, self.ref.triangles)
        return value

    def _local_terms(self, x, params, load):
        """The terms of ``Pi`` that are sums over triangles and dihedrals: U without
        its global penalties, and the work of the dead forces."""
        return membrane_energy(x, self.ref, params, self.local_model) - jnp.sum(
            load.forces * x)

    @property
    def local_model(self) -> MembraneModel:
        """The model without its global penalties (they are :attr:`global_terms`)."""
        return dataclasses.replace(self.model, area_penalty=False, volume_penalty=False)

    @property
    def global_terms(self) -> tuple:
        """``((name, measure, phi), ...)``: ``measure(x, triangles) -> G`` a sum over
        triangles, ``phi(G, ref, params, load)`` the term's value."""
        terms = []
        if self.model.area_penalty:
            terms.append(("area", surface_area, _area_term))
        if self.closed:
            terms.append(("volume", enclosed_volume, _volume_term if self.model.volume_penalty
                          else _pressure_term))
        return tuple(terms)

    def potential(self, free, params: MembraneParams, load: Load):
        """``Pi(free, params, load)``: the pure function the solver minimises."""
        return self.full_potential(self.positions(free, load), params, load)

    def free_values(self, positions) -> np.ndarray:
        """The free DOFs of ``[n, 3]`` positions."""
        return np.asarray(positions, dtype=np.float64).reshape(-1)[self.free_index]

    def free_of(self, initial=None) -> np.ndarray:
        """The free DOFs ``[m]`` of a starting shape: ``None`` (the reference
        positions), ``[m]`` free DOFs (copied) or ``[n, 3]`` positions."""
        if initial is None:
            return self.free_values(self.reference_positions)
        initial = np.asarray(initial, dtype=np.float64)
        return self.free_values(initial) if initial.ndim == 2 else initial.copy()

    # -- compiled pieces ----------------------------------------------------------------
    def _compiled(self, name):
        if name not in self._fns:
            self._fns.update(_compile(self))
        return self._fns[name]

    def value_and_grad(self, free, params, load):
        """``(Pi, dPi/dfree)`` (jit; one compiled evaluation gives everything)."""
        value, grad, _ = self.evaluate(free, params, load)
        return value, grad.reshape(-1)[self.free_index]

    def evaluate(self, free, params, load):
        """``(Pi, dPi/dx [n, 3], applied nodal load f - dp dV/dx [n, 3])`` (jit)."""
        return self._compiled("evaluate")(free, params, load)

    def volume_and_gradient(self, free, load) -> tuple[float, np.ndarray]:
        """``(V, dV/dfree [m])``: the enclosed volume and its gradient on the free DOFs
        (jit; closed meshes)."""
        volume, grad = self._compiled("volume")(jnp.asarray(free), load)
        return float(volume), np.asarray(grad).reshape(-1)[self.free_index]

    def hvp(self, free, params, load, v):
        """``H v`` on the free DOFs (jit)."""
        return self._compiled("hvp")(free, params, load, v)

    def hessian(self, free, params, load) -> scipy.sparse.csr_matrix:
        """Sparse Hessian of ``Pi`` on the free DOFs, ``[m, m]``.

        Only when it is sparse: a global penalty or volume control adds a dense rank-one
        part; then use :meth:`hessian_operator`.
        """
        hess = self.hessian_operator(free, params, load)
        if hess.rank:
            raise ValueError("the Hessian has a dense low-rank part (global penalty or "
                             "volume control): use Problem.hessian_operator")
        return hess.local

    def hessian_operator(self, free, params, load) -> LowRankHessian:
        """The exact Hessian of ``Pi`` on the free DOFs as local sparse + low rank."""
        x = self.positions(jnp.asarray(free), load).reshape(-1)
        coeff, weight, grads = (np.asarray(a) for a in self._compiled("global_parts")(
            x, params, load))
        full = sparse_hessian(lambda y, s: self._compiled("full_hvp_batch")(
            y, s, params, load, jnp.asarray(coeff)), x, self.pattern)
        free_index = self.free_index
        keep = weight != 0.0
        return LowRankHessian(full[free_index][:, free_index].tocsr(),
                              np.ascontiguousarray(grads[keep][:, free_index].T),
                              weight[keep])

    def curvature_gradients(self, free, params, load, v):
        """Gradients of ``f = v . H v`` (the curvature of ``Pi`` along the mode ``v`` at
        ``free``) with respect to ``(free, params, load)`` (jit; a third derivative of
        ``Pi``: `dpdjax.mechanics.collapse.critical_sensitivities`)."""
        return self._compiled("curvature_gradients")(free, params, load, v)

    def adjoint_gradients(self, free, params, load, w):
        """Gradients of ``w . dPi/dfree`` with respect to ``(params, load)`` at ``free``
        (jit; the adjoint term of `dpdjax.mechanics.collapse.critical_sensitivities`)."""
        return self._compiled("adjoint_gradients")(free, params, load, w)

    def lowest_eigenpairs(self, free, params, load, k: int = 1):
        """The ``k`` lowest eigenpairs of the Hessian of ``Pi`` on the free DOFs
        (:func:`~dpdjax.mechanics.linalg.lowest_eigenpairs`): the state is stable while
        the lowest is positive."""
        return lowest_eigenpairs(self.hessian_operator(free, params, load), k)


def _compile(problem: Problem) -> dict:
    def local_flat(y, params, load, coefficients):
        return problem.local_potential(y.reshape(-1, 3), params, load, coefficients)

    # The local part of the Hessian (LowRankHessian): exact when there is no global term.
    full_hvp_batch = hessian_products(jax.grad(local_flat))

    def global_parts(y, params, load):
        """``(phi'(G) [r], phi''(G) [r], dG/dx [r, 3n])`` of the global terms."""
        x = y.reshape(-1, 3)
        first, second, grads = [], [], []
        for _, measure, phi in problem.global_terms:
            value = measure(x, problem.ref.triangles)
            d1 = jax.grad(phi)(value, problem.ref, params, load)
            first.append(d1)
            second.append(jax.grad(lambda g: jax.grad(phi)(g, problem.ref, params, load))(
                value))
            grads.append(jax.grad(lambda z: measure(z.reshape(-1, 3),
                                                    problem.ref.triangles))(y))
        if not first:
            return jnp.zeros(0), jnp.zeros(0), jnp.zeros((0, y.size))
        return jnp.stack(first), jnp.stack(second), jnp.stack(grads)

    def hvp(free, params, load, v):
        g = jax.grad(problem.potential)
        return jax.jvp(lambda f: g(f, params, load), (free,), (v,))[1]

    def evaluate(free, params, load):
        x = problem.positions(free, load)
        value, grad = jax.value_and_grad(problem.full_potential)(x, params, load)
        applied = load.forces
        if problem.closed:
            applied = applied - effective_pressure(
                load, enclosed_volume(x, problem.ref.triangles)) * jax.grad(
                    enclosed_volume)(x, problem.ref.triangles)
        return value, grad, applied

    def volume(free, load):
        return jax.value_and_grad(enclosed_volume)(problem.positions(free, load),
                                                   problem.ref.triangles)

    def curvature_gradients(free, params, load, v):
        def curvature(f, th, ld):
            return jnp.dot(v, hvp(f, th, ld, v))
        return jax.grad(curvature, argnums=(0, 1, 2))(free, params, load)

    def adjoint_gradients(free, params, load, w):
        def adjoint(th, ld):
            return jnp.dot(w, jax.grad(problem.potential)(free, th, ld))
        return jax.grad(adjoint, argnums=(0, 1))(params, load)

    return {"evaluate": jax.jit(evaluate), "hvp": jax.jit(hvp), "volume": jax.jit(volume),
            "full_hvp_batch": jax.jit(full_hvp_batch), "global_parts": jax.jit(global_parts),
            "curvature_gradients": jax.jit(curvature_gradients),
            "adjoint_gradients": jax.jit(adjoint_gradients)}


def effective_pressure(load: Load, volume):
    """The pressure the shell feels: dp + rho (V - V_target) (= dPi/dV of the load)."""
    return load.pressure + load.volume_stiffness * (volume - load.target_volume)


def _pressure_term(volume, ref, params, load):
    """Load potential of the enclosed volume: dp V plus the augmented-Lagrangian
    volume-control term (rho / 2)(V - V_target)^2
    (:func:`~dpdjax.mechanics.volume.solve_volume`)."""
    return load.pressure * volume + 0.5 * load.volume_stiffness * (
        volume - load.target_volume)**2


def _volume_term(volume, ref, params, load):
    """:func:`_pressure_term` plus the volume penalty k_V (V - V0)^2 / (2 V0)
    (:func:`dpdjax.membrane.penalties.volume_penalty`, as a function of V)."""
    return _pressure_term(volume, ref, params, load) + params.volume_penalty * (
        volume - ref.total_volume)**2 / (2.0 * ref.total_volume)


def _area_term(area, ref, params, load):
    """The area penalty k_A (A - A0)^2 / (2 A0) as a function of A
    (:func:`dpdjax.membrane.penalties.area_penalty`)."""
    return params.area_penalty * (area - ref.total_area)**2 / (2.0 * ref.total_area)


def make_problem(mesh: Mesh, *, model: MembraneModel = MembraneModel(),
                 ref: Reference | None = None,
                 fixed: np.ndarray | Mapping | None = None, pin_rigid: str = "all",
                 reference_positions=None, pin_vertices: Sequence[int] | None = None,
                 **reference_kwargs) -> Problem:
    """Set up a quasi-static problem.

    The problem holds no membrane parameters: they come with each
    :func:`~dpdjax.mechanics.solve.solve`, so one problem serves many parameter sets.

    Args:
      mesh: the membrane (its vertices are the stress-free shape unless ``ref`` given).
      model: which energy terms are on.
      ref: a precomputed reference; default ``reference_geometry(mesh, **reference_kwargs)``.
      fixed: prescribed DOFs, a bool ``[n, 3]`` mask or a :func:`dof_mask` spec.
      pin_rigid: ``"all"`` (default) pins a minimal set of DOFs to remove the rigid
        motions that ``fixed`` leaves (:mod:`dpdjax.mechanics.loads`);
        ``"translations"`` pins only translations: right for a shell held by dead
        *tensile* forces, whose rotations are stiffened by the load
        (``r^T H r = sum f . x_perp > 0``), so it turns freely to its torque-free
        orientation instead of loading the pins with a couple; ``"none"`` keeps all
        rigid modes (singular Hessian).
      reference_positions: displacements are measured from these (default mesh
        vertices).
      pin_vertices: ``(A, B, C)`` for the 3-2-1 pins instead of the automatic choice.
        With dead forces, put A and B on the load's symmetry axis (e.g. the two poles
        of a stretched sphere): pins off that axis make the shell turn a little
        against the loads as it deforms, and the pins then carry the load's couple.
      **reference_kwargs: passed to :func:`~dpdjax.membrane.reference_geometry`
        (``axis=``, ``spontaneous_angle=``).

    Returns:
      A :class:`Problem`.

    Raises:
      RuntimeError: jax is not in float64 (:func:`require_x64`).
    """
    require_x64()
    if ref is None:
        ref = reference_geometry(mesh, **reference_kwargs)
    n = mesh.n_vertices
    if fixed is None:
        prescribed = np.zeros((n, 3), dtype=bool)
    elif isinstance(fixed, Mapping):
        prescribed = dof_mask(mesh, fixed)
    else:
        prescribed = np.asarray(fixed, dtype=bool)
        if prescribed.shape != (n, 3):
            raise ValueError(f"fixed mask must have shape ({n}, 3), got {prescribed.shape}")
    x0 = np.asarray(mesh.vertices if reference_positions is None else reference_positions,
                    dtype=np.float64)
    if pin_rigid not in ("all", "translations", "none"):
        raise ValueError(f"pin_rigid must be 'all', 'translations' or 'none', got {pin_rigid!r}")
    pins = (rigid_pins(x0, prescribed.reshape(-1), pin_rigid, pin_vertices)
            if pin_rigid != "none"
            else np.zeros(0, dtype=np.int64))
    fixed_mask = prescribed.copy().reshape(-1)
    fixed_mask[pins] = True
    if model.volume_penalty and not mesh.closed:
        raise ValueError("MembraneModel.volume_penalty needs a closed mesh")
    edge = float(np.mean(np.linalg.norm(mesh.vertices[mesh.edges[:, 1]]
                                        - mesh.vertices[mesh.edges[:, 0]], axis=1)))
    return Problem(ref=ref, model=model, reference_positions=x0,
                   fixed=fixed_mask.reshape(n, 3), prescribed=prescribed,
                   free_index=np.flatnonzero(~fixed_mask), pin_index=pins,
                   pattern=membrane_pattern(mesh, ref, model), mean_edge=edge,
                   closed=mesh.closed)
