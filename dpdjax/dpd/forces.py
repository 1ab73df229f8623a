"""DPD pair forces over a sparse pair list (SI S4.1: Eqs. 1-3, S79, S80).

For a pair ``(i, j)`` with ``r_ij = r_i - r_j`` (minimum image), ``r = |r_ij|``,
``e_ij = r_ij / r``, ``v_ij = v_i - v_j`` and ``w = 1 - r / r_c`` (S79), the force on i is

    F_ij = [ a_ab w                                  (Eq. 1, conservative, w_C = w)
           - gamma_ab w^(2k) (e_ij . v_ij)           (Eq. 2, dissipative, w_D of S80)
           + sigma_ab w^k xi_ij / sqrt(dt) ] e_ij     (Eq. 3, random, w_R = sqrt(w_D))

with the kernel power ``k = k_ab`` of the pair's species (one number for all pairs, or a
per-pair table: `DPDParameters.kernel_power`)

for ``r < r_c`` and zero beyond; ``sigma_ab^2 = 2 k_BT gamma_ab`` and ``xi_ij = xi_ji`` is a
pair-symmetric standard random number (`dpdjax.dpd.noise`). The force on j is ``-F_ij``.

Each pair is evaluated once (the jax-md ``OrderedSparse`` list holds each pair once) and
scattered with ``+F`` on i and ``-F`` on j, so the total momentum is conserved to
round-off. Padded list slots (index ``N``) and pairs beyond ``r_c`` (the list holds pairs
up to ``r_c + skin``) are masked *before* the square root and the divisions, so neither
the forces nor their gradients ever see ``0 / 0``.

Everything is computed in the dtype of ``positions``: the parameter tables are cast to it,
so float32 positions give a float32 step even with ``jax_enable_x64`` on.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.dpd import noise as _noise
from dpdjax.dpd.species import DPDParameters
from dpdjax.geometry import minimum_image

__all__ = ["PairTerms", "minimum_image", "pair_terms", "scatter_pair_forces", "dpd_forces",
           "dpd_virial"]

# Stand-in for ``w`` on masked slots: any value in (0, 1) keeps w^k and its derivative
# finite there; the slot's force is then multiplied by zero.
_MASKED_WEIGHT = 0.5


class PairTerms(NamedTuple):
    """Per-pair quantities of one force evaluation (``P`` list slots).

    Attributes:
      i, j: ``[P]`` bead indices (``N`` on padded slots).
      mask: ``[P]`` True where the slot is a real pair with ``0 < r < r_c``.
      separation: ``[P, 3]`` minimum-image ``r_i - r_j``.
      conservative, dissipative, random: ``[P]`` signed magnitudes of the three forces
        on i along ``e_ij`` (positive = repulsive), zero where ``mask`` is False.
      inverse_distance: ``[P]`` ``1 / r`` (1 on masked slots).
    """

    i: jax.Array
    j: jax.Array
    mask: jax.Array
    separation: jax.Array
    conservative: jax.Array
    dissipative: jax.Array
    random: jax.Array
    inverse_distance: jax.Array

    def total(self) -> jax.Array:
        """``[P]`` magnitude of the total pair force along ``e_ij``."""
        return self.conservative + self.dissipative + self.random

    def force_vectors(self, magnitude: jax.Array | None = None) -> jax.Array:
        """``[P, 3]`` force on i of each pair (``magnitude`` defaults to `total`)."""
        m = self.total() if magnitude is None else magnitude
        return (m * self.inverse_distance)[:, None] * self.separation


def _pair_table(table: jax.Array, si: jax.Array | None, sj: jax.Array | None, dtype):
    """Per-pair entries of an ``[S, S]`` table (a scalar for a one-species system)."""
    table = table.astype(dtype)
    if si is None:
        return table[0, 0]
    return table[si, sj]


def _kernel_power(w: jax.Array, k: float) -> jax.Array:
    """``w^k`` with the cheap exact forms for the common k = 1, 1/2, 1/4, 2."""
    if k == 1.0:
        return w
    if k == 0.5:
        return jnp.sqrt(w)
    if k == 0.25:
        return jnp.sqrt(jnp.sqrt(w))
    if float(k).is_integer():
        return jax.lax.integer_pow(w, int(k))
    return jnp.power(w, k)


def _random_weight(w: jax.Array, params: DPDParameters, si, sj) -> jax.Array:
    """``w^k_ab`` of every slot: one kernel, or a select over the table's distinct k."""
    if not isinstance(params.kernel_power, tuple):
        return _kernel_power(w, params.kernel_power)
    table = params.pair_kernel_powers()
    powers = sorted(set(table.flat))
    # Static [S, S] index of each pair's k into `powers`; one gather per slot, then each
    # distinct kernel (cheap exact forms for 1, 1/2, 1/4) and a select.
    which = jnp.asarray(np.searchsorted(powers, table).astype(np.int32))[si, sj]
    out = _kernel_power(w, powers[0])
    for n, k in enumerate(powers[1:], start=1):
        out = jnp.where(which == n, _kernel_power(w, k), out)
    return out


def _pair_weights(r2, i, j, n: int, species, params: DPDParameters, dtype):
    """Per-slot ``(mask, 1 / r, w, w^k, a, gamma, sigma)`` from the squared distances.

    ``mask`` is True on real pairs with ``0 < r < r_c``; it is applied before the square
    root and the divisions (padded slots and coincident beads have ``r2 = 0``), and
    masked slots get ``r = 1`` and ``w = _MASKED_WEIGHT`` so that every power of ``w`` and
    its derivative stays finite there.
    """
    rc = params.cutoff
    mask = (i < n) & (j < n) & (r2 < rc * rc) & (r2 > 0)
    r2_safe = jnp.where(mask, r2, 1.0)
    if jnp.dtype(r2.dtype) == jnp.float64:
        # XLA's CPU float64 rsqrt costs 4x a sqrt plus a divide (1.6 ms against 0.4 +
        # 0.28 ms at P = 339k): the whole float64 force 22 -> 15.6 ms at N = 24,000
        r = jnp.sqrt(r2_safe)
        inverse_distance = 1.0 / r
    else:
        inverse_distance = jax.lax.rsqrt(r2_safe)
        r = r2_safe * inverse_distance
    w = jnp.where(mask, 1.0 - r / rc, _MASKED_WEIGHT)                    # S79
    if params.n_species == 1:
        si = sj = None
    else:
        si = species.at[i].get(mode="clip")
        sj = species.at[j].get(mode="clip")
    w_random = _random_weight(w, params, si, sj)                         # w_R = w^k
    a = _pair_table(params.conservative, si, sj, dtype)
    gamma = _pair_table(params.dissipative, si, sj, dtype)
    sigma = _pair_table(params.random_amplitude, si, sj, dtype)
    return mask, inverse_distance, w, w_random, a, gamma, sigma


def pair_terms(
    positions: jax.Array,
    velocities: jax.Array,
    species: jax.Array | None,
    pairs: jax.Array,
    params: DPDParameters,
    box: jax.Array,
    seed: jax.Array,
    step: jax.Array,
    dt: jax.Array,
    noise: str = "gaussian",
) -> PairTerms:
    """The three DPD forces of every listed pair (Eqs. 1-3 with S79, S80).

    Args:
      positions: ``[N, 3]`` bead positions (any periodic image).
      velocities: ``[N, 3]`` bead velocities (the predicted ``v~`` of S82 in a step).
      species: ``[N]`` int species ids, or None when ``params`` has one species.
      pairs: ``[2, P]`` int pair list (jax-md sparse ``idx``); slots with index ``N`` are
        padding. Each unordered pair must appear at most once.
      params: `DPDParameters`.
      box: ``[3]`` periodic box sides.
      seed: ``[]`` run seed; step: ``[]`` time-step counter (both key the noise).
      dt: ``[]`` time step (the random force scales with ``1 / sqrt(dt)``).
      noise: ``"gaussian"`` (default) or ``"uniform"`` (unit variance) ``xi``.

    Returns:
      `PairTerms` of the ``P`` slots.
    """
    n = positions.shape[0]
    dtype = positions.dtype
    i, j = pairs[0], pairs[1]
    xi_, xj_ = positions.at[i].get(mode="clip"), positions.at[j].get(mode="clip")
    vi_, vj_ = velocities.at[i].get(mode="clip"), velocities.at[j].get(mode="clip")
    separation = minimum_image(xi_ - xj_, jnp.asarray(box, dtype))
    r2 = jnp.sum(separation * separation, axis=-1)
    mask, inverse_distance, w, w_random, a, gamma, sigma = _pair_weights(
        r2, i, j, n, species, params, dtype)
    w_dissipative = w_random * w_random                                  # S80: w^(2k)

    radial_velocity = jnp.sum(separation * (vi_ - vj_), axis=-1) * inverse_distance
    xi = _noise.pair_noise(noise, seed, step, i, j, dtype)
    zero = jnp.zeros((), dtype)
    conservative = jnp.where(mask, a * w, zero)
    dissipative = jnp.where(mask, -gamma * w_dissipative * radial_velocity, zero)
    random = jnp.where(mask, sigma * w_random * xi * jax.lax.rsqrt(jnp.asarray(dt, dtype)),
                       zero)
    return PairTerms(i, j, mask, separation, conservative, dissipative, random,
                     inverse_distance)


def scatter_pair_forces(pair_forces: jax.Array, i: jax.Array, j: jax.Array, n: int) -> jax.Array:
    """``[N, 3]`` per-bead forces: ``+F`` on i and ``-F`` on j for each ``[P, 3]`` pair force.

    Slots with index ``N`` (padding) are dropped.
    """
    forces = jnp.zeros((n, pair_forces.shape[-1]), pair_forces.dtype)
    return forces.at[i].add(pair_forces, mode="drop").at[j].add(-pair_forces, mode="drop")


def dpd_forces(positions, velocities, species, pairs, params: DPDParameters, box, seed,
               step, dt, noise: str = "gaussian", substep=0, first_from: int = 0,
               noise_pairs: jax.Array | None = None) -> jax.Array:
    """``[N, 3]`` total DPD force on every bead; arguments as in `pair_terms`, and
    ``substep`` (keys the noise of an inner step, `dpdjax.dpd.noise.pair_noise`),
    ``first_from`` (static: pairs with ``i < first_from`` are skipped, the slow force of
    a multiple-time-step run whose inner force holds them) and ``noise_pairs`` (the
    ``[2, P]`` bead ids that key the noise when ``pairs`` index a subset of the beads;
    default ``pairs``).

    The same Eqs. 1-3 as `pair_terms`, arranged for XLA's CPU backend (issue 12, measured
    at N = 24,000 on 2 cores): positions and velocities are gathered as packed ``[N, 6]``
    rows (a row gather is several times cheaper than six scalar gathers), the pair
    arithmetic runs on ``[P]`` component vectors (reducing a short ``[P, 3]`` minor axis
    is slow), and each ``[P]`` intermediate that several consumers read is materialised
    once behind `jax.lax.optimization_barrier` (otherwise XLA fuses the whole pair
    computation into each of the six scatters and repeats it). Together with the hash
    noise this takes 45 ms to ~14 ms, and an even pair capacity (`cell_list.round_capacity`)
    to ~5 ms; the values agree with `pair_terms` to round-off (`tests/test_dpd.py`).

    Both cores. XLA's CPU backend (jax 0.12) already splits large loop fusions over its
    intra-op thread pool: a step of this kernel runs at 1.8 CPU-seconds per wall second
    on 2 cores with no flag. The scatters are serial. Two host devices
    (``jax_num_cpu_devices = 2``) with the pair list split by ``shard_map`` and the
    forces summed by ``psum`` measured slower (20 ms against 12-16 ms at N = 24,000), so
    the engine stays on one device. Measured per step at N = 24,000, P = 336,128, dt =
    1e-4 (jax profiler; 6.45 ms per whole step): the three scatters of the 2P signed
    forces 0.72 ms each, the concatenations feeding them 1.2 ms together, the packed row
    gather and transpose 1.4 ms, the pair arithmetic with the noise 1.4 ms. Two scatters
    per component (``.at[i].add(f).at[j].add(-f)``) instead of the concatenation measure
    the same.
    """
    n = positions.shape[0]
    dtype = positions.dtype
    sep, scale = _pair_scales(positions, velocities, species, pairs, params, box, seed,
                              step, dt, noise, substep, first_from, noise_pairs)
    # per component, one scatter of the 2P signed pair forces (+F on i, -F on j); the
    # [2, P] list flattened is concat([i, j]) for free (a bitcast), and the indices are
    # never negative, so jnp's negative-index wrap (a select over 2P per step) is skipped
    ends = pairs.reshape(-1)
    out = []
    for a in range(3):
        f = scale * sep[a]
        out.append(jnp.zeros(n, dtype).at[ends].add(jnp.concatenate([f, -f]), mode="drop",
                                                     wrap_negative_indices=False))
    return jnp.stack(out, axis=-1)


def dpd_virial(positions, velocities, species, pairs, params: DPDParameters, box, seed,
               step, dt, noise: str = "gaussian") -> jax.Array:
    """``[3, 3]`` pair virial ``sum_pairs r_ij F_ij`` of the total DPD force (Eqs. 1-3;
    arguments as in `dpd_forces`): the pair part of `dpdjax.observables.pressure_tensor`
    times V, computed as `dpd_forces` computes the force (no ``[P, 3]`` arrays, no
    scatter), ~5x cheaper than from `pair_terms`; the Green-Kubo runs of
    `dpdjax.rheology` evaluate it at every step."""
    sep, scale = _pair_scales(positions, velocities, species, pairs, params, box, seed,
                              step, dt, noise)
    rows = [jnp.stack([jnp.sum(scale * sep[a] * sep[b]) for b in range(3)])
            for a in range(3)]
    return jnp.stack(rows)


def _pair_scales(positions, velocities, species, pairs, params: DPDParameters, box, seed,
                 step, dt, noise, substep=0, first_from: int = 0, noise_pairs=None):
    """The ``[P]`` minimum-image separation components and ``|F_ij| / r_ij`` (0 on
    padding and beyond the cutoff) of `dpd_forces` (its docstring: the CPU layout)."""
    n = positions.shape[0]
    dtype = positions.dtype
    i, j = pairs[0], pairs[1]
    i_c, j_c = jnp.minimum(i, n - 1), jnp.minimum(j, n - 1)
    box = jnp.asarray(box, dtype)
    packed = jnp.concatenate([positions, velocities], axis=1)           # [N, 6]
    diff = jax.lax.optimization_barrier((packed[i_c] - packed[j_c]).T)  # [6, P]
    sep = [diff[a] - box[a] * jnp.round(diff[a] * (1.0 / box[a])) for a in range(3)]
    r2 = sep[0] * sep[0] + sep[1] * sep[1] + sep[2] * sep[2]
    mask, inverse_distance, w, w_random, a_ab, gamma, sigma = _pair_weights(
        r2, i, j, n, species, params, dtype)
    if first_from:
        mask = mask & (i >= first_from)
    if params.n_species > 1:
        # materialised: fused with the rest, the per-pair tables and kernels are
        # recomputed by each consumer (measured 48 -> 28 ms at N = 24,000, 3 species, k = 1 and 1/4)
        w, w_random, a_ab, gamma, sigma = jax.lax.optimization_barrier(
            (w, w_random, a_ab, gamma, sigma))
    radial_velocity = (sep[0] * diff[3] + sep[1] * diff[4] + sep[2] * diff[5]) * inverse_distance
    keys = pairs if noise_pairs is None else noise_pairs
    xi = _noise.pair_noise(noise, seed, step, keys[0], keys[1], dtype, substep)
    magnitude = (a_ab * w                                                # Eq. 1
                 - gamma * (w_random * w_random) * radial_velocity       # Eq. 2, S80
                 + sigma * w_random * xi * jax.lax.rsqrt(jnp.asarray(dt, dtype)))  # Eq. 3
    scale = jax.lax.optimization_barrier(
        jnp.where(mask, magnitude * inverse_distance, jnp.zeros((), dtype)))
    return sep, scale
