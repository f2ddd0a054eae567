"""First call and steady state of the robot torque regressor and of a gradient through it.

    .venv/bin/python benchmarks/regressor.py [--robot data/robots/ur5/ur5_robot.urdf]
        [--states 2000]

``rbx.robots.stacked_regressor`` (jitted, vmapped over the states) at ``--states`` random
states, and ``jax.grad`` of Σ Y² over a tenth of them (jitted), as an excitation design
differentiates it; each: the first call (trace + compile + run) and the mean of three
further calls. Y θ + τ_s is checked against ``motor_torque`` at the first state. float64,
XLA's default flags, all host cores.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import rbx.robots as rr  # noqa: E402


def _timed(f, *args):
    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(3):
        jax.block_until_ready(f(*args))
    return first, (time.perf_counter() - t0) / 3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="data/robots/ur5/ur5_robot.urdf")
    ap.add_argument("--states", type=int, default=2000)
    args = ap.parse_args(argv)
    rob = rr.load_urdf(args.robot)
    rng = np.random.default_rng(0)
    q, qd, qdd = (rng.normal(size=(args.states, rob.n_q)) for _ in range(3))
    first, steady = _timed(lambda *a: rr.stacked_regressor(rob, rob.params, *a), q, qd, qdd)
    print(
        f"{rob.name}: stacked_regressor, {args.states} states: first call {first:.2f} s, "
        f"steady {steady * 1e3:.1f} ms"
    )
    W = rr.stacked_regressor(rob, rob.params, q[:1], qd[:1], qdd[:1])
    tau = rr.motor_torque(rob, rob.params, q[0], qd[0], qdd[0])
    err = float(jnp.max(jnp.abs(W @ rr.parameter_vector(rob, rob.params) - tau)))
    print(f"  |Y θ + τ_s − motor_torque| = {err:.1e} N·m")

    def loss(x):
        Y = jax.vmap(lambda a: rr.torque_regressor(rob, rob.params, a, a, a))(x)
        return jnp.sum(Y**2)

    x = jnp.asarray(q[: max(1, args.states // 10)])
    first, steady = _timed(jax.jit(jax.grad(loss)), x)
    print(
        f"  grad of Σ Y² over {x.shape[0]} states: first call {first:.2f} s, "
        f"steady {steady * 1e3:.1f} ms"
    )


if __name__ == "__main__":
    main()
