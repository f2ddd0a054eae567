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
