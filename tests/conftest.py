"""Test-wide settings: float64, and one compilation cache for the whole run.

Tests run in float64; the library itself never touches ``jax.config`` at import.

Every test process of a run (the pytest-xdist workers, and the ``rbx`` commands
that tests start) shares one persistent compilation cache, so a program that two
test files compile (a robot loaded in both, the same rollout) is compiled once and
read back after. The cache is a fresh temporary folder per run, so the suite's
time is that of a fresh clone; set ``RBX_TEST_COMPILE_CACHE=DIR`` to keep one
between runs.

Test processes compile with XLA:CPU's loop emitters, LLVM optimisation level 0 and one
code-generation unit per module (``XLA_FLAGS``, set here before JAX's backend starts,
appended to any the caller set): the suite is bound by compile time, and these flags
cut its CPU time by about 45 % (docs/results.md, "The test suite"). They change how XLA
generates machine code, not what it computes: results move by rounding only, and the
tests' tolerances are meant to hold on any CPU and code generator.
``RBX_TEST_XLA_DEFAULTS=1`` runs the suite with XLA's default code generation instead
(it passed that way too).
"""

import gc
import os
import shutil
import tempfile

_TEST_XLA_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_backend_optimization_level=0",
    "--xla_cpu_parallel_codegen_split_count=1",
)
if os.environ.get("RBX_TEST_XLA_DEFAULTS", "") not in ("1", "true"):
    _flags = os.environ.get("XLA_FLAGS", "")
    _missing = [f for f in _TEST_XLA_FLAGS if f.split("=")[0] not in _flags]
    os.environ["XLA_FLAGS"] = " ".join([_flags, *_missing]).strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

_CACHE_VAR = "RBX_TEST_COMPILE_CACHE"
_OWNED_VAR = "RBX_TEST_COMPILE_CACHE_OWNED"


# Test files by their measured seconds (the suite under the flags above, 2-core box): the
# longest start first so that no long file is left running alone at the end (xdist's own
# order, by number of tests, put the 3-test, 4-minute trajectory file last). A stale or
# missing entry only changes the order.
_SECONDS = {
    "robots/test_vs_pinocchio.py": 156,
    "systems/test_structure.py": 109,
    "robots/test_floating_base.py": 88,
    "kinematics/test_singular_points.py": 88,
    "experiments/test_trajopt_robot.py": 70,
    "kinematics/test_ik.py": 69,
    "experiments/test_identify_experiment.py": 57,
    "control/test_ilqr.py": 49,
    "identification/test_output_error.py": 45,
    "robots/test_robot_identification.py": 41,
    "control/test_ilqr_manifold.py": 40,
    "experiments/test_control_experiments.py": 35,
    "control/test_control.py": 32,
    "control/test_collocation.py": 32,
    "test_docs.py": 30,
    "run/test_faults.py": 29,
    "robots/test_robot_ik.py": 40,
    "robots/test_robot_ik_targets.py": 40,
    "run/test_multiprocess.py": 24,
    "experiments/test_contact_experiments.py": 35,
    "contact/test_contact.py": 32,
}


def pytest_collection_modifyitems(config, items):
    def seconds(item):
        path = item.nodeid.split("::")[0].removeprefix("tests/")
        return -_SECONDS.get(path, 0)

    items.sort(key=seconds)  # stable: the rest keep their order


def pytest_collection_finish(session):
    # Tracing a robot's unrolled dynamics makes millions of short-lived objects: with the
    # default thresholds Python's cycle collector runs every 700 allocations and rescans the
    # whole heap every 100 runs. Everything imported by now is frozen out of those scans and
    # the collector runs 140× less often (tracing time measured about 25 % lower; memory
    # stays far below the box's).
    gc.collect()
    gc.freeze()
    gc.set_threshold(100_000, 20, 100)


def pytest_configure(config):
    # the controller chooses the folder; xdist workers inherit it through the environment
    if not os.environ.get(_CACHE_VAR):
        os.environ[_CACHE_VAR] = tempfile.mkdtemp(prefix="rbx-test-jax-cache-")
        os.environ[_OWNED_VAR] = os.environ[_CACHE_VAR]
    os.environ["RBX_COMPILE_CACHE"] = os.environ[_CACHE_VAR]  # `rbx` commands the tests start
    jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_VAR])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if not hasattr(config, "workerinput"):  # the controller: the browser tests' Chromium
        from _browser import start_install

        start_install()


def pytest_unconfigure(config):
    owned = os.environ.get(_OWNED_VAR)
    if owned and not hasattr(config, "workerinput"):  # the controller, not an xdist worker
        shutil.rmtree(owned, ignore_errors=True)
