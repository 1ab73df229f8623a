"""Pair-symmetric random numbers for the DPD random force (SI S4.1, Eq. 3).

The random force on bead i from bead j is ``sigma w_R xi_ij e_ij / sqrt(dt)`` and on j
from i it is the opposite, so ``xi_ij`` must equal ``xi_ji``. Each ``xi`` is a pure
function of ``(seed, step, min(i, j), max(i, j))``, so the number does not depend on
where the pair sits in the neighbor list, on whether the list was rebuilt or
re-allocated, or on a restart: a run replays bit for bit. Two counter-based generators:

* ``"hash"`` (default): MurmurHash3's 32-bit mixing (Appleby; the x86_32 variant) of the
  two-word message ``(min(i, j), max(i, j))`` under a per-step key. The per-step keys are
  two Threefry words of ``(seed, step)``, computed once per step; a pair costs two
  hashes of two blocks each (~20 integer operations per word), about nothing beside
  the force. MurmurHash3 passes SMHasher's avalanche and bias tests; its use here is
  checked by `tests/test_noise.py` (moments, step-to-step, neighbouring-pair and
  swapped-index correlations, and the fluid's k_BT and pressure).
* ``"threefry"``: the Threefry-2x32 block cipher (Salmon et al., SC'11; the generator
  behind ``jax.random``) with the key a hash of ``(seed, step)`` and the 64-bit counter
  ``(min(i, j), max(i, j))``: 20 rounds per pair, ~20 % of a DPD force evaluation on
  the CPU (issue 12), kept as the reference.

The noise *kind* passed around the engine names the generator and the distribution:
``"gaussian"``, ``"uniform"`` (hash) and ``"threefry-gaussian"``, ``"threefry-uniform"``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.random import threefry_2x32

__all__ = ["NOISE_KINDS", "pair_bits", "pair_normal", "pair_uniform", "pair_noise",
           "NOISE_STREAM"]

# Second word of the key hashed with (step); distinguishes the DPD pair-noise stream from
# any other stream a later module derives from the same seed. Arbitrary, fixed forever
# (changing it changes every trajectory). ASCII "DPDn".
NOISE_STREAM = np.uint32(0x4450446E)


def _step_key(seed: jax.Array, step: jax.Array, substep=0) -> tuple[jax.Array, jax.Array]:
    """A Threefry key for one time step: ``threefry((seed, NOISE_STREAM), (step,
    substep))``; ``substep`` 0 is the step's own force, 0 .. n - 1 the inner force
    evaluations of a multiple-time-step run (`dpdjax.simulate`)."""
    seed = jnp.asarray(seed).astype(jnp.uint32)
    step = jnp.asarray(step).astype(jnp.uint32)
    substep = jnp.asarray(substep).astype(jnp.uint32)
    # every word is made a function of both seed and step (times zero: the values are
    # unchanged), so that under vmap (replicas with their own seed or step) all four are
    # batched alike: jax 0.12's threefry batching fails on a batched seed beside a
    # constant word
    zero = seed * np.uint32(0) + step * np.uint32(0) + substep * np.uint32(0)
    key = (seed + zero, zero + NOISE_STREAM)
    words = threefry_2x32(key, jnp.stack([step + zero, substep + zero]))
    return words[0], words[1]


_C1 = np.uint32(0xCC9E2D51)
_C2 = np.uint32(0x1B873593)


def _rotl(x, r: int):
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def _murmur3(lo, hi, key):
    """MurmurHash3 x86_32 of the 8-byte message ``(lo, hi)`` with seed ``key``."""
    h = key
    for block in (lo, hi):
        k = _rotl(block * _C1, 15) * _C2
        h = _rotl(h ^ k, 13) * np.uint32(5) + np.uint32(0xE6546B64)
    h = h ^ np.uint32(8)                                  # message length in bytes
    h = (h ^ (h >> np.uint32(16))) * np.uint32(0x85EBCA6B)  # fmix32
    h = (h ^ (h >> np.uint32(13))) * np.uint32(0xC2B2AE35)
    return h ^ (h >> np.uint32(16))


def hash_pair_bits(seed, step, i, j, substep=0) -> tuple[jax.Array, jax.Array]:
    """Two uint32 words per pair, symmetric in ``(i, j)`` (MurmurHash3, per-step keys)."""
    lo = jnp.minimum(i, j).astype(jnp.uint32)
    hi = jnp.maximum(i, j).astype(jnp.uint32)
    k0, k1 = _step_key(seed, step, substep)
    return _murmur3(lo, hi, k0), _murmur3(lo, hi, k1)


def pair_bits(seed, step, i, j, substep=0) -> tuple[jax.Array, jax.Array]:
    """Two independent uint32 words per pair, symmetric in ``(i, j)`` (Threefry).

    Args:
      seed: ``[]`` integer run seed.
      step: ``[]`` integer time-step counter.
      i, j: ``[P]`` integer bead indices (any order; only ``{i, j}`` matters).
      substep: ``[]`` integer inner-step counter (`_step_key`).

    Returns:
      Two ``[P]`` uint32 arrays.
    """
    lo = jnp.minimum(i, j).astype(jnp.uint32)
    hi = jnp.maximum(i, j).astype(jnp.uint32)
    n = lo.shape[0]
    # threefry_2x32 pairs count[k] with count[k + n]: the counter of pair k is (lo, hi).
    out = threefry_2x32(_step_key(seed, step, substep), jnp.concatenate([lo, hi]))
    return out[:n], out[n:]


def _unit_interval(bits: jax.Array, dtype) -> jax.Array:
    """``[0, 1)`` floats from uint32 words, using as many bits as ``dtype`` holds exactly."""
    n_bits = min(32, jnp.finfo(dtype).nmant + 1)
    return (bits >> (32 - n_bits)).astype(dtype) * (2.0 ** -n_bits)


def pair_normal(seed, step, i, j, dtype, bits_fn=pair_bits, substep=0) -> jax.Array:
    """``[P]`` standard normal ``xi_ij = xi_ji`` (Box-Muller on the two words of a pair).

    The radius uses ``1 - u`` with ``u`` in ``[0, 1)``, so the logarithm never sees 0; with
    24 (float32) or 32 (float64) random bits the largest ``|xi|`` is 5.8 or 6.7.
    """
    w0, w1 = bits_fn(seed, step, i, j, substep)
    radius = jnp.sqrt(-2.0 * jnp.log(1.0 - _unit_interval(w0, dtype)))
    return radius * jnp.cos((2.0 * jnp.pi) * _unit_interval(w1, dtype))


def pair_uniform(seed, step, i, j, dtype, bits_fn=pair_bits, substep=0) -> jax.Array:
    """``[P]`` uniform ``xi_ij = xi_ji`` on ``[-sqrt(3), sqrt(3))``: zero mean, unit variance.

    Groot & Warren (1997) note that DPD needs only the first two moments of ``xi``; the
    uniform draw avoids the log and cos of `pair_normal`.
    """
    w0, _ = bits_fn(seed, step, i, j, substep)
    return math.sqrt(3.0) * (2.0 * _unit_interval(w0, dtype) - 1.0)


# noise kind -> (distribution, bit generator)
NOISE_KINDS = {
    "gaussian": (pair_normal, hash_pair_bits),
    "uniform": (pair_uniform, hash_pair_bits),
    "threefry-gaussian": (pair_normal, pair_bits),
    "threefry-uniform": (pair_uniform, pair_bits),
}


def pair_noise(kind: str, seed, step, i, j, dtype, substep=0) -> jax.Array:
    """``[P]`` pair-symmetric unit-variance ``xi_ij`` of noise ``kind`` (`NOISE_KINDS`);
    ``substep`` keys the inner force evaluations of a multiple-time-step step."""
    try:
        draw, bits_fn = NOISE_KINDS[kind]
    except KeyError:
        raise ValueError(f"noise: {kind!r}; allowed: {', '.join(NOISE_KINDS)}") from None
    return draw(seed, step, i, j, dtype, bits_fn, substep)
