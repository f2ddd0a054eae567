"""Equations of motion from the energies: compile time and steady state, per system.

    .venv/bin/python benchmarks/lagrangian_paths.py [--states 1000] [--reps 5]

For each system (the hand-written pendulum and 2R arm, the double pendulum and the
UR5 from their URDFs without the recursive shortcuts, i.e. the engine on the link
twists' energies) and each derivation (entry by entry, vector), ``jax.jit(jax.vmap(f))``
of ``rbx.mass_matrix``, ``rbx.inverse_dynamics`` and ``rbx.forward_dynamics`` over
random states: compile seconds (``lower(...).compile()``) and steady microseconds per
state (median of ``--reps``). The derivation is forced through
``rbx.core._dynamics._ENTRYWISE_MAX_EQUATIONS`` (JAX's caches cleared between);
"(default)" marks the one a user gets. float64, XLA's default flags, this machine.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import rbx  # noqa: E402
import rbx.robots as rr  # noqa: E402
from rbx.core import _dynamics  # noqa: E402
from rbx.systems import pendulum, planar_2r  # noqa: E402

DATA = pathlib.Path(__file__).resolve().parents[1] / "data" / "robots"


def systems():
    yield "pendulum", pendulum.system, pendulum.Params()
    yield "planar_2r", planar_2r.system, planar_2r.Params()
    for name, path in (
        ("double_pendulum", "double_pendulum/double_pendulum_simple.urdf"),
        ("ur5", "ur5/ur5_robot.urdf"),
    ):
        robot = rr.load_urdf(DATA / path)
        yield name, robot.system.without_shortcuts(), robot.params


def measure(system, params, fn, X, reps):
    f = jax.jit(jax.vmap(lambda q, qd, a: fn(system, params, q, qd, a)))
    t = time.perf_counter()
    c = f.lower(*X).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(c(*X))
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(c(*X))
        times.append(time.perf_counter() - t)
    return compile_s, float(np.median(times)) / X[0].shape[0] * 1e6


FUNCTIONS = {
    "M": lambda s, p, q, qd, a: rbx.mass_matrix(s, p, q),
    "ID": lambda s, p, q, qd, a: rbx.inverse_dynamics(s, p, q, qd, a),
    "FD": lambda s, p, q, qd, a: rbx.forward_dynamics(s, p, q, qd, a),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    print(
        f"{time.strftime('%Y-%m-%d')}, jax {jax.__version__}, {platform.machine()}, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, float64, {args.states} states"
    )
    default = _dynamics._ENTRYWISE_MAX_EQUATIONS
    cols = ("M", "ID", "FD")
    print("| system | n | path | " + " | ".join(f"{c} compile / per state" for c in cols) + " |")
    print("|---|---|---|---|---|---|")
    for name, system, params in systems():
        rng = np.random.default_rng(0)
        X = [jnp.asarray(rng.standard_normal((args.states, system.n_q))) for _ in range(3)]
        chosen = _dynamics._entrywise(system, params, X[0][0])
        for entrywise in (True, False):
            _dynamics._ENTRYWISE_MAX_EQUATIONS = 10**9 if entrywise else -1
            jax.clear_caches()
            cells = []
            for fn in FUNCTIONS.values():
                c, s = measure(system, params, fn, X, args.reps)
                cells.append(f"{c:.2f} s / {s:.3f} µs")
            path = ("entry by entry" if entrywise else "vector") + (
                " (default)" if entrywise == chosen else ""
            )
            print(f"| {name} | {system.n_q} | {path} | " + " | ".join(cells) + " |")
        _dynamics._ENTRYWISE_MAX_EQUATIONS = default
        jax.clear_caches()


if __name__ == "__main__":
    main()
