"""Observables: pure functions of the state arrays (no hidden state).

Fluid observables (SI S4):

* `kinetic_temperature`: ``k_BT = sum_k m_k |v_k|^2 / n_dof``.
* `pressure_tensor`: the virial pressure tensor (Irving-Kirkwood, pairwise forces)
  ``P = (sum_k m_k v_k v_k + sum_pairs r_ij F_ij) / V``, split into its kinetic,
  conservative, dissipative and random parts; the scalar pressure is ``tr(P) / 3``.
* `total_momentum`, `mean_squared_displacement`.
* `block_average`: mean and standard error of a correlated time series (host side).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.dpd.forces import pair_terms
from dpdjax.dpd.species import DPDParameters

__all__ = [
    "kinetic_temperature",
    "kinetic_stress",
    "PressureTensor",
    "pressure_tensor",
    "scalar_pressure",
    "total_momentum",
    "mean_squared_displacement",
    "block_average",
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


def pressure_tensor(
    positions: jax.Array,
    velocities: jax.Array,
    masses: jax.Array,
    species: jax.Array | None,
    pairs: jax.Array,
    params: DPDParameters,
    box: jax.Array,
    seed: jax.Array,
    step: jax.Array,
    dt: jax.Array,
    noise: str = "gaussian",
) -> PressureTensor:
    """Virial pressure tensor of a periodic DPD fluid, split by force.

    ``P = (sum_k m_k v_k v_k + sum_{i<j} r_ij F_ij) / V`` with the minimum-image ``r_ij``
    and the force ``F_ij`` on i. The random and dissipative parts are evaluated with the
    same noise (``seed``, ``step``) and velocities as the step's force; at equilibrium
    they average to nearly zero (exactly zero as ``dt -> 0``).

    Args:
      positions, velocities: ``[N, 3]``.
      masses: ``[N]``.
      species, pairs, params, box, seed, step, dt, noise: as in `dpdjax.dpd.forces.pair_terms`.

    Returns:
      `PressureTensor`.
    """
    terms = pair_terms(positions, velocities, species, pairs, params, box, seed, step, dt,
                       noise)
    volume = jnp.prod(jnp.asarray(box, positions.dtype))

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
