"""One way to make a frozen dataclass a pytree (the run's parameters, states, loads)."""

from __future__ import annotations

import dataclasses

import jax


def dataclass_pytree(cls, meta=()):
    """Register the dataclass ``cls`` as a pytree: the fields named in ``meta`` static
    (they fix shapes or code paths: vertex groups, a schedule's kind), the rest leaves
    (differentiable, sweepable under ``vmap``). Returns ``cls``."""
    data = [f.name for f in dataclasses.fields(cls) if f.name not in meta]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))
