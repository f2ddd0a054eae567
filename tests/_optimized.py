"""XLA's default code generation for the suite's run-time-bound programs.

The suite compiles with XLA:CPU's quick code generation (``tests/conftest.py``'s two
flags): most tests are bound by compile time. A test that runs one program for tens of
seconds compiles it with these options, which set the same two flags back to XLA's
defaults (``compiler_options`` of that one compile): the UR5 iLQR design's 366
iterations (68 s of quick code against 26 s of XLA's default code, docs/results.md,
"The test suite") and the pendulum swing-up by collocation (27 s against 8 s).
"""

DEFAULT_CODE_GENERATION = {
    "xla_backend_optimization_level": 2,
    "xla_cpu_use_fusion_emitters": True,
}
