"""Equilibrium of a :class:`~dpdjax.mechanics.problem.Problem` at a load: :func:`solve`.

Convergence. The residual is the largest component of ``dPi/dx`` over the free DOFs.
The solver stops when ``residual <= rtol * load_scale + atol``, where ``load_scale``
is the largest nodal load component at the current state: the applied nodal forces
``f_i - dp dV/dx_i`` over all DOFs and the support reactions at prescribed (non-pin)
DOFs (the load of a displacement-driven problem), and ``atol`` is a round-off floor,
:data:`ROUNDOFF_FORCE` times the membrane's force unit (:meth:`Problem.force_unit`:
moduli x mean edge length + kappa_b / mean edge length). Non-convergence raises
:class:`NotConvergedError` by default, or returns a result with ``converged=False`` and
a message (``on_failure="return"``/``"warn"``): never silently (:func:`check_on_failure`,
:func:`report_failure`, shared by every solver of the package).

Methods. ``"newton"`` (default): Newton's method on the free DOFs with the exact sparse
Hessian (:meth:`Problem.hessian_operator`), a sparse LU solve (through the Woodbury
identity when a global term adds a rank-one part), a Levenberg shift when the step is
not a descent direction, and a backtracking line search. ``"trust-krylov"``,
``"trust-ncg"``, ``"newton-cg"`` and ``"l-bfgs-b"`` call :func:`scipy.optimize.minimize`
with jax gradients and Hessian-vector products (products with the cached sparse
Hessian). Those rely on measurable decreases of ``Pi``, and ``Pi`` carries a round-off
of ~eps x moduli x area (each triangle's energy is a difference of O(1) invariants), so
on the stiff shells they stall near rtol ~1e-6; the Newton line search accepts a step
that halves the residual while ``Pi`` stays within that round-off, and gets to rtol 1e-9.

Saddle avoidance (``avoid_saddles=True``): the inertia of H is tested at every step
(:func:`~dpdjax.mechanics.linalg.negative_eigenvalue_count`) and, where H is
indefinite, only shifted, positive-definite steps are taken, so that the iteration
cannot end on a saddle: for finding a buckled state past an instability.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
import scipy.sparse.linalg

from ..geometry import enclosed_volume
from ..membrane import MembraneParams, membrane_energy
from .linalg import lowest_eigenpairs, negative_eigenvalue_count
from .loads import Load
from .problem import Problem, effective_pressure, require_x64

__all__ = ["Equilibrium", "NotConvergedError", "solve", "check_on_failure",
           "report_failure", "DEFAULT_RTOL", "ROUNDOFF_FORCE"]

DEFAULT_RTOL = 1e-9
"""Default relative force tolerance: the residual force on every free DOF is below
1e-9 of the largest nodal load. Far below any measurement here (moduli to 1e-3), and
reachable in float64 (round-off of the forces is ~1e-13 of the load for these meshes)."""

ROUNDOFF_FORCE = 1e-11
"""Absolute floor of the tolerance, in units of the membrane's force unit
(:meth:`Problem.force_unit`): the force round-off of float64 sums over a few thousand
triangles, so an unloaded state counts as converged instead of chasing noise."""

LINE_SEARCH_STEPS = 40
"""Halvings of a step tried by a backtracking line search (to 2^-40 of the step)."""
ARMIJO = 1e-4
"""Armijo's sufficient-decrease fraction of the first-order model (the usual 1e-4)."""
_SHIFT_START = 1e-10
"""First Levenberg shift, relative to the mean |diagonal| of the Hessian."""
_SHIFT_GROWTH = 100.0
_INDEFINITE_SHIFT = 1.5
"""On an indefinite H (past buckling) the shift starts at 1.5 |lambda_min|: H + shift I
is then positive definite and the step has its largest part along the unstable mode."""
_INDEFINITE_SHIFT_GROWTH = 4.0
_INDEFINITE_STEP = 0.5
"""Cap on such a step's largest DOF change, in mean edge lengths: the shifted model is
only trusted near the current shape (a longer step could fold triangles over)."""
_UNBALANCED = 1e-2
"""A pin reaction above 1e-2 of the load scale means an unbalanced load (a net force or
torque on a free shell). Below it, a reaction is legitimate: dead forces on a deforming
shell acquire a torque about the pins of order strain x load (the shell would turn a
little if free); it is reported in ``Equilibrium.pin_reaction``. A reaction within the
force tolerance is round-off whatever the load (an unloaded shell with a pre-stress,
e.g. a constant Kantor theta0 on a sphere, has a load scale of 0)."""
_ON_FAILURE = ("raise", "warn", "return")


@dataclasses.dataclass
class Equilibrium:
    """Result of :func:`solve`.

    Attributes:
      positions: ``[n, 3]`` equilibrium positions.
      free: ``[m]`` free DOFs (pass as ``initial`` to continue from this state).
      energy: membrane energy U.
      potential: total potential Pi (U + load potential).
      residual: max |dPi/dx| over the free DOFs.
      tolerance: the residual the solver had to reach (rtol * load_scale + atol).
      load_scale: max nodal load component (module docstring).
      iterations: outer iterations (Newton steps, or scipy's nit).
      converged: residual <= tolerance.
      message: what happened.
      reactions: ``[n, 3]`` support forces dPi/dx at the fixed DOFs (zero at free DOFs);
        what the supports must push with to hold the prescribed displacements.
      pin_reaction: max |reaction| at the rigid-body pins (~0 for a balanced load).
      volume: enclosed volume (closed meshes; nan otherwise).
      pressure: the pressure the shell is in equilibrium with, dp + rho (V - V_target)
        (the load's dp under pressure control; the Lagrange multiplier under volume
        control, :func:`~dpdjax.mechanics.volume.solve_volume`); nan for open meshes.
    """

    positions: np.ndarray
    free: np.ndarray
    energy: float
    potential: float
    residual: float
    tolerance: float
    load_scale: float
    iterations: int
    converged: bool
    message: str
    reactions: np.ndarray
    pin_reaction: float
    volume: float
    pressure: float = float("nan")


class NotConvergedError(RuntimeError):
    """The minimiser stopped before the residual force met the tolerance."""

    def __init__(self, message: str, result: "Equilibrium"):
        super().__init__(message)
        self.result = result


def check_on_failure(on_failure: str) -> None:
    """Reject an ``on_failure`` other than ``"raise"``, ``"warn"`` or ``"return"``."""
    if on_failure not in _ON_FAILURE:
        raise ValueError(f"on_failure must be 'raise', 'warn' or 'return', got {on_failure!r}")


def report_failure(result, message: str, on_failure: str, stacklevel: int = 2):
    """A failed ``result``, as ``on_failure`` says: raise :class:`NotConvergedError`
    (``"raise"``), warn (``"warn"``; ``stacklevel`` as if the caller warned itself: 2
    points at the caller's caller) or return it quietly (``"return"``); the result
    itself carries ``converged`` and ``message``."""
    if on_failure == "raise":
        raise NotConvergedError(message, result)
    if on_failure == "warn":
        warnings.warn(message, RuntimeWarning, stacklevel=stacklevel + 1)
    return result


def solve(problem: Problem, params: MembraneParams, load: Load, initial=None, *,
          method: str = "newton", rtol: float = DEFAULT_RTOL, atol: float | None = None,
          max_iter: int = 100, on_failure: str = "raise",
          avoid_saddles: bool = False) -> Equilibrium:
    """Minimise ``Pi`` over the free DOFs (module docstring).

    Args:
      problem: from :func:`~dpdjax.mechanics.problem.make_problem`.
      params: membrane parameters.
      load: from :func:`~dpdjax.mechanics.loads.make_load`.
      initial: ``[m]`` free DOFs or ``[n, 3]`` positions to start from (default the
        reference positions, i.e. the stress-free shape).
      method: ``"newton"`` (sparse direct), or ``"trust-krylov"``, ``"trust-ncg"``,
        ``"newton-cg"``, ``"l-bfgs-b"`` (scipy.optimize.minimize).
      rtol: relative force tolerance (to the load scale).
      atol: absolute force tolerance; default ``ROUNDOFF_FORCE`` x force unit.
      max_iter: iteration limit.
      on_failure: ``"raise"`` (NotConvergedError, default), ``"warn"`` or ``"return"``;
        the result always carries ``converged`` and ``message``.
      avoid_saddles: Newton only: test the inertia of H at every step
        (:func:`negative_eigenvalue_count`, one more factorisation) and, where it is
        indefinite, take only shifted steps (H + shift I positive definite), so that the
        iteration cannot end on a saddle; for finding a buckled state past an
        instability. Default off: a plain Newton step is taken whenever it goes
        downhill with positive curvature along it.

    Returns:
      An :class:`Equilibrium`.
    """
    check_on_failure(on_failure)
    require_x64()
    if not problem.closed and float(np.max(np.abs(np.asarray(load.pressure)))) != 0.0:
        raise ValueError("a pressure load needs a closed mesh")
    free = problem.free_of(initial)
    params = jax.tree.map(jnp.asarray, params)
    tolerance = residual_tolerance(problem, params, load, rtol, atol)
    method_l = method.lower()
    if method_l == "newton":
        free, iterations, message = _newton(problem, params, load, free, tolerance, max_iter,
                                            avoid_saddles)
    elif method_l in ("trust-krylov", "trust-ncg", "newton-cg", "l-bfgs-b"):
        free, iterations, message = _scipy_minimize(problem, params, load, free, tolerance,
                                                    max_iter, method_l)
    else:
        raise ValueError(f"unknown method {method!r}; use 'newton', 'trust-krylov', "
                         "'trust-ncg', 'newton-cg' or 'l-bfgs-b'")
    result = equilibrium_at(problem, params, load, free, tolerance, iterations, message)
    if not result.converged:
        report_failure(result, result.message, on_failure)
    return result


def residual_tolerance(problem, params, load, rtol=DEFAULT_RTOL, atol=None) -> Callable:
    """``free -> (rtol * load_scale + atol, load_scale)`` (module docstring); ``atol``
    default ``ROUNDOFF_FORCE`` x :meth:`Problem.force_unit`."""
    if atol is None:
        atol = ROUNDOFF_FORCE * problem.force_unit(params)

    def tolerance(free):
        _, grad, applied = (np.asarray(a) for a in problem.evaluate(jnp.asarray(free),
                                                                    params, load))
        support = np.abs(grad[problem.prescribed]) if problem.prescribed.any() else [0.0]
        scale = max(float(np.max(np.abs(applied))), float(np.max(support)))
        return rtol * scale + atol, scale

    return tolerance


def equilibrium_at(problem, params, load, free, tolerance, iterations,
                   message) -> Equilibrium:
    """The :class:`Equilibrium` at ``free`` (converged or not, and why), reporting nothing."""
    free_j = jnp.asarray(free)
    value, grad = problem.value_and_grad(free_j, params, load)
    residual = float(np.max(np.abs(np.asarray(grad)), initial=0.0))
    tol, scale = tolerance(free)
    x = np.asarray(problem.positions(free_j, load))
    _, full_grad, _ = problem.evaluate(free_j, params, load)
    reactions = np.where(problem.fixed, np.asarray(full_grad), 0.0)
    pins = reactions.reshape(-1)[problem.pin_index]
    pin_reaction = float(np.max(np.abs(pins), initial=0.0))
    converged = bool(np.isfinite(residual) and residual <= tol)
    if converged and pin_reaction > _UNBALANCED * scale + tol:
        converged = False
        message = (f"the load is not balanced: the rigid-body pins carry a reaction of "
                   f"{pin_reaction:.3e} (load scale {scale:.3e}); a free shell needs a "
                   "self-equilibrated load")
    if not converged and "not balanced" not in message:
        message = (f"not converged after {iterations} iterations: residual force "
                   f"{residual:.3e} > tolerance {tol:.3e} ({message})")
    elif converged:
        message = f"converged in {iterations} iterations: residual {residual:.3e} <= {tol:.3e}"
    volume = (float(enclosed_volume(jnp.asarray(x), problem.ref.triangles))
              if problem.closed else float("nan"))
    return Equilibrium(
        positions=x, free=np.asarray(free), energy=float(membrane_energy(
            jnp.asarray(x), problem.ref, params, problem.model)),
        potential=float(value), residual=residual, tolerance=tol, load_scale=scale,
        iterations=int(iterations), converged=converged, message=message,
        reactions=reactions, pin_reaction=pin_reaction, volume=volume,
        pressure=float(effective_pressure(load, volume)) if problem.closed
        else float("nan"))


def _newton(problem, params, load, free, tolerance, max_iter, avoid_saddles=False):
    """Damped Newton with the sparse Hessian; returns (free, iterations, message)."""
    vg = problem.value_and_grad
    value, grad = (np.asarray(a) for a in vg(jnp.asarray(free), params, load))
    noise = _energy_noise(problem, params, load)
    last_shift = 0.0
    for it in range(max_iter + 1):
        residual = float(np.max(np.abs(grad), initial=0.0))
        tol, _ = tolerance(free)
        if not np.isfinite(residual):
            return free, it, "non-finite force (the shape blew up)"
        if residual <= tol:
            return free, it, "residual below tolerance"
        if it == max_iter:
            break
        hess = problem.hessian_operator(free, params, load)
        # the shift is sized by the local (physical) stiffness, not by a stiff global term
        scale = float(np.mean(np.abs(hess.local.diagonal()))) or 1.0
        shift, accepted = last_shift / _SHIFT_GROWTH, False  # 0 after a plain step
        indefinite = None    # lowest eigenvalue of H, computed after a first rejection
        if avoid_saddles:
            try:
                if negative_eigenvalue_count(hess) > 0:
                    indefinite = float(lowest_eigenpairs(hess)[0][0])
                    shift = max(shift, _INDEFINITE_SHIFT * -indefinite)
            except (RuntimeError, scipy.sparse.linalg.ArpackError):
                pass          # no inertia at this point: the ordinary rules apply
        for _ in range(12):
            try:
                step = -hess.shifted(shift).factor()(grad) if shift else -hess.factor()(grad)
            except (RuntimeError, scipy.sparse.linalg.MatrixRankWarning):
                step = None
            slope = float(grad @ step) if step is not None else np.nan
            # Descent and positive curvature along the step: an indefinite H (beyond a
            # buckling point) gives a Newton step towards the saddle; the shift then
            # grows until the step goes downhill along the unstable mode. With a shift
            # above -lambda_min, H + shift I is positive definite and the step minimises
            # the shifted model: no curvature test, but a cap on its length.
            if indefinite is not None and shift > -indefinite and step is not None:
                cap = _INDEFINITE_STEP * problem.mean_edge / max(np.max(np.abs(step)), 1e-300)
                step = step * min(1.0, cap)
                slope *= min(1.0, cap)
                curvature = 1.0
            else:
                curvature = float(step @ (hess @ step)) if step is not None else np.nan
            if (step is not None and np.all(np.isfinite(step)) and slope < 0
                    and curvature > 0):
                accepted, t = _line_search(vg, params, load, free, value, grad, step, slope,
                                           noise)
                if accepted:
                    break
            if indefinite is None:
                try:
                    indefinite = float(lowest_eigenpairs(hess)[0][0])
                except (RuntimeError, scipy.sparse.linalg.ArpackError):
                    indefinite = np.inf
            if indefinite < 0:
                shift = max(_INDEFINITE_SHIFT * -indefinite,
                            shift * _INDEFINITE_SHIFT_GROWTH)
            else:
                shift = (_SHIFT_START * scale if shift < _SHIFT_START * scale
                         else shift * _SHIFT_GROWTH)
        last_shift = (shift if shift >= _SHIFT_START * scale * _SHIFT_GROWTH
                      and not (indefinite is not None and indefinite < 0) else 0.0)
        if not accepted:
            return free, it, "no descent step found (line search failed at every shift)"
        free = free + t * step
        value, grad = (np.asarray(a) for a in vg(jnp.asarray(free), params, load))
    return free, max_iter, "iteration limit reached"


def _energy_noise(problem, params, load) -> float:
    """Round-off of Pi: each triangle's energy is a difference of O(1) invariants
    (alpha = a c - 1, ...), so Pi carries an absolute error ~ eps x moduli x area,
    whatever the strain; plus that of the load terms. A safety factor 1e3."""
    x = problem.reference_positions
    area = float(np.sum(np.asarray(problem.ref.area)))
    moduli = problem.force_unit(params) / problem.mean_edge
    loads = float(np.sum(np.abs(np.asarray(load.forces) * x)))
    if problem.closed:
        loads += abs(float(load.pressure)) * abs(float(problem.ref.total_volume))
    return 1e3 * np.finfo(np.float64).eps * (moduli * area + loads
                                             + abs(float(params.bending)) * len(x))


def _line_search(vg, params, load, free, value, grad, step, slope, noise):
    """Backtracking: Armijo on Pi, or (for round-off-limited final steps) a halving of
    the residual with Pi unchanged to within its round-off ``noise``."""
    norm0 = float(np.max(np.abs(grad)))
    t = 1.0
    for _ in range(LINE_SEARCH_STEPS):
        trial_value, trial_grad = vg(jnp.asarray(free + t * step), params, load)
        trial_value = float(trial_value)
        if np.isfinite(trial_value):
            if trial_value <= value + ARMIJO * t * slope:
                return True, t
            if (trial_value <= value + noise
                    and float(np.max(np.abs(np.asarray(trial_grad)))) < 0.5 * norm0):
                return True, t
        t *= 0.5
    return False, 0.0


def _scipy_minimize(problem, params, load, free, tolerance, max_iter, method):
    cache = {}

    def fun(f):
        value, grad = problem.value_and_grad(jnp.asarray(f), params, load)
        return float(value), np.asarray(grad)

    def hessp(f, p):
        key = f.tobytes()
        if cache.get("key") != key:
            cache.update(key=key, hess=problem.hessian_operator(f, params, load))
        return cache["hess"] @ p

    tol, _ = tolerance(free)
    options = {"maxiter": max_iter}
    if method == "l-bfgs-b":
        options.update(gtol=tol, ftol=0.0, maxcor=30)
    elif method in ("trust-krylov", "trust-ncg"):
        options.update(gtol=tol)
    else:
        options.update(xtol=1e-14)
    out = scipy.optimize.minimize(fun, free, jac=True, method=method,
                                  hessp=None if method == "l-bfgs-b" else hessp,
                                  options=options)
    return np.asarray(out.x), int(getattr(out, "nit", 0)), f"scipy {method}: {out.message}"
