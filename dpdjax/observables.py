"""Observables: pure functions of the state arrays (no hidden state).

Fluid observables (SI S4):

* `kinetic_temperature`: ``k_BT = sum_k m_k |v_k|^2 / n_dof``.
* `pressure_tensor`: the virial pressure tensor (Irving-Kirkwood, pairwise forces)
  ``P = (sum_k m_k v_k v_k + sum_pairs r_ij F_ij) / V``, split into its kinetic,
  conservative, dissipative and random parts; the scalar pressure is ``tr(P) / 3``.
* `total_momentum`, `mean_squared_displacement`.
* `block_average`: mean and standard error of a correlated time series (host side);
  `block_mean` the same from a fixed number of blocks.
* `fit_line_errors`: a straight line through points with errors in both coordinates.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.dpd.forces import PairTerms

__all__ = [
    "kinetic_temperature",
    "kinetic_stress",
    "PressureTensor",
    "pressure_tensor",
    "scalar_pressure",
    "total_momentum",
    "mean_squared_displacement",
    "block_average",
    "block_mean",
    "fit_line_errors",
]


def kinetic_temperature(velocities: jax.Array, masses: jax.Array,
                        n_constraints: int = 3) -> jax.Array:
    """``[]`` kinetic temperature ``sum m |v|^2 / (3 N - n_constraints)``.

    Args:
      velocities: ``[N, 3]``.
      masses: ``[N]``.
      n_constraints: degrees of freedom removed; 3 for a run whose total momentum is
        conserved (DPD in a periodic box), 0 for none.
    """
    dof = 3 * velocities.shape[0] - n_constraints
    return jnp.sum(masses[:, None] * velocities * velocities) / dof


def kinetic_stress(velocities: jax.Array, masses: jax.Array, volume) -> jax.Array:
    """``[3, 3]`` kinetic part ``sum_k m_k v_k v_k / V`` of the pressure tensor."""
    return jnp.einsum("n,na,nb->ab", masses, velocities, velocities) / volume


class PressureTensor(NamedTuple):
    """The four ``[3, 3]`` parts of the virial pressure tensor (``P_ab``, compression > 0)."""

    kinetic: jax.Array
    conservative: jax.Array
    dissipative: jax.Array
    random: jax.Array

    @property
    def total(self) -> jax.Array:
        return self.kinetic + self.conservative + self.dissipative + self.random


def pressure_tensor(terms: PairTerms, velocities: jax.Array, masses: jax.Array,
                    box: jax.Array) -> PressureTensor:
    """Virial pressure tensor of a periodic DPD fluid, split by force.

    ``P = (sum_k m_k v_k v_k + sum_{i<j} r_ij F_ij) / V`` with the minimum-image ``r_ij``
    and the force ``F_ij`` on i. Evaluated with the `PairTerms` of the step's force (its
    noise and velocities), the random and dissipative parts average to nearly zero at
    equilibrium (exactly zero as ``dt -> 0``).

    Args:
      terms: `dpdjax.dpd.forces.pair_terms` of the state.
      velocities: ``[N, 3]``.
      masses: ``[N]``.
      box: ``[3]`` periodic box sides.

    Returns:
      `PressureTensor`.
    """
    volume = jnp.prod(jnp.asarray(box, velocities.dtype))

    def virial(magnitude):
        forces = terms.force_vectors(magnitude)
        return jnp.einsum("pa,pb->ab", terms.separation, forces) / volume

    return PressureTensor(
        kinetic=kinetic_stress(velocities, masses, volume),
        conservative=virial(terms.conservative),
        dissipative=virial(terms.dissipative),
        random=virial(terms.random),
    )


def scalar_pressure(tensor: jax.Array) -> jax.Array:
    """``[]`` ``tr(P) / 3`` of a ``[..., 3, 3]`` pressure tensor."""
    return jnp.trace(tensor, axis1=-2, axis2=-1) / 3.0


def total_momentum(velocities: jax.Array, masses: jax.Array) -> jax.Array:
    """``[3]`` ``sum_k m_k v_k``."""
    return jnp.sum(masses[:, None] * velocities, axis=0)


def mean_squared_displacement(displacement: jax.Array) -> jax.Array:
    """``[]`` ``<|r(t) - r(0)|^2>`` from the ``[N, 3]`` unwrapped displacement."""
    return jnp.mean(jnp.sum(displacement * displacement, axis=-1))


def block_average(series, min_blocks: int = 8) -> tuple[float, float]:
    """Mean and standard error of a correlated time series by block averaging.

    The series is cut into ``2^m`` blocks of equal length for growing block length; the
    standard error of the block means grows with the block length until the blocks are
    longer than the correlation time, then plateaus (Flyvbjerg & Petersen 1989). The
    largest estimate over block lengths that still leave ``min_blocks`` blocks is returned:
    conservative, and honest for series a few correlation times long.

    Args:
      series: ``[T]`` samples (host numpy or jax array).
      min_blocks: fewest blocks an estimate may rest on.

    Returns:
      ``(mean, standard_error)`` as Python floats.
    """
    x = np.asarray(series, dtype=float).ravel()
    mean = float(x.mean())
    errors = []
    n_blocks = x.size
    while n_blocks >= min_blocks:
        length = x.size // n_blocks
        blocks = x[: n_blocks * length].reshape(n_blocks, length).mean(axis=1)
        errors.append(blocks.std(ddof=1) / np.sqrt(n_blocks))
        n_blocks //= 2
    return mean, float(max(errors)) if errors else float("nan")


def block_mean(series, n_blocks: int) -> tuple[float, float]:
    """Mean and its standard error from ``n_blocks`` contiguous block means (host side).

    For windows whose blocks are known to span several correlation times (the caller
    picks ``n_blocks``); `block_average` finds the block length itself.
    """
    x = np.asarray(series, float)
    means = np.array([b.mean() for b in np.array_split(x, n_blocks)])
    return float(x.mean()), float(means.std(ddof=1) / math.sqrt(n_blocks))


def fit_line_errors(x, y, sx, sy, iterations: int = 20) -> dict:
    """Straight line y = a x + b through points with errors in both (effective variance).

    Weights ``1 / (sy^2 + a^2 sx^2)``, iterated on the slope; the standard errors are the
    weighted least-squares ones, scaled up by sqrt(chi2 / dof) where that exceeds 1.

    Returns:
      dict of ``slope``, ``intercept``, their ``_stderr`` and ``chi2_per_dof``.
    """
    x, y, sx, sy = (np.asarray(v, float) for v in (x, y, sx, sy))
    a = np.polyfit(x, y, 1)[0]
    for _ in range(iterations):
        w = 1.0 / (sy**2 + a**2 * sx**2)
        design = np.stack([x, np.ones_like(x)], 1)
        cov = np.linalg.inv(design.T @ (w[:, None] * design))
        a_new, b = cov @ design.T @ (w * y)
        if abs(a_new - a) <= 1e-12 * abs(a):
            a = a_new
            break
        a = a_new
    chi2 = float(np.sum(w * (y - a * x - b) ** 2))
    dof = max(1, len(x) - 2)
    scale = max(1.0, math.sqrt(chi2 / dof))
    return {"slope": float(a), "intercept": float(b),
            "slope_stderr": float(math.sqrt(cov[0, 0]) * scale),
            "intercept_stderr": float(math.sqrt(cov[1, 1]) * scale),
            "chi2_per_dof": chi2 / dof}
