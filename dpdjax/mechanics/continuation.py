"""Load continuation, buckling and the post-buckled state: :func:`continuation`.

Loads are stepped, each solve starting from the previous shape. After each step the
lowest eigenvalue of the Hessian of ``Pi`` on the free DOFs is computed (shift-invert
Lanczos on the sparse Hessian, :func:`~dpdjax.mechanics.linalg.lowest_eigenpairs`);
the equilibrium is stable while it is positive. Buckling is detected when it crosses
zero (loss of positive definiteness); the critical load (for a pressurised sphere the
buckling pressure of S73) is located by bisection between the last stable and the
first unstable step, and the shell is then pushed along the unstable eigenvector and
re-solved with the saddle-avoiding Newton method to land on the buckled branch
(:func:`buckled_state`; the jump in volume is recorded too). Under pressure control the
snap-through is a jump; volume control (:mod:`dpdjax.mechanics.volume`) follows it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..membrane import MembraneParams
from .problem import Problem
from .solve import Equilibrium, NotConvergedError, solve

__all__ = ["Continuation", "continuation", "buckled_state"]

STEP_ITERATIONS = 25
"""Newton steps allowed for one continuation step from the previous shape (which
converges in ~5 while the path is stable); failing that, the step is past a limit
point and counts as unstable."""
POST_BUCKLING_ITERATIONS = 60
"""Newton steps allowed for a solve from a push past an instability: a snap-through is
a long way (tens of steps)."""


@dataclasses.dataclass
class Continuation:
    """Result of :func:`continuation`.

    Attributes:
      values: ``[k]`` load parameters stepped through.
      states: the :class:`Equilibrium` at each value (on the buckled branch after the
        instability).
      lowest_eigenvalue: ``[k]`` lowest eigenvalue of the Hessian of Pi on the free
        DOFs at each *pre-jump* state (nan if not computed).
      stable: ``[k]`` bool, lowest eigenvalue > 0.
      critical: the critical load (first loss of positive definiteness), located by
        bisection to ``critical_bracket``; None if the path stayed stable.
      critical_bracket: ``(last stable, first unstable)`` load values.
      critical_free: the free DOFs of the stable equilibrium at ``critical_bracket[0]``,
        found by the bisection (a re-solve at that load from an earlier step's state can
        land on another, unstable branch).
      jump: ``(volume before, volume after)`` the buckling jump (closed meshes).
    """

    values: np.ndarray
    states: list
    lowest_eigenvalue: np.ndarray
    stable: np.ndarray
    critical: float | None = None
    critical_bracket: tuple | None = None
    critical_free: np.ndarray | None = None
    jump: tuple | None = None

    @property
    def volumes(self) -> np.ndarray:
        return np.array([s.volume for s in self.states])


def continuation(problem: Problem, params: MembraneParams, load_of: Callable,
                 values: Sequence[float], *, initial=None, check_stability: bool = True,
                 bisections: int = 6, kick: float = 0.05, stop_after_buckling: int | None = None,
                 solve_kwargs: Mapping | None = None, post_buckling: bool = True,
                 progress: Callable | None = None) -> Continuation:
    """Step a load, reusing the previous shape, and detect the first instability.

    Args:
      problem, params: as for :func:`~dpdjax.mechanics.solve.solve`.
      load_of: ``value -> Load`` (e.g. ``lambda p: make_load(problem, pressure=p)``).
      values: increasing load parameters.
      initial: starting shape (default reference).
      check_stability: compute the lowest Hessian eigenvalue at each step.
      bisections: bisection steps on the critical load once it is bracketed.
      kick: after the instability, displace along the unstable mode by ``kick`` x the
        mean edge length (max vertex displacement) before re-solving.
      stop_after_buckling: stop that many steps after the jump (None: run all values).
      solve_kwargs: extra arguments for :func:`~dpdjax.mechanics.solve.solve`.
      post_buckling: after the instability, look for the buckled state (kick along the
        unstable mode and re-solve) and go on; False stops at the critical load.
      progress: optional ``(value, state, lowest_eigenvalue) -> None`` after each step.

    Returns:
      A :class:`Continuation`.
    """
    kwargs = dict(solve_kwargs or {})
    kwargs.setdefault("on_failure", "return")
    values = np.asarray(values, dtype=np.float64)
    states, eig, current = [], [], initial
    critical = bracket = critical_free = jump = None
    last_stable = (None, None)  # (value, free)
    after = 0

    def stable_at(value, start):
        """(stable?, state, unstable mode) at ``value`` starting from ``start``."""
        state = solve(problem, params, load_of(value), start,
                      **{"max_iter": STEP_ITERATIONS, **kwargs})
        if not state.converged:   # no equilibrium near the previous one: past a limit point
            return False, state, None
        vals, vecs = problem.lowest_eigenpairs(state.free, params, load_of(value))
        state.message += f"; lowest Hessian eigenvalue {vals[0]:.3e}"
        return bool(vals[0] > 0), state, (float(vals[0]), vecs[:, 0])

    def buckled(value, state, mode):
        """The stable state at ``value`` found from ``state`` pushed along ``mode``
        (``state`` itself if no start gave one)."""
        load = load_of(value)
        polish = {**kwargs, "max_iter": POST_BUCKLING_ITERATIONS, "on_failure": "return",
                  "avoid_saddles": True}
        found = buckled_state(
            lambda start: solve(problem, params, load, start, **polish),
            lambda st: problem.lowest_eigenpairs(st.free, params, load)[0][0],
            problem, state.free, mode, kick)
        return state if found is None else found

    for value in values:
        if check_stability and critical is None:
            ok, state, eigen = stable_at(value, current)
            lam = np.nan if eigen is None else eigen[0]
            if ok:
                last_stable = (value, state.free)
            else:
                lo, free_lo = last_stable
                if free_lo is None:
                    raise NotConvergedError(f"continuation: already unstable at the first "
                                            f"load {value:g}: {state.message}", state)
                hi = value
                for _ in range(bisections):
                    mid = 0.5 * (lo + hi)
                    ok_mid, trial, eig_mid = stable_at(mid, free_lo)
                    if ok_mid:
                        lo, free_lo = mid, trial.free
                    else:
                        hi = mid
                        if eig_mid is not None:
                            eigen = eig_mid
                critical, bracket = 0.5 * (lo + hi), (float(lo), float(hi))
                critical_free = np.asarray(free_lo)
                before = solve(problem, params, load_of(lo), free_lo, **kwargs).volume
                if not post_buckling:
                    break
                state = buckled(value, state, None if eigen is None else eigen[1])
                jump = (before, state.volume)
        else:
            state = solve(problem, params, load_of(value), current, **kwargs)
            if not state.converged:
                state = buckled(value, state, None)
            lam = np.nan
        eig.append(lam)
        states.append(state)
        current = state.free
        if progress is not None:
            progress(value, state, lam)
        if not state.converged:
            break
        if critical is not None:
            after += 1
            if stop_after_buckling is not None and after > stop_after_buckling:
                break
    eig = np.asarray(eig)
    return Continuation(values=values[:len(states)], states=states, lowest_eigenvalue=eig,
                        stable=eig > 0, critical=critical, critical_bracket=bracket,
                        critical_free=critical_free, jump=jump)


def buckled_state(solve_from: Callable, lowest: Callable, problem: Problem, origin,
                  mode, kick: float, tries: int = 1,
                  merit: Callable = lambda state: state.potential,
                  starts=()) -> Equilibrium | None:
    """Find the buckled equilibrium past an instability.

    Minimise with ``solve_from(start) -> Equilibrium`` (the saddle-avoiding shifted
    Newton method, up to POST_BUCKLING_ITERATIONS steps: a snap-through is a long
    way) from the given ``starts`` (free DOFs) first, then from the free DOFs
    ``origin`` pushed along the unstable ``mode`` (both signs, ``tries`` growing
    amplitudes from ``kick`` x mean edge; or from ``origin`` itself when no mode is
    known); ``lowest(state)`` is the lowest Hessian eigenvalue. Returns the stable
    state of lowest ``merit`` (default Pi) of the first round of starts that gives one,
    else the lowest-merit state (possibly flagged not converged: the continuation then
    stops there), or None if no start gave a finite potential.
    """
    amplitude = 0.0 if mode is None else kick * problem.mean_edge / max(
        np.max(np.abs(mode)), 1e-300)
    rounds = [list(starts)] if len(starts) else []
    rounds += [[origin]] if mode is None else [
        [origin + sign * amplitude * 4.0**k * mode for sign in (1.0, -1.0)]
        for k in range(tries)]
    best = None
    for round_starts in rounds:
        for start in round_starts:
            trial = solve_from(start)
            if not np.isfinite(trial.potential):
                continue
            lam = np.nan
            if trial.converged:
                lam = lowest(trial)
                trial.message += f"; lowest Hessian eigenvalue {lam:.3e}"
            key = (not (trial.converged and lam > 0), merit(trial))
            if best is None or key < best[0]:
                best = (key, trial)
        if best is not None and not best[0][0]:
            return best[1]
    return None if best is None else best[1]

