"""Volume control: the equilibrium at a prescribed enclosed volume (:func:`solve_volume`).

The enclosed volume is prescribed and dp is its Lagrange multiplier, found by an
augmented Lagrangian (``lam V + (rho / 2)(V - V_target)^2``, rho ~100 x the shell's
volume stiffness, :func:`volume_stiffness`; the multiplier updated until V is met to
:data:`DEFAULT_VTOL`; each inner solve is an exact equilibrium at its own dp). Unlike
dp, V can be stepped through a snap-through (:mod:`dpdjax.mechanics.volume_path`).

``method="stationary"`` of :func:`solve_volume` is the branch-following corrector of
that continuation: Newton on the Lagrange system for the shape and dp together, with a
line search on its residual (:func:`_bordered_newton`); it converges to the nearest
constrained equilibrium, stable or not, so that an unstable state is seen, not
minimised away.

Before buckling, the volume of a sphere under dp follows S71 (``-d dp / dV = 4 K_a /
(3 R V)``, :func:`volume_stiffness`), that of a GV S78.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.linalg

from ..geometry import enclosed_volume
from ..membrane import MembraneParams
from .loads import Load, make_load
from .problem import Problem
from .solve import (ARMIJO, DEFAULT_RTOL, LINE_SEARCH_STEPS, Equilibrium,
                    check_on_failure, equilibrium_at, report_failure, residual_tolerance,
                    solve)

__all__ = ["volume_stiffness", "solve_volume", "DEFAULT_VTOL"]

DEFAULT_VTOL = 1e-10
"""Volume tolerance of :func:`solve_volume`, relative to the reference volume V_0: a
volume error e moves dp by (stiffness) x e, ~1e-8 of dp at the buckling of the Table S3
shells (whose volume change there is ~1-2 % of V_0); V's own round-off is ~1e-15 V_0."""
_VOLUME_CONTROL_STIFFNESS = 100.0
"""rho of the augmented Lagrangian, in units of the shell's own volume stiffness
-d dp / dV at rest (:func:`volume_stiffness`). It must exceed the negative stiffness of
a post-buckled branch (a fraction of the pre-buckled one) for the constrained minima to
be minima of Pi_AL; 100x also makes the classical multiplier update contract the volume
error by ~1/100 on the pre-buckled branch (the secant does better)."""
_VOLUME_UPDATES = 12
"""Multiplier updates allowed in one volume-controlled solve (~3 needed with the secant)."""


def volume_stiffness(problem: Problem, params: MembraneParams, load: Load | None = None,
                     state=None) -> float:
    """``-d dp / dV`` of the shell at ``state`` (default reference): ``1 / (g^T H^-1 g)``
    with ``g = dV/dx`` and ``H`` the Hessian under pressure control (free DOFs).

    For a sphere, 4 K_a / (3 R V) (S71). Sizes the augmented-Lagrangian term of
    :func:`solve_volume`.
    """
    _require_closed(problem)
    load = make_load(problem) if load is None else load._replace(volume_stiffness=0.0)
    free = problem.free_of(state)
    _, g = problem.volume_and_gradient(free, load)
    inverse = problem.hessian_operator(free, params, load).factor()
    return float(1.0 / (g @ inverse(g)))


def _require_closed(problem: Problem) -> None:
    if not problem.closed:
        raise ValueError("volume control needs a closed mesh")


def volume_control(problem, params, load, stiffness) -> tuple[Load, float]:
    """``(other loads, rho)`` with their defaults: no other load; rho
    ``_VOLUME_CONTROL_STIFFNESS`` x :func:`volume_stiffness` at the reference."""
    base = make_load(problem) if load is None else load
    if stiffness is None:
        stiffness = _VOLUME_CONTROL_STIFFNESS * volume_stiffness(problem, params, base)
    return base, stiffness


def volume_load(base: Load, pressure, stiffness, volume) -> Load:
    """``base`` under volume control: multiplier ``pressure``, rho ``stiffness``, target
    ``volume``."""
    return base._replace(pressure=jnp.asarray(float(pressure)),
                         volume_stiffness=jnp.asarray(float(stiffness)),
                         target_volume=jnp.asarray(float(volume)))


def solve_volume(problem: Problem, params: MembraneParams, volume: float, initial=None, *,
                 pressure: float = 0.0, stiffness: float | None = None,
                 load: Load | None = None, vtol: float = DEFAULT_VTOL,
                 max_updates: int = _VOLUME_UPDATES, on_failure: str = "raise",
                 **solve_kwargs) -> Equilibrium:
    """Equilibrium at a prescribed enclosed volume; the pressure is the multiplier.

    Stationary points of ``U - f.x`` on ``V(x) = volume`` by the augmented Lagrangian
    ``Pi_AL = U - f.x + lam V + (rho / 2)(V - volume)^2``: each inner problem is an
    ordinary minimisation (:func:`~dpdjax.mechanics.solve.solve`, Newton with the
    rank-one volume term through :class:`~dpdjax.mechanics.linalg.LowRankHessian`), so
    it finds *stable* constrained states (for rho above the branch's negative stiffness,
    a minimum of ``Pi_AL`` is a minimum of U on the constraint), and its solution is an
    exact equilibrium at the pressure ``dp = lam + rho (V - volume)`` with its own V
    (``Equilibrium.pressure``). The multiplier is updated (first the classical
    ``lam <- dp``, then a secant on the branch ``dp(V)`` through the equilibria found)
    until ``|V - volume| <= vtol V_0``. Not a stiff penalty: the constraint holds to
    ``vtol`` whatever rho.

    ``method="stationary"`` instead solves the Lagrange system for the shape and dp
    together by Newton's method (:func:`_bordered_newton`): it converges to the nearest
    constrained equilibrium, stable or not (a continuation's corrector).

    Args:
      problem, params: as for :func:`~dpdjax.mechanics.solve.solve` (closed mesh).
      volume: the target volume.
      initial: starting shape (free DOFs or ``[n, 3]`` positions).
      pressure: first multiplier estimate (the expected dp).
      stiffness: rho; default ``_VOLUME_CONTROL_STIFFNESS`` x :func:`volume_stiffness`
        at the reference (pass it when solving many volumes).
      load: other loads (forces, displacements); its pressure is ignored.
      vtol: volume tolerance relative to the reference volume V_0.
      max_updates: multiplier updates allowed.
      on_failure: as for :func:`~dpdjax.mechanics.solve.solve`; also covers a volume
        not reached.
      **solve_kwargs: for the inner solve calls (rtol, max_iter, method, ...).

    Returns:
      An :class:`~dpdjax.mechanics.solve.Equilibrium` whose ``pressure`` is the
      multiplier dp.
    """
    check_on_failure(on_failure)
    _require_closed(problem)
    base, stiffness = volume_control(problem, params, load, stiffness)
    v0 = abs(float(problem.ref.total_volume))
    if solve_kwargs.get("method", "newton") == "stationary":
        eq = _bordered_newton(problem, params, base, float(volume), initial, float(pressure),
                              float(stiffness), vtol * v0, **{
                                  k: v for k, v in solve_kwargs.items() if k != "method"})
        return eq if eq.converged else report_failure(eq, eq.message, on_failure)
    # Start at the target volume (the start scaled about its centroid): a volume error
    # e would make the first Newton step see a pressure rho e, far beyond buckling.
    free = _scaled_to_volume(problem, base, initial, volume)
    multiplier, history, eq = float(pressure), [], None
    message = ""
    for update in range(max_updates):
        eq = solve(problem, params, volume_load(base, multiplier, stiffness, volume), free,
                   **{**solve_kwargs, "on_failure": "return"})
        if not eq.converged:
            message = f"volume control: inner solve failed at multiplier {multiplier:.6g}"
            break
        free = eq.free
        history.append((eq.pressure, eq.volume))
        if abs(eq.volume - volume) <= vtol * v0:
            eq.message += (f"; volume control: |V - V_target| = {abs(eq.volume - volume):.2e}"
                           f" <= {vtol:.0e} V0 after {update + 1} solves, dp = "
                           f"{eq.pressure:.10g}")
            return eq
        (p1, v1) = history[-1]
        if len(history) >= 2 and history[-2][1] != v1:
            p0, v_prev = history[-2]
            multiplier = p1 + (p1 - p0) / (v1 - v_prev) * (volume - v1)
        else:
            multiplier = p1
        message = (f"volume control: |V - V_target| = {abs(eq.volume - volume):.2e} > "
                   f"{vtol:.0e} V0 after {max_updates} multiplier updates")
    eq = dataclasses.replace(eq, converged=False, message=f"{message} ({eq.message})")
    return report_failure(eq, eq.message, on_failure)


def _bordered_newton(problem, params, base, volume, initial, pressure, stiffness,
                     volume_tolerance, *, rtol=DEFAULT_RTOL, atol=None, max_iter=100):
    """Newton on the Lagrange system ``dU/dx + dp g = 0``, ``V = volume`` (``g = dV/dx``)
    for the free DOFs and dp together, with a line search on the residual norm: the
    branch-following corrector of volume continuation (``method="stationary"``
    of :func:`solve_volume`); it converges to the nearest constrained equilibrium,
    stable or not.

    The bordered system ``[[H_L, g], [g^T, 0]] (dx, ddp) = -(r_x, r_V)`` is solved with
    ``H_A = H_L + rho g g^T`` in place of ``H_L`` (the same solution, as ``g . dx`` is
    prescribed; ``H_A`` stays regular where ``H_L``, the pressure-controlled Hessian,
    is singular at the buckling point): ``dx = -z_r - z_g a``,
    ``a = (r_V - g . z_r) / (g . z_g)``, ``ddp = a - rho r_V``, ``z = H_A^-1 (.)``.
    The residual norm is ``|r_x|^2 + (rho |g| r_V)^2`` (r_V in force units).
    """
    dp = pressure
    free = problem.free_of(initial)
    params = jax.tree.map(jnp.asarray, params)

    def residual(free, dp):
        load = base._replace(pressure=jnp.asarray(dp), volume_stiffness=jnp.asarray(0.0))
        _, r_x = problem.value_and_grad(jnp.asarray(free), params, load)
        v, g = problem.volume_and_gradient(free, load)
        return np.asarray(r_x), v - volume, g, load

    r_x, r_v, g, load = residual(free, dp)
    message = "iteration limit reached"
    for it in range(max_iter + 1):
        tol, _ = residual_tolerance(problem, params, load, rtol, atol)(free)
        force = float(np.max(np.abs(r_x), initial=0.0))
        if not (np.isfinite(force) and np.isfinite(r_v)):
            message = "non-finite force (the shape blew up)"
            break
        if force <= tol and abs(r_v) <= volume_tolerance:
            message = "residual below tolerance"
            break
        if it == max_iter:
            break
        hess = problem.hessian_operator(free, params, volume_load(base, dp, stiffness,
                                                                    volume + r_v))
        try:
            inverse = hess.factor()
        except (RuntimeError, scipy.sparse.linalg.MatrixRankWarning):
            message = "singular Hessian"
            break
        z_r, z_g = inverse(r_x), inverse(g)
        a = (r_v - g @ z_r) / (g @ z_g)
        dx, ddp = -z_r - z_g * a, a - stiffness * r_v
        weight = stiffness * float(np.linalg.norm(g))
        merit = float(r_x @ r_x) + (weight * r_v)**2
        t = 1.0
        for _ in range(LINE_SEARCH_STEPS):
            trial = residual(free + t * dx, dp + t * ddp)
            trial_merit = float(trial[0] @ trial[0]) + (weight * trial[1])**2
            if np.isfinite(trial_merit) and trial_merit < (1 - ARMIJO * t) * merit:
                break
            t *= 0.5
        else:
            message = "line search on the residual failed"
            break
        free, dp = free + t * dx, dp + t * ddp
        r_x, r_v, g, load = trial
    eq = equilibrium_at(problem, params, load, free,
                        residual_tolerance(problem, params, load, rtol, atol), it, message)
    if eq.converged and abs(eq.volume - volume) > volume_tolerance:
        eq = dataclasses.replace(eq, converged=False, message=(
            f"volume control: |V - V_target| = {abs(eq.volume - volume):.2e} > "
            f"{volume_tolerance:.2e} ({eq.message})"))
    elif eq.converged:
        eq.message += (f"; volume control (bordered Newton): |V - V_target| = "
                       f"{abs(eq.volume - volume):.2e}, dp = {eq.pressure:.10g}")
    else:
        eq.message = f"volume control (bordered Newton): {eq.message}"
    return eq


def _scaled_to_volume(problem, load, initial, volume):
    """Free DOFs of ``initial`` (default reference) scaled about the centroid so that
    the enclosed volume is ``volume`` (pins and prescribed DOFs stay where they are)."""
    if initial is None:
        x = problem.reference_positions
    else:
        initial = np.asarray(initial, dtype=np.float64)
        x = initial if initial.ndim == 2 else np.asarray(
            problem.positions(jnp.asarray(initial), load))
    current = float(enclosed_volume(jnp.asarray(x), problem.ref.triangles))
    if not current > 0:
        return problem.free_values(x)
    centre = x.mean(axis=0)
    return problem.free_values(centre + (volume / current)**(1.0 / 3.0) * (x - centre))

