"""Inverse fitting: model parameters tuned by gradient descent through a simulated experiment.

Two ways to get the gradient of a loss with respect to the parameters theta:

* **Quasi-static (implicit differentiation).** The measurement is taken at an
  equilibrium ``x*(theta)`` with ``dE/dx (x*, theta) = 0`` (E = membrane energy + load
  potential, free degrees of freedom only). Differentiating that condition gives the
  adjoint formula::

      dL/dtheta = dL/dtheta|_x  -  (d^2E / dtheta dx)^T v,     H v = dL/dx|_theta,

  with ``H = d^2E/dx^2`` at ``x*``. :func:`equilibrium_gradient` evaluates it with one
  linear solve (dense for small systems, conjugate gradients on Hessian-vector
  products for large ones) and one vector-Jacobian product; the minimiser itself is
  never differentiated (no unrolling, no finite differences).
* **Dynamic (differentiating the integrator).** :func:`checkpointed_rollout` runs
  ``n_steps`` of any step function under ``lax.scan`` with ``jax.checkpoint`` on
  chunks, so reverse-mode memory grows like ``sqrt(n_steps)`` instead of ``n_steps``.
  It and the simulator's form over its compiled chunks and with their reports
  (`dpdjax.simulate.rollout`) share `dpdjax.checkpointed.checkpointed_scan`. On the
  chaotic coupled run (shell in DPD water) the trajectory derivative diverges; `dpdjax.fit_cases.DynamicShellCase` differentiates
  the time average by the fluctuation formula instead.

The optimiser is scipy's L-BFGS-B (:func:`minimize`), optionally in log space for
positive parameters; it keeps the best parameters seen and stops cleanly when the loss
turns NaN.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
import scipy.sparse.linalg

from dpdjax.checkpointed import checkpointed_scan

__all__ = ["equilibrium_gradient", "make_equilibrium_gradient", "checkpointed_rollout", "FitResult", "minimize",
           "DENSE_HESSIAN_LIMIT", "ADJOINT_RTOL"]

DENSE_HESSIAN_LIMIT = 3000
"""Above this many free DOFs the adjoint system is solved by CG on Hessian-vector
products instead of a dense Hessian (3000^2 float64 = 72 MB; the dense LU is then
still well under a second on 2 cores)."""

ADJOINT_RTOL = 1e-10
"""Relative residual of the CG adjoint solve: far below the 1e-6 agreement with finite
differences that the tests ask of the gradient."""


def equilibrium_gradient(energy_fn: Callable, loss_fn: Callable, x_star, theta, *,
                         hessian_solve: Callable | None = None):
    """Loss and its total gradient at an equilibrium, by the adjoint of dE/dx = 0.

    One-off form of :func:`make_equilibrium_gradient` (which see); build that once
    and call it repeatedly when the same experiment is evaluated many times, so its
    pieces are compiled once.
    """
    return make_equilibrium_gradient(energy_fn, loss_fn)(x_star, theta,
                                                         hessian_solve=hessian_solve)


def make_equilibrium_gradient(energy_fn: Callable, loss_fn: Callable):
    """A jit-compiled ``(x_star, theta) -> (loss, dloss/dtheta)`` for one experiment.

    Args:
      energy_fn: ``(x, theta) -> scalar`` energy incl. load potential; ``x`` the free
        DOFs (a flat or shaped array), ``theta`` any pytree of parameters.
      loss_fn: ``(x, theta) -> scalar`` measurement loss at the equilibrium.

    Returns:
      ``gradient(x_star, theta, hessian_solve=None) -> (loss, grad)``, ``grad`` a
      pytree like ``theta``. ``x_star`` is the minimiser of ``energy_fn(., theta)``
      found by any solver (its accuracy bounds the gradient's). ``hessian_solve`` is an
      optional ``rhs -> H^{-1} rhs`` on flat vectors (e.g. a sparse LU of
      :meth:`dpdjax.quasistatic.Problem.hessian`): the stiff shells of Table S3 have
      condition numbers of 1e6-1e8, where a direct solve is the reliable choice.
      Default: a dense solve up to ``DENSE_HESSIAN_LIMIT`` DOFs, CG on Hessian-vector
      products above.
    """
    grad_x = jax.grad(energy_fn, argnums=0)
    loss_parts = jax.jit(jax.value_and_grad(loss_fn, argnums=(0, 1)))
    dense_hessian = jax.jit(jax.hessian(energy_fn, argnums=0))

    @jax.jit
    def hvp(x, theta, u):
        return jax.jvp(lambda y: grad_x(y, theta), (x,), (u.reshape(x.shape),))[1].reshape(-1)

    @jax.jit
    def mixed_vjp(x, theta, v):
        _, pullback = jax.vjp(lambda t: grad_x(x, t), theta)
        return pullback(v.reshape(x.shape))[0]

    def gradient(x_star, theta, *, hessian_solve: Callable | None = None):
        x_star = jnp.asarray(x_star)
        loss, (g_x, g_theta) = loss_parts(x_star, theta)
        flat_gx = g_x.reshape(-1)
        n = flat_gx.size
        if hessian_solve is not None:
            v = jnp.asarray(hessian_solve(np.asarray(flat_gx)), x_star.dtype)
        elif n <= DENSE_HESSIAN_LIMIT:
            v = jnp.linalg.solve(dense_hessian(x_star, theta).reshape(n, n), flat_gx)
        else:
            operator = scipy.sparse.linalg.LinearOperator(
                (n, n), dtype=np.float64,
                matvec=lambda u: np.asarray(hvp(x_star, theta, jnp.asarray(u, x_star.dtype))))
            solution, info = scipy.sparse.linalg.cg(operator, np.asarray(flat_gx),
                                                    rtol=ADJOINT_RTOL, maxiter=20 * n)
            if info != 0:
                raise RuntimeError(f"adjoint CG did not converge (info={info}); the "
                                   "equilibrium Hessian may not be positive definite")
            v = jnp.asarray(solution, x_star.dtype)
        mixed = mixed_vjp(x_star, theta, v)
        return loss, jax.tree_util.tree_map(lambda a, b: a - b, g_theta, mixed)

    return gradient


def checkpointed_rollout(step_fn: Callable, carry, n_steps: int, chunk: int | None = None):
    """``n_steps`` applications of ``step_fn(carry) -> carry`` with sqrt-memory gradients.

    The steps are split into ``n_steps / chunk`` chunks; each chunk is a
    ``jax.checkpoint``-ed ``lax.scan``, so reverse mode stores only the chunk
    boundaries (``n_steps / chunk`` carries) and recomputes one chunk at a time (another
    ``chunk`` carries). ``chunk`` defaults to ``round(sqrt(n_steps))``, which minimises
    the sum. ``chunk = n_steps`` is the plain, un-checkpointed scan (for comparison).

    Returns:
      The final carry.
    """
    if chunk is None:
        chunk = max(1, int(round(math.sqrt(n_steps))))
    if n_steps % chunk:
        raise ValueError(f"n_steps = {n_steps} must be a multiple of chunk = {chunk}")

    def run_chunk(c):
        return jax.lax.scan(lambda s, _: (step_fn(s), None), c, None, length=chunk)[0]

    if chunk == n_steps:
        return run_chunk(carry)
    return checkpointed_scan(lambda c: (run_chunk(c), None), carry, n_steps // chunk)[0]


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`minimize` (all parameters in natural, not log, space)."""

    params: dict
    loss: float
    iterations: int
    evaluations: int
    converged: bool
    message: str
    wall_time: float
    history: list = dataclasses.field(default_factory=list)

    def to_json(self, path) -> None:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(dataclasses.asdict(self), indent=2, default=float))


def minimize(value_and_grad: Callable, start: dict, *, bounds: dict | None = None,
             log_space: Sequence[str] = (), max_iterations: int = 200, gtol: float = 1e-10,
             ftol: float = 1e-14, progress: Callable | None = print,
             checkpoint_path=None) -> FitResult:
    """L-BFGS-B on named scalar parameters.

    Args:
      value_and_grad: ``(dict name -> float) -> (loss, dict name -> dloss/dparam)``.
      start: starting values of the free parameters.
      bounds: optional ``name -> (low, high)`` in natural space (None for open).
      log_space: names fitted as ``log(p)`` (must be positive).
      max_iterations: L-BFGS-B iteration limit.
      gtol, ftol: scipy's projected-gradient and relative-reduction tolerances.
      progress: called with one line per iteration (iteration, loss, |grad|, params);
        None for silence.
      checkpoint_path: where the best parameters so far are written as JSON after
        every evaluation (so a crash or a NaN loses nothing).

    Returns:
      A :class:`FitResult` with the best parameters seen.

    Raises:
      ValueError: a bound that excludes the start, or a non-positive log-space start.
    """
    names = list(start)
    bounds = dict(bounds or {})
    for name in names:
        low, high = bounds.get(name, (None, None))
        value = float(start[name])
        if (low is not None and value < low) or (high is not None and value > high):
            raise ValueError(f"start {name} = {value} lies outside its bounds "
                             f"[{low}, {high}]")
        if name in log_space and value <= 0:
            raise ValueError(f"start {name} = {value}: a log-space parameter must be > 0")
    unknown = set(bounds) - set(names) | set(log_space) - set(names)
    if unknown:
        raise ValueError(f"bounds/log_space name unknown parameters {sorted(unknown)}; "
                         f"free parameters are {names}")

    def to_natural(z):
        return {n: (math.exp(v) if n in log_space else float(v)) for n, v in zip(names, z)}

    def scipy_bounds():
        out = []
        for n in names:
            low, high = bounds.get(n, (None, None))
            if n in log_space:
                low = None if low is None or low <= 0 else math.log(low)
                high = None if high is None else math.log(high)
            out.append((low, high))
        return out

    best = {"loss": math.inf, "params": dict(start)}
    history, counters = [], {"evaluations": 0}
    t0 = time.perf_counter()

    class _NaNLoss(Exception):
        pass

    def objective(z):
        params = to_natural(z)
        loss, grad = value_and_grad(params)
        loss = float(loss)
        counters["evaluations"] += 1
        if not math.isfinite(loss):
            raise _NaNLoss(f"loss is {loss} at {params}")
        g = np.array([float(grad[n]) * (params[n] if n in log_space else 1.0) for n in names])
        if not np.all(np.isfinite(g)):
            raise _NaNLoss(f"gradient is not finite at {params}")
        if loss < best["loss"]:
            best.update(loss=loss, params=params)
            if checkpoint_path is not None:
                _write_best(checkpoint_path, best)
        history.append({"evaluation": counters["evaluations"], "loss": loss,
                        "grad_norm": float(np.linalg.norm(g)), **params})
        return loss, g

    iteration = {"n": 0}

    def callback(z):
        iteration["n"] += 1
        last = history[-1]
        if progress is not None:
            values = " ".join(f"{n}={v:.6g}" for n, v in to_natural(z).items())
            progress(f"iter {iteration['n']:4d}  loss {last['loss']:.6e}  "
                     f"|grad| {last['grad_norm']:.3e}  {values}")

    z0 = np.array([math.log(start[n]) if n in log_space else float(start[n]) for n in names])
    try:
        result = scipy.optimize.minimize(objective, z0, jac=True, method="L-BFGS-B",
                                         bounds=scipy_bounds(), callback=callback,
                                         options={"maxiter": max_iterations, "gtol": gtol,
                                                  "ftol": ftol})
        converged, message = bool(result.success), str(result.message)
    except _NaNLoss as err:
        converged, message = False, f"stopped: {err}; best parameters so far kept"
    return FitResult(params=best["params"], loss=best["loss"], iterations=iteration["n"],
                     evaluations=counters["evaluations"], converged=converged,
                     message=message, wall_time=time.perf_counter() - t0, history=history)


def _write_best(path, best):
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"best_loss": best["loss"], "params": best["params"]},
                               indent=2))
