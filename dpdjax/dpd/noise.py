"""Pair-symmetric random numbers for the DPD random force (SI S4.1, Eq. 3).

The random force on bead i from bead j is ``sigma w_R xi_ij e_ij / sqrt(dt)`` and on j
from i it is the opposite, so ``xi_ij`` must equal ``xi_ji``. Each ``xi`` is a pure
function of ``(seed, step, min(i, j), max(i, j))`` computed with the counter-based
Threefry-2x32 generator (Salmon et al., SC'11; the generator behind ``jax.random``):

* the Threefry key is a hash of ``(seed, step)``;
* the 64-bit Threefry counter is ``(min(i, j), max(i, j))``.

So the number does not depend on where the pair sits in the neighbor list, on whether
the list was rebuilt or re-allocated, or on a restart: a run replays bit for bit.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.random import threefry_2x32

__all__ = ["pair_bits", "pair_normal", "pair_uniform", "NOISE_STREAM"]

# Second word of the key hashed with (step); distinguishes the DPD pair-noise stream from
# any other stream a later module derives from the same seed. Arbitrary, fixed forever
# (changing it changes every trajectory). ASCII "DPDn".
NOISE_STREAM = np.uint32(0x4450446E)


def _step_key(seed: jax.Array, step: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A Threefry key for one time step: ``threefry((seed, NOISE_STREAM), (step, 0))``."""
    key = (jnp.asarray(seed).astype(jnp.uint32), jnp.asarray(NOISE_STREAM))
    words = threefry_2x32(key, jnp.stack([jnp.asarray(step).astype(jnp.uint32),
                                          jnp.zeros((), jnp.uint32)]))
    return words[0], words[1]


def pair_bits(seed, step, i, j) -> tuple[jax.Array, jax.Array]:
    """Two independent uint32 words per pair, symmetric in ``(i, j)``.

    Args:
      seed: ``[]`` integer run seed.
      step: ``[]`` integer time-step counter.
      i, j: ``[P]`` integer bead indices (any order; only ``{i, j}`` matters).

    Returns:
      Two ``[P]`` uint32 arrays.
    """
    lo = jnp.minimum(i, j).astype(jnp.uint32)
    hi = jnp.maximum(i, j).astype(jnp.uint32)
    n = lo.shape[0]
    # threefry_2x32 pairs count[k] with count[k + n]: the counter of pair k is (lo, hi).
    out = threefry_2x32(_step_key(seed, step), jnp.concatenate([lo, hi]))
    return out[:n], out[n:]


def _unit_interval(bits: jax.Array, dtype) -> jax.Array:
    """``[0, 1)`` floats from uint32 words, using as many bits as ``dtype`` holds exactly."""
    n_bits = min(32, jnp.finfo(dtype).nmant + 1)
    return (bits >> (32 - n_bits)).astype(dtype) * (2.0 ** -n_bits)


def pair_normal(seed, step, i, j, dtype) -> jax.Array:
    """``[P]`` standard normal ``xi_ij = xi_ji`` (Box-Muller on the two words of a pair).

    The radius uses ``1 - u`` with ``u`` in ``[0, 1)``, so the logarithm never sees 0; with
    24 (float32) or 32 (float64) random bits the largest ``|xi|`` is 5.8 or 6.7.
    """
    w0, w1 = pair_bits(seed, step, i, j)
    radius = jnp.sqrt(-2.0 * jnp.log(1.0 - _unit_interval(w0, dtype)))
    return radius * jnp.cos((2.0 * jnp.pi) * _unit_interval(w1, dtype))


def pair_uniform(seed, step, i, j, dtype) -> jax.Array:
    """``[P]`` uniform ``xi_ij = xi_ji`` on ``[-sqrt(3), sqrt(3))``: zero mean, unit variance.

    Groot & Warren (1997) note that DPD needs only the first two moments of ``xi``; the
    uniform draw avoids the log and cos of `pair_normal`.
    """
    w0, _ = pair_bits(seed, step, i, j)
    return math.sqrt(3.0) * (2.0 * _unit_interval(w0, dtype) - 1.0)
