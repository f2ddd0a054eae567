"""Floating-base forward dynamics: rbx against Pinocchio's free-flyer ``aba``.

    .venv/bin/python benchmarks/floating_base.py [--states 51200] [--reps 5] [--no-cpp]
        [--max-unrolled 12] [--ilqr-batch 64] [--no-first-calls]

One run, float64. Robots: Solo-12 (data/robots, 12 joints on a free base) and a
30-link random chain on a free base (the unseen-robot chain of the tests, its base link
given a mass). For each:

- first call: a fresh ``rbx.forward_dynamics(robot.system, ...)`` on concrete arrays
  (trace + compile + run, what a notebook cell waits for), then the same call with new
  values (the cached executable);
- rbx default: ``rbx.forward_dynamics`` on ``robot.system`` (the route of
  ``method="auto"``), jit + vmap over chunks of states, split over the host devices
  (one per core), as benchmarks/robots.py; up to ``--max-unrolled`` joints also both
  explicit routes of ``rr.recursive_forward_dynamics``: ``"unrolled"`` (CRBA + Newton–Euler
  written out as scalars, an unrolled LDLᵀ solve) and ``"looped"`` (the articulated-body
  algorithm as ``lax.scan`` loops, with a 6-DoF root);
- Pinocchio ``aba`` on ``buildModelFromXML(text, JointModelFreeFlyer())``: a Python loop
  (timed on a sample) and the one-core C++ loop of benchmarks/pinocchio_loop.cpp (needs
  g++ and Eigen headers; skipped otherwise).

First, the first and repeated eager call of each floating-base function (configuration
group, random configurations, whole-body quantities) on Solo-12. Then, for each robot, it
prints states/s and the ratio rbx / Pinocchio, like with like (the same model,
the same random states, unit quaternions). Then iLQR on the group (rbx alone): a free
box turned by body torques, first and repeated call, and a batch of goals in one vmap.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import robots as fixed  # noqa: E402  (sets XLA_FLAGS before JAX starts)

jax.config.update("jax_enable_x64", True)

import rbx  # noqa: E402
import rbx.robots as rr  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "robots"))
from _robot_models import link, random_chain  # noqa: E402


def texts():
    chain = random_chain(30, seed=30).replace('<link name="base"/>', link("base", 2.0), 1)
    return {
        "Solo-12 (6 + 12)": (ROOT / "data/robots/solo12/solo12.urdf").read_text(),
        "30-link chain (6 + 30)": chain,
    }


def states(robot, n, seed=0):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    q = np.asarray(jax.jit(jax.vmap(lambda k: rr.random_configuration(robot, k)))(keys))
    rng = np.random.default_rng(seed)
    v, tau = (rng.uniform(-1, 1, (n, robot.n_v)) for _ in range(2))
    return q, v, tau


def bench(label, text, args, n_dev):
    import pinocchio as pin

    t0 = time.perf_counter()
    robot = rr.load_urdf(text, floating_base=True)
    t_load = time.perf_counter() - t0
    z = jnp.zeros_like(robot.params.damping)
    P = robot.params.replace(damping=z, friction=z)
    q, v, tau = states(robot, args.states)
    t0 = time.perf_counter()
    jax.block_until_ready(rbx.forward_dynamics(robot.system, P, q[0], v[0], tau[0]))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(1, 21):
        jax.block_until_ready(rbx.forward_dynamics(robot.system, P, q[k], v[k], tau[k]))
    t_eager = (time.perf_counter() - t0) / 20
    print(f"\n{label}: n_q = {robot.n_q}, n_v = {robot.n_v}, {args.states} states", flush=True)
    print(
        f"  load_urdf {t_load * 1e3:.1f} ms; first eager FD call {t_first:.2f} s; "
        f"repeated eager call {t_eager * 1e3:.2f} ms",
        flush=True,
    )

    routes = {"rbx default (robot.system), all cores": None}
    if robot.n_joints <= args.max_unrolled:
        routes.update({"rbx unrolled, all cores": "unrolled", "rbx looped, all cores": "looped"})
    runs = {}
    for name, method in routes.items():
        if method is None:
            fn = lambda q, v, t: rbx.forward_dynamics(robot.system, P, q, v, t)
        else:
            fn = functools.partial(rr.recursive_forward_dynamics, robot, P, method=method)
        f, shard = fixed.batched(fn, n_dev, args.chunk)
        xs = [jax.device_put(jnp.asarray(x), shard) for x in (q, v, tau)]
        compiled, t_trace, t_comp = fixed.time_first_call(f, *xs)
        print(f"  first batched call, {name}: trace {t_trace:.2f} s + compile {t_comp:.2f} s")
        runs[name] = compiled
    compiled = runs["rbx default (robot.system), all cores"]
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    data = model.createData()
    got = np.asarray(compiled(*xs))[:8]
    ref = np.stack([pin.aba(model, data, q[k], v[k], tau[k]) for k in range(8)])
    err = np.abs(got - ref).max() / np.abs(ref).max()
    assert err < 1e-10, f"rbx and Pinocchio differ by {err:.2e} (relative)"
    sample = args.states // 10

    def aba_loop():
        for k in range(sample):
            pin.aba(model, data, q[k], v[k], tau[k])

    contenders = {
        k: functools.partial(lambda c: jax.block_until_ready(c(*xs)), c) for k, c in runs.items()
    }
    contenders["Pinocchio aba, Python loop"] = aba_loop
    per_state = {"Pinocchio aba, Python loop": sample}
    cpp = None
    if args.cpp:
        exe, why = fixed.build_cpp_loop()
        if exe is None:
            print(f"  skipped: Pinocchio C++ loop ({why})")
        else:
            run, cpp = fixed.cpp_contender(exe, model, args.states)
            contenders["C++ loop"] = run
    t = fixed.median_rounds(contenders, args.reps)
    rate = {k: per_state.get(k, args.states) / t[k] for k in t if k != "C++ loop"}
    if cpp is not None:
        rate["Pinocchio aba, C++ loop (1 core)"] = args.states / cpp["aba"]
    ref = rate["rbx default (robot.system), all cores"]
    for k, r in rate.items():
        print(f"  FD: {k:40s} {r:10.3g} states/s   rbx / this = {ref / r:6.2f}")


def bench_first_calls():
    """First and repeated eager call of each floating-base function on Solo-12, in this
    process before any other rbx work (the first call includes trace + compile)."""
    import rbx.kinematics as kin

    robot = rr.load_urdf((ROOT / "data/robots/solo12/solo12.urdf").read_text(), floating_base=True)
    P, sys_ = robot.params, robot.system
    rng = np.random.default_rng(3)
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    pool = np.asarray(jax.vmap(lambda k: rr.random_configuration(robot, k))(keys))
    draws = itertools.count()
    q = lambda: pool[next(draws) % len(pool)]  # noqa: E731  (new values each call)
    v = lambda: rng.uniform(-1, 1, robot.n_v)  # noqa: E731
    cases = {
        "rr.random_configuration": lambda: rr.random_configuration(robot, keys[next(draws) % 64]),
        "rbx.integrate": lambda: rbx.integrate(sys_, q(), v(), 0.01),
        "rbx.difference": lambda: rbx.difference(sys_, q(), q()),
        "rbx.neutral_configuration": lambda: rbx.neutral_configuration(sys_),
        "kinematics.free_flyer_integrate": lambda: kin.free_flyer_integrate(q()[:7], v()[:6]),
        "kinematics.free_flyer_difference": lambda: kin.free_flyer_difference(q()[:7], q()[:7]),
        "rr.total_mass": lambda: rr.total_mass(robot, P),
        "rr.center_of_mass": lambda: rr.center_of_mass(robot, P, q()),
        "rr.center_of_mass_jacobian": lambda: rr.center_of_mass_jacobian(robot, P, q()),
        "rr.centroidal_momentum_matrix": lambda: rr.centroidal_momentum_matrix(robot, P, q()),
        "rr.centroidal_momentum": lambda: rr.centroidal_momentum(robot, P, q(), v()),
    }
    print("\nFirst calls on Solo-12 (floating), eager, one process: first / median of 10 repeats")
    for name, call in cases.items():
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        first = time.perf_counter() - t0
        reps = []
        for _ in range(10):
            t0 = time.perf_counter()
            jax.block_until_ready(call())
            reps.append(time.perf_counter() - t0)
        print(f"  {name:36s} {first:7.3f} s / {np.median(reps) * 1e3:7.3f} ms")


BOX = """<robot name="box"><link name="box"><inertial><mass value="2.0"/>
<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial></link></robot>"""


def bench_ilqr(batch):
    """iLQR on the group (rbx only): the free box turned 1.5 rad by body torques, N = 20
    steps of 0.1 s (docs/trajectory_optimisation.md): first call (trace + compile + solve),
    a repeated call with a new goal, and ``batch`` goals in one vmap."""
    from rbx.control import effort_cost, ilqr, rk4_dynamics, state_space
    from rbx.control import terminal_quadratic_cost as terminal

    robot = rr.load_urdf(BOX, floating_base=True)
    P = robot.params.replace(gravity=jnp.zeros(3))
    F = rk4_dynamics(robot.system, P, dt=0.1, actuation=jnp.zeros((6, 3)).at[3:].set(jnp.eye(3)))
    S = state_space(robot.system)
    x0 = jnp.concatenate([rbx.neutral_configuration(robot.system), jnp.zeros(6)])
    Q = jnp.r_[jnp.ones(3), 100.0 * jnp.ones(3), jnp.ones(3), 10.0 * jnp.ones(3)]
    run = effort_cost(R=0.01 * jnp.ones(3))

    def goal(angle, axis):
        axis = axis / jnp.linalg.norm(axis)
        half = 0.5 * angle
        return jnp.concatenate(
            [jnp.zeros(3), jnp.sin(half) * axis, jnp.cos(half)[None], jnp.zeros(6)]
        )

    def solve(g):
        return ilqr(F, run, terminal(Q=Q, x_ref=g, state_space=S), x0, jnp.zeros((20, 3)))

    times, sols = [], []
    for angle in (1.5, 1.2):
        t0 = time.perf_counter()
        sols.append(jax.block_until_ready(solve(goal(angle, jnp.array([0.0, 0.6, 0.8])))))
        times.append(time.perf_counter() - t0)
    rng = np.random.default_rng(0)
    goals = jax.vmap(goal)(
        jnp.asarray(rng.uniform(0.5, 2.5, batch)), jnp.asarray(rng.normal(size=(batch, 3)))
    )
    batched = jax.jit(jax.vmap(solve))
    t0 = time.perf_counter()
    out = jax.block_until_ready(batched(goals))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(batched(goals))
    t_run = time.perf_counter() - t0
    print("\niLQR on the group: free box, 1.5 rad turn, N = 20 (12-dimensional tangent state)")
    print(
        f"  first call {times[0]:.2f} s ({int(sols[0].iterations)} iterations, converged "
        f"{bool(sols[0].converged)}); repeated call, new goal {times[1] * 1e3:.1f} ms"
    )
    print(
        f"  {batch} goals in one vmap: first call {t_first:.2f} s, then {t_run:.3f} s "
        f"({batch / t_run:.3g} problems/s; converged {int(out.converged.sum())}/{batch})"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=51200)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--chunk", type=int, default=fixed.CHUNK)
    ap.add_argument("--no-cpp", dest="cpp", action="store_false")
    ap.add_argument(
        "--max-unrolled",
        type=int,
        default=12,
        help="also time both explicit paths up to this many joints",
    )
    ap.add_argument(
        "--ilqr-batch", type=int, default=64, help="goals of the batched iLQR (0: skip)"
    )
    ap.add_argument(
        "--no-first-calls",
        dest="first_calls",
        action="store_false",
        help="skip the first and repeated eager calls of every floating-base function",
    )
    args = ap.parse_args(argv)
    n_dev = len(jax.devices())
    print(f"jax {jax.__version__}, {n_dev} devices, load {os.getloadavg()}")
    if args.first_calls:
        bench_first_calls()
    for label, text in texts().items():
        bench(label, text, args, n_dev)
    if args.ilqr_batch:
        bench_ilqr(args.ilqr_batch)


if __name__ == "__main__":
    main()
