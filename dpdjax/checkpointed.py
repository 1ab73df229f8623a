"""Gradient strategy of long runs: a scan over checkpointed chunks (rematerialisation).

Reverse mode through ``lax.scan`` stores every carry; with each chunk of steps wrapped
in ``jax.checkpoint`` it stores only the chunk boundaries and recomputes one chunk at a
time on the backward pass, so memory grows as ``n_chunks + chunk_length`` carries
instead of their product. `dpdjax.simulate.rollout` runs the simulator's compiled chunks
this way (with their reports), `dpdjax.fit.checkpointed_rollout` any step function.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

__all__ = ["checkpointed_scan"]


def checkpointed_scan(chunk_fn: Callable, carry, n_chunks: int, checkpoint: bool = True):
    """``n_chunks`` applications of ``chunk_fn(carry) -> (carry, out)`` under
    ``lax.scan``, each ``jax.checkpoint``-ed when ``checkpoint``.

    Returns:
      ``(final carry, outs stacked along a leading axis of n_chunks)``.
    """
    if checkpoint:
        chunk_fn = jax.checkpoint(chunk_fn)

    def body(c, _):
        return chunk_fn(c)

    return jax.lax.scan(body, carry, None, length=n_chunks)
