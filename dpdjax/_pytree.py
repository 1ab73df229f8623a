"""One way to make a frozen dataclass a pytree (the run's parameters, states, loads)."""

from __future__ import annotations

import dataclasses

import jax


class Replace:
    """Mixin of the frozen dataclasses: ``x.replace(**changes)`` is
    ``dataclasses.replace(x, **changes)``, a copy with those fields changed."""

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


def dataclass_pytree(cls=None, meta=()):
    """Register the dataclass ``cls`` as a pytree: the fields named in ``meta`` static
    (they fix shapes or code paths: vertex groups, a schedule's kind), the rest leaves
    (differentiable, sweepable under ``vmap``). Returns ``cls``; as a decorator,
    ``@dataclass_pytree`` (or ``@dataclass_pytree(meta=(...))``) above the
    ``@dataclasses.dataclass`` line."""
    if cls is None:
        return lambda c: dataclass_pytree(c, meta)
    data = [f.name for f in dataclasses.fields(cls) if f.name not in meta]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))
