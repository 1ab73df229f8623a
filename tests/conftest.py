"""Test-wide settings.

Gradient and cross-check tests compare numbers at the 1e-9 level, which needs float64:
x64 is enabled for the whole suite. Tests of the float32 path pass float32 arrays
explicitly (the library never casts dtypes itself).
"""

import jax

jax.config.update("jax_enable_x64", True)
