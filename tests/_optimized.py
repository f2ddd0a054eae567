"""XLA's default code generation for the suite's few run-time-bound programs.

The suite compiles with XLA:CPU's quick code generation (``tests/conftest.py``): most
tests are bound by compile time. A few run one program for tens of seconds (a solver's
thousands of iterations), where the quick code runs 2.5–4× slower than XLA's default code
(docs/results.md, "The test suite"); those compile with XLA's defaults, passed as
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
