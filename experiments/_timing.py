"""Wall times of a compiled call: the first (trace + compile + run) and the second."""

from __future__ import annotations

import time

import jax


def first_and_second_call(call):
    """Run ``call()`` twice, waiting for its arrays each time.

    Returns:
        (the second call's result, the first call's seconds (what a fresh process waits
        for: trace, compile and run), the second call's seconds (the steady-state cost)).
    """
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        out = jax.block_until_ready(call())
        times.append(time.perf_counter() - t0)
    return out, times[0], times[1]


def compile_then_run(fn, *args):
    """Compile ``jax.jit(fn)`` for ``args``, then run it once, waiting for its arrays.

    The same two figures as :func:`first_and_second_call` without running twice (for
    long rollouts): the first call's seconds are trace + compile + this run, the steady
    state's this run of the compiled program.

    Returns:
        (the result, the first call's seconds, the steady-state seconds).
    """
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    t2 = time.perf_counter()
    return out, t2 - t0, t2 - t1
