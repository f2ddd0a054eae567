"""XLA's default code generation for the suite's few run-time-bound programs.

The suite compiles with XLA:CPU's quick code generation (``tests/conftest.py``): most
tests are bound by compile time. A test that runs one program for tens of seconds (the
UR5 iLQR design's 366 iterations: 68 s of quick code against 26 s of XLA's default code,
docs/results.md, "The test suite") compiles it with XLA's defaults instead, passed as
``compiler_options``. An outer ``jax.jit`` carries its options to every jitted function
inlined into it, so the library's own jitted solvers get them too.
"""

import jax

# XLA:CPU's defaults (the conftest's flags set the first to 0 and the second to false)
DEFAULT_CODE_GENERATION = {
    "xla_backend_optimization_level": 2,
    "xla_cpu_use_fusion_emitters": True,
}


def optimized_jit(f, **jit_options):
    """``jax.jit(f)`` compiled with XLA's default code generation."""
    return jax.jit(f, compiler_options=DEFAULT_CODE_GENERATION, **jit_options)
