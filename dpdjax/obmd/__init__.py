"""Open boundaries along x (OBMD; SI S4.5, Table S2): `dpdjax.obmd.core` holds the
boundary (slots, deletion, mass control, USHER insertion, buffer loads, the step) and
its module docstring the algorithm; `dpdjax.obmd.sampling` the open run's samples and
host observables."""

from .core import *  # noqa: F401,F403
from .core import __all__ as _core_all
from .sampling import observables, sample

__all__ = list(_core_all) + ["sample", "observables"]
