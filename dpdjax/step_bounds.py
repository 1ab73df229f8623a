"""Time-step bounds of a coupled run, single step or multiple time stepping (issue 14).

Each bound is a linear-stability limit of the velocity-Verlet family the engine uses
(S81-S84, and the impulse scheme of `dpdjax.simulate` at its two levels), evaluated at
the run's start configuration:

* **the fastest shell mode** ``omega_max``: the largest eigenvalue of ``M^-1/2 H M^-1/2``
  with ``H`` the autodiff Hessian of the membrane energy (S9/S14 + S33) at the current
  vertices and ``M`` the vertex masses (Lanczos on Hessian-vector products). Verlet on a
  harmonic mode is stable for ``omega h < 2``, so the step that integrates the membrane
  force (the single step, or the inner step ``dt / n``) must satisfy ``h < 2 / omega_max``.
* **the friction rate** ``Gamma``: per bead, the largest eigenvalue of
  ``sum_j gamma_ij w_D(r_ij) (1/m_i + 1/m_j) e_ij e_ij^T`` (Eq. 2 with S80: the decay
  rate of the relative velocity along the pair axes). The S82 predictor at lambda = 1/2
  multiplies a relative velocity by ``(1 - Gamma h / 2)^2`` per step: beyond
  ``Gamma h = 2`` the predicted velocity overshoots through zero and the fluctuation-
  dissipation balance of the discrete step is lost, so ``h < 2 / Gamma``. For the light
  shell vertices (m = 0.016 at gamma_sw = 50, k = 1/4) and the gas (m = 1.3e-3) this is
  ~1e-4 tau: their pairs are in the inner group.
* **the conservative DPD stiffness** ``omega_c``: per bead, the square root of the
  largest eigenvalue of ``sum_j (a_ij / r_c) (1/m_i + 1/m_j) e_ij e_ij^T`` (the curvature
  of the S79 soft potential along each pair axis), ``h < 2 / omega_c``.

The fast-group terms (shell mode, friction and stiffness of the pairs with a shell or
gas bead) bound the inner step ``dt / n``; the remaining (water-water) pairs bound the
outer step ``dt``. In a single-step run every term bounds ``dt``. These are necessary
conditions: accuracy asks for less (the temperatures of `experiments/multiple_time_step.py`
are the accuracy test).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.geometry import minimum_image

__all__ = ["StepBounds", "step_bounds", "check_step"]

# omega h and Gamma h at which the Verlet family goes unstable (see the module docstring)
VERLET_LIMIT = 2.0


@dataclasses.dataclass(frozen=True)
class StepBounds:
    """The rates that bound the steps (all in 1/tau; 0 where a term is absent).

    Attributes:
      omega_shell: fastest mode of the shell.
      friction_fast, stiffness_fast: largest friction rate and conservative frequency of
        the pairs with a fast-group bead (the inner step's pairs; all pairs in a
        single-step run).
      friction_slow, stiffness_slow: the same for the remaining pairs (outer step).
      substeps: n of the run the bounds were computed for.
    """

    omega_shell: float
    friction_fast: float
    stiffness_fast: float
    friction_slow: float
    stiffness_slow: float
    substeps: int

    @property
    def inner(self) -> float:
        """Largest stable inner step (the single step when substeps = 1)."""
        rates = [self.omega_shell, self.friction_fast, self.stiffness_fast]
        if self.substeps == 1:
            rates += [self.friction_slow, self.stiffness_slow]
        return VERLET_LIMIT / max(max(rates), 1e-300)

    @property
    def outer(self) -> float:
        """Largest stable outer step (bounded by the slow pairs and by n x inner)."""
        slow = VERLET_LIMIT / max(self.friction_slow, self.stiffness_slow, 1e-300)
        return min(slow, self.substeps * self.inner)

    def describe(self, dt: float) -> str:
        h = dt / self.substeps
        return (f"shell omega_max {self.omega_shell:.3g}/tau (omega h = "
                f"{self.omega_shell * h:.2f}), friction rate {self.friction_fast:.3g}/tau "
                f"(Gamma h = {self.friction_fast * h:.2f}), pair stiffness "
                f"{self.stiffness_fast:.3g}/tau in the inner group; friction "
                f"{self.friction_slow:.3g}/tau, stiffness {self.stiffness_slow:.3g}/tau "
                f"in the outer group (Gamma dt = {self.friction_slow * dt:.2f}): "
                f"stable dt <= {self.outer:.3g} with {self.substeps} substep(s)")


def _largest_pair_rates(x, species, pairs, dpd, box, mass, select):
    """Per bead, the largest eigenvalues of the friction and stiffness tensors of the
    pairs where ``select`` is True (host numpy arrays in, two floats out)."""
    i, j = pairs
    n = x.shape[0]
    keep = (i < n) & (j < n) & select
    i, j = i[keep], j[keep]
    d = minimum_image(x[i] - x[j], np.asarray(box))
    r = np.linalg.norm(d, axis=1)
    inside = (r < dpd.cutoff) & (r > 0)
    i, j, d, r = i[inside], j[inside], d[inside], r[inside]
    if not len(i):
        return 0.0, 0.0
    e = d / r[:, None]
    si, sj = species[i], species[j]
    w = 1.0 - r / dpd.cutoff
    k = np.asarray(dpd.pair_kernel_powers())[si, sj]
    gamma = np.asarray(dpd.dissipative)[si, sj] * w ** (2.0 * k)          # S80: w_D
    stiff = np.asarray(dpd.conservative)[si, sj] / dpd.cutoff
    inv = 1.0 / mass[i] + 1.0 / mass[j]
    ends = np.concatenate([i, j])
    out = []
    for coefficient in (gamma * inv, np.abs(stiff) * inv):
        tensor = np.zeros((n, 3, 3))
        for a in range(3):
            for b in range(a, 3):
                c = np.tile(coefficient * e[:, a] * e[:, b], 2)
                tensor[:, a, b] = tensor[:, b, a] = np.bincount(ends, c, minlength=n)
        out.append(float(np.linalg.eigvalsh(tensor)[:, -1].max()))
    return out[0], math.sqrt(out[1])            # a rate; omega_c = sqrt(lambda_max)


def _omega_shell(sim, params, vertices, mass) -> float:
    """``sqrt(lambda_max(M^-1/2 H M^-1/2))`` by Lanczos on Hessian-vector products."""
    import scipy.sparse.linalg as sla

    from dpdjax import membrane as mb

    model = sim.shell.model
    shape = vertices.shape

    def energy(y):
        return mb.membrane_energy(y, params.reference, params.membrane, model)

    scale = jnp.asarray(1.0 / np.sqrt(mass))[:, None]

    @jax.jit
    def hvp(u):
        u = u.reshape(shape) * scale
        return (jax.jvp(jax.grad(energy), (vertices,), (u,))[1] * scale).ravel()

    op = sla.LinearOperator((vertices.size, vertices.size), dtype=np.float64,
                            matvec=lambda u: np.asarray(hvp(jnp.asarray(u, vertices.dtype)),
                                                        np.float64))
    largest = sla.eigsh(op, k=1, which="LA", return_eigenvectors=False, tol=1e-4)[0]
    return math.sqrt(max(float(largest), 0.0))


def step_bounds(sim, params, state) -> StepBounds:
    """The `StepBounds` of ``sim`` (a `dpdjax.simulate.Simulator`) at ``state`` (host)."""
    md = state.md
    x = np.asarray(md.positions, np.float64)
    dpd = params.dpd
    n = x.shape[0]
    species = (np.zeros(n, np.int32) if sim.species_host is None else sim.species_host)
    mass = np.asarray(dpd.mass, np.float64)[species]
    pairs = np.asarray(state.pairs.idx)
    box = np.asarray(sim.box, np.float64)
    if sim.impulse:
        fast = pairs[0] < sim.n_fast
    else:
        fast = np.ones(pairs.shape[1], bool)
    friction_fast, stiffness_fast = _largest_pair_rates(x, species, pairs, dpd, box,
                                                        mass, fast)
    friction_slow, stiffness_slow = _largest_pair_rates(x, species, pairs, dpd, box,
                                                        mass, ~fast)
    omega = 0.0
    if sim.shell is not None:
        vertices = sim.shell_vertices(md.positions)
        omega = _omega_shell(sim, params, vertices, mass[: sim.n_vertices])
    return StepBounds(omega, friction_fast, stiffness_fast, friction_slow, stiffness_slow,
                      sim.substeps)


def check_step(bounds: StepBounds, dt: float) -> None:
    """Raise ``ValueError`` (one line, the bound printed) if ``dt`` exceeds a bound."""
    n = bounds.substeps
    if dt / n > bounds.inner or dt > bounds.outer:
        hint = (f"run.dt <= {bounds.outer:.3g}" if dt / n <= bounds.inner else
                f"run.dt / run.substeps <= {bounds.inner:.3g} (e.g. run.substeps >= "
                f"{math.ceil(dt / bounds.inner)})")
        raise ValueError(f"run.dt: {dt:g} with {n} substep(s) exceeds the stability "
                         f"bound ({bounds.describe(dt)}); allowed: {hint}")
