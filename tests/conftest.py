"""Test-wide settings: float64, and one compilation cache for the whole run.

Tests run in float64; the library itself never touches ``jax.config`` at import.

Every test process of a run (the pytest-xdist workers, and the ``rbx`` commands
that tests start) shares one persistent compilation cache, so a program that two
test files compile (a robot loaded in both, the same rollout) is compiled once and
read back after. The cache is a fresh temporary folder per run, so the suite's
time is that of a fresh clone; set ``RBX_TEST_COMPILE_CACHE=DIR`` to keep one
between runs.
"""

import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

_CACHE_VAR = "RBX_TEST_COMPILE_CACHE"
_OWNED_VAR = "RBX_TEST_COMPILE_CACHE_OWNED"


def pytest_configure(config):
    # the controller chooses the folder; xdist workers inherit it through the environment
    if not os.environ.get(_CACHE_VAR):
        os.environ[_CACHE_VAR] = tempfile.mkdtemp(prefix="rbx-test-jax-cache-")
        os.environ[_OWNED_VAR] = os.environ[_CACHE_VAR]
    os.environ["RBX_COMPILE_CACHE"] = os.environ[_CACHE_VAR]  # `rbx` commands the tests start
    jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_VAR])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_unconfigure(config):
    owned = os.environ.get(_OWNED_VAR)
    if owned and not hasattr(config, "workerinput"):  # the controller, not an xdist worker
        shutil.rmtree(owned, ignore_errors=True)
