"""First calls and per-call time of the gradient-loop driver and least squares.

    .venv/bin/python benchmarks/descent.py

``rbx.core.descend`` (Adam, 500 steps, one ``scan``; L-BFGS to ‖∇‖∞ ≤ 1e-9, one
``while_loop``) on the 3-D Rosenbrock function and ``rbx.core.least_squares``
(Levenberg–Marquardt) on a 200-point exponential fit: the first and second eager call
(each traces and compiles: the loss is a Python callable, nothing is cached), then the
first call of ``jax.jit`` of the same minimisation and a further call with new values.
float64, XLA's default flags, run in a fresh process.
"""

from __future__ import annotations

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

from rbx.core import descend, least_squares  # noqa: E402


def rosenbrock(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


T = np.linspace(0.0, 2.0, 200)
Y = 1.5 * np.exp(-0.8 * T)


def exponential_residual(z):
    return z[0] * jnp.exp(-z[1] * T) - Y


ADAM, LBFGS = optax.adam(1e-2), optax.lbfgs()
CASES = {
    "descend, Adam 500 steps": (
        lambda x: descend(rosenbrock, x, ADAM, steps=500).x,
        jnp.array([-1.2, 1.0, 0.5]),
    ),
    "descend, L-BFGS to 1e-9": (
        lambda x: descend(rosenbrock, x, LBFGS, steps=500, tolerance=1e-9).x,
        jnp.array([-1.2, 1.0, 0.5]),
    ),
    "least_squares, Levenberg-Marquardt": (
        lambda z: least_squares(
            exponential_residual, z, method="gauss_newton", steps=100, learning_rate=0.0
        )[0],
        jnp.array([1.0, 0.1]),
    ),
}


def _seconds(f, x):
    t = time.perf_counter()
    jax.block_until_ready(f(x))
    return time.perf_counter() - t


def main():
    print(f"# descent: jax {jax.__version__}, float64, {jax.devices()[0].platform}")
    print("| case | eager 1st | eager 2nd | jit 1st | jit then |")
    print("|---|---|---|---|---|")
    for name, (f, x) in CASES.items():
        e1, e2 = _seconds(f, x), _seconds(f, x)
        j = jax.jit(f)
        j1 = _seconds(j, x)
        x2 = jax.block_until_ready(x + 0.01)
        j2 = min(_seconds(j, x2) for _ in range(5))
        print(f"| {name} | {e1:.2f} s | {e2:.2f} s | {j1:.2f} s | {1e3 * j2:.2f} ms |")


if __name__ == "__main__":
    main()
