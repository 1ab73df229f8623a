"""Test-wide settings.

Gradient and cross-check tests compare numbers at the 1e-9 level, which needs float64:
x64 is enabled for the whole suite. Tests of the float32 path pass float32 arrays
explicitly (the library never casts dtypes itself).

XLA compilation cache for this test session only (a fresh temporary folder, removed at
the end; subprocesses such as the CLI tests and pytest-xdist's workers inherit it
through the environment, so the workers of one run share it): many
tests compile the same programs (the CLI tests run ``dpdjax run`` several times on one
config, and several modules build the same configs), and XLA's compile is a large part
of their time. Measured on 2 quiet cores: the two CLI/impulse restart tests of
test_io.py 78 s -> 56 s. A cached executable is the one XLA compiled for the same
program, so bit-for-bit comparisons are unaffected; jax.monitoring's backend-compile
event fires on a cache hit too (checked), so the test that counts compilations
(test_simulate.py) counts the same with the cache.
"""

import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

# pytest-xdist's workers inherit the folder of the process that started them (one cache
# for the whole run); that process removes it at the end
_OWNER = "DPDJAX_TESTS_XLA_CACHE" not in os.environ
if _OWNER:
    os.environ["DPDJAX_TESTS_XLA_CACHE"] = tempfile.mkdtemp(prefix="dpdjax-tests-xla-")
_XLA_CACHE = os.environ["DPDJAX_TESTS_XLA_CACHE"]
jax.config.update("jax_compilation_cache_dir", _XLA_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
os.environ["JAX_COMPILATION_CACHE_DIR"] = _XLA_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"


def pytest_sessionfinish(session, exitstatus):
    if _OWNER:
        shutil.rmtree(_XLA_CACHE, ignore_errors=True)
