"""Volume continuation through buckling and snap-through: :func:`volume_continuation`.

Unlike dp, the enclosed volume can be stepped through a snap-through: the spherical
branch of a pressurised shell loses stability under volume control at the same
buckling point (S73), and the shell, pushed along the unstable mode, goes over to the
post-buckled branch where dp drops. Each step is solved at its volume by
:func:`~dpdjax.mechanics.volume.solve_volume`, from a tangent predictor
(:func:`_volume_tangent`) and with a branch-following corrector
(``method="stationary"``), so that an unstable state is seen, not minimised away; the
snap itself is found by the saddle-avoiding Newton method (``solve(...,
avoid_saddles=True)``: only shifted, positive-definite steps where H is indefinite, the
inertia of H from an LDL^T factorisation,
:func:`~dpdjax.mechanics.linalg.negative_eigenvalue_count`) from pushes along the
unstable mode or from given shapes (e.g. :func:`~dpdjax.mechanics.measure.mirror_buckled`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from ..membrane import MembraneParams
from .continuation import POST_BUCKLING_ITERATIONS, STEP_ITERATIONS, buckled_state
from .loads import Load
from .problem import Problem
from .solve import check_on_failure, report_failure
from .volume import solve_volume, volume_control, volume_load

__all__ = ["VolumeContinuation", "volume_continuation"]

_SAME_BRANCH = 0.05
"""A minimised state whose dp is within 5 % of the tangent predictor's is on the same
branch; a snap-through drops dp by far more (by 80-95 % for the Table S3 shells), and the
predictor's own error on a continued branch is far less (1e-3 on the pre-buckled one)."""


@dataclasses.dataclass
class VolumeContinuation:
    """Result of :func:`volume_continuation`.

    Attributes:
      targets: ``[k]`` prescribed volumes stepped through.
      states: the :class:`Equilibrium` at each (after any kick onto a buckled branch).
      lowest_eigenvalue: ``[k]`` lowest eigenvalue of the Hessian of ``Pi_AL`` at each
        returned state (> 0: stable under volume control).
      kicked: ``[k]`` whether the continued state was unstable and was replaced by
        the one found along its unstable mode.
      predicted: ``[k]`` the tangent predictor's dp at each step (nan at the first).
      critical_bracket: ``(last stable, first unstable)`` volume of the first
        instability (bisected), None if none.
      peak_bracket: the pressures of those two states: the largest pressure of the
        stable branch lies between them.
      snap: ``(dp on the unstable branch, dp after the kick)`` at the first kick.
      converged: all steps converged to stable states.
      message: why it stopped early, if it did.
    """

    targets: np.ndarray
    states: list
    lowest_eigenvalue: np.ndarray
    kicked: np.ndarray
    predicted: np.ndarray
    critical_bracket: tuple | None = None
    peak_bracket: tuple | None = None
    snap: tuple | None = None
    converged: bool = True
    message: str = ""

    @property
    def volumes(self) -> np.ndarray:
        return np.array([s.volume for s in self.states])

    @property
    def pressures(self) -> np.ndarray:
        return np.array([s.pressure for s in self.states])

    @property
    def peak_pressure(self) -> float | None:
        """Midpoint of :attr:`peak_bracket` (the buckling pressure under volume control)."""
        return None if self.peak_bracket is None else 0.5 * sum(self.peak_bracket)


def volume_continuation(problem: Problem, params: MembraneParams, volumes: Sequence[float],
                        *, initial=None, pressure: float = 0.0,
                        stiffness: float | None = None, load: Load | None = None,
                        bisections: int = 6, kick: float = 0.05, tries: int = 3,
                        post_buckling_starts: Callable | None = None,
                        on_failure: str = "raise", progress: Callable | None = None,
                        solve_kwargs: Mapping | None = None) -> VolumeContinuation:
    """Step a prescribed volume (e.g. down from V_0 past buckling) with
    :func:`~dpdjax.mechanics.volume.solve_volume`.

    Each step starts from the previous state moved along the branch's tangent (a
    first-order predictor of shape and multiplier, :func:`_volume_tangent`). A state is
    stable under volume control when the lowest eigenvalue of the Hessian of ``Pi_AL``
    is positive (iff U is at a minimum on the constraint, for rho large enough).

    * On the branch from the initial state (the spherical one), the corrector follows
      the branch, stable or not (``method="stationary"`` of ``solve_volume``; where
      it fails, the minimiser if its dp stays within _SAME_BRANCH of the predictor's),
      so that an instability is seen rather than minimised away.
    * At the first unstable (or lost) step the critical volume is bisected
      (``critical_bracket``; the pressures there bracket the largest dp of the stable
      branch, ``peak_bracket``). The shell is then minimised at that volume with the
      saddle-avoiding Newton method from the ``post_buckling_starts`` and from pushes
      along the unstable mode (both signs, ``tries`` amplitudes from ``kick`` x mean
      edge); the stable state of lowest U of the first round that gives one is kept:
      the post-buckled branch, where dp drops (``snap``).
    * Past the snap the corrector minimises (stable states are wanted); a dp far from
      ``predicted`` then marks a jump to another branch (the dimple's rim crossing a
      row of vertices gives a saw-tooth dp(V) on a coarse mesh); an unstable step is
      kicked again.

    A step that finds no stable state stops the path; that is reported by
    ``on_failure`` (``"raise"`` NotConvergedError, ``"warn"``, ``"return"``), and
    always in ``converged`` and ``message``.

    Args:
      problem, params: as for :func:`~dpdjax.mechanics.solve.solve` (closed mesh).
      volumes: target volumes, in stepping order.
      initial: starting shape (default reference).
      pressure: the multiplier estimate at the first volume.
      stiffness: rho (default as for ``solve_volume``, computed once).
      load: other loads (forces, displacements).
      bisections: bisection steps on the critical volume (0: none).
      kick, tries: the push along the unstable mode (see above).
      post_buckling_starts: optional ``(positions [n, 3], target, mode [n, 3] or None)
        -> sequence of [n, 3] positions``: shapes to minimise from first at an
        instability (e.g. :func:`~dpdjax.mechanics.measure.mirror_buckled` around the
        mode's largest inward displacement), before the pushes along the mode.
      on_failure: see above.
      progress: optional ``(target, state, lowest_eigenvalue) -> None`` after each step.
      solve_kwargs: for ``solve_volume`` (vtol, rtol, max_iter, ...).

    Returns:
      A :class:`VolumeContinuation`.
    """
    check_on_failure(on_failure)
    base, stiffness = volume_control(problem, params, load, stiffness)
    kwargs = {**dict(solve_kwargs or {}), "stiffness": stiffness, "load": base,
              "on_failure": "return"}
    targets = np.asarray(volumes, dtype=np.float64)

    def solve_at(target, start, guess, **extra):
        return solve_volume(problem, params, float(target), start, pressure=guess,
                            **{**kwargs, **extra})

    def minimise_at(target, guess):
        return lambda start: solve_at(target, start, guess, method="newton",
                                      max_iter=POST_BUCKLING_ITERATIONS, avoid_saddles=True)

    def lowest(state, k=1):
        return problem.lowest_eigenpairs(state.free, params, volume_load(
            base, state.pressure, stiffness, state.volume), k)

    def predict(target, state):
        """Tangent predictor from an accepted ``state``: (start, multiplier guess)."""
        if state is None:
            return initial, float(pressure)
        dx, dp = _volume_tangent(problem, params, base, stiffness, state)
        step = target - state.volume
        return state.free + step * dx, state.pressure + step * dp

    def on_branch(target, start, guess):
        """The branch-following corrector; where it fails (close to a critical point
        its steps along the soft mode are long), the minimiser from the same start, if
        it stays on the branch (dp within _SAME_BRANCH of the predictor's). Returns
        (state or None, the minimiser's state if it left the branch)."""
        state = solve_at(target, start, guess, method="stationary")
        if state.converged:
            return state, None
        state = solve_at(target, start, guess, method="newton", max_iter=STEP_ITERATIONS)
        if state.converged and abs(state.pressure - guess) <= _SAME_BRANCH * abs(guess):
            return state, None
        return None, state if state.converged else None

    states, eig, kicked, predicted = [], [], [], []
    critical = peak = snap = None
    message, converged = "", True
    for target in targets:
        start, guess = predict(target, states[-1] if states else None)
        was_kicked, vecs = False, None
        if snap is None:              # still on the branch from the initial state
            state, elsewhere = on_branch(target, start, guess)
            if state is not None:
                vals, vecs = lowest(state)
        else:                         # past the snap: stable states are wanted
            state, elsewhere = solve_at(target, start, guess, method="newton"), None
            if not state.converged:
                converged, message = False, f"V_target = {target:.10g}: {state.message}"
                break
            vals, vecs = lowest(state)
        if state is None or vals[0] <= 0:
            before = guess if state is None else state.pressure
            if critical is None and states and snap is None:
                critical, peak = _bisect_stability(on_branch, predict,
                                                   lambda st: lowest(st)[0][0], states[-1],
                                                   target, before, bisections)
            if state is None:         # the branch is lost: minimise from the predictor
                mode, origin = None, problem.free_of(start)
            else:                     # unstable: push along the unstable mode
                mode, origin = vecs[:, 0], state.free
            origin_x = np.asarray(problem.positions(jnp.asarray(origin), base))
            extra = [] if elsewhere is None else [elsewhere.free]
            if post_buckling_starts is not None:
                full = np.zeros(3 * problem.n_vertices)
                if mode is not None:
                    full[problem.free_index] = mode
                extra = [problem.free_values(y) for y in post_buckling_starts(
                    origin_x, target, None if mode is None else full.reshape(-1, 3))] + extra
            state = buckled_state(minimise_at(target, before), lambda st: lowest(st)[0][0],
                                  problem, origin, mode, kick, tries,
                                  merit=lambda st: st.energy, starts=extra)
            if state is None or not state.converged:
                converged = False
                message = (f"V_target = {target:.10g}: no equilibrium found past the "
                           f"instability ("
                           f"{'no start converged' if state is None else state.message})")
                break
            vals, _ = lowest(state)
            was_kicked = True
            if snap is None:
                snap = (float(before), float(state.pressure))
        lam = float(vals[0])
        if lam <= 0:
            converged = False
            message = (f"V_target = {target:.10g}: no stable state found (lowest "
                       f"eigenvalue {lam:.3e})")
            break
        states.append(state)
        eig.append(lam)
        kicked.append(was_kicked)
        predicted.append(guess if states[:-1] else np.nan)
        if progress is not None:
            progress(target, state, lam)
    result = VolumeContinuation(targets=targets[:len(states)], states=states,
                                lowest_eigenvalue=np.asarray(eig), kicked=np.asarray(kicked),
                                predicted=np.asarray(predicted),
                                critical_bracket=critical, peak_bracket=peak, snap=snap,
                                converged=converged, message=message)
    if not converged:
        report_failure(state, f"volume continuation: {message}", on_failure)
    return result


def _volume_tangent(problem, params, base, stiffness, state):
    """``(dfree/dV [m], d dp/dV)`` along the equilibrium branch through ``state``:
    from ``H_L dx + g dp = 0``, ``g . dx = dV`` with the Pi_AL Hessian
    ``H_A = H_L + rho g g^T`` (positive definite at a stable state, unlike ``H_L``
    past buckling): ``dx = H_A^-1 g dV / q``, ``dp = (rho - 1/q) dV``, ``q = g H_A^-1 g``."""
    load = volume_load(base, state.pressure, stiffness, state.volume)
    _, g = problem.volume_and_gradient(state.free, load)
    z = problem.hessian_operator(state.free, params, load).factor()(g)
    q = float(g @ z)
    return z / q, stiffness - 1.0 / q


def _bisect_stability(on_branch, predict, lowest, stable_state, target, pressure,
                      bisections):
    """Bisect the volume between a stable state and an unstable (or lost) ``target``
    along the branch; a mid-point off the branch or unstable counts as beyond. Returns
    ``((V stable, V beyond), (dp there, dp there))``; the latter is the predictor's dp
    where no equilibrium on the branch was found (a first-order extrapolation from the
    stable end, exact to O(dV^2) on the nearly linear pre-buckled branch)."""
    lo, hi = stable_state.volume, target
    state_lo, p_hi = stable_state, pressure
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        start, guess = predict(mid, state_lo)
        trial, _ = on_branch(mid, start, guess)
        if trial is not None and lowest(trial) > 0:
            lo, state_lo = mid, trial
        else:
            hi, p_hi = mid, guess if trial is None else trial.pressure
    return (float(lo), float(hi)), (float(state_lo.pressure), float(p_hi))
