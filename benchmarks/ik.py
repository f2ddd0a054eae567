"""IK benchmarks, like with like: position IK (RRP leg) and pose IK (UR5), rbx vs peers.

    .venv/bin/python benchmarks/ik.py [--targets 20000] [--pose-targets 2000]
                                      [--peer-sample 200] [--reps 3] [--only position|pose]

One run, float64, this machine. Each table compares solvers of the same problem on the
same targets from the same initial guesses, with the same tolerance:

1. Position IK of the RRP leg (3-D targets fk(q), q uniform in the default limits,
   start: the middle of the limits, tolerance 1e-10 m, joint limits enforced):
   rbx ``ik_dls_batch`` (restarts 0 and 4), rbx ``ik_analytic`` (closed form), and
   SciPy ``least_squares`` (trust-region reflective with bounds, analytic Jacobian),
   which has no batched API: a per-target Python loop is the path a user takes.
2. Pose IK of the UR5 (4×4 targets T(q*), q* uniform in [−π, π]⁶, start q* + N(0, 0.3²),
   no limits, tolerance 1e-10 on the twist error): rbx ``ik_dls_batch`` (restarts 0)
   and modern_robotics ``IKinSpace`` (Newton–Raphson, eomg = ev = 1e-10, 20 iterations,
   per-target Python loop, its only API).

rbx figures: first call (trace + compile) and steady state (median of --reps) separately;
peer figures are per-target loops over a sample, extrapolated. Success is judged the same
way for every solver: the final error, recomputed here, ≤ 1e-10 (position, m) or
‖log(T(q)⁻¹T*)‖ ≤ 1e-9 (pose), and the joint limits hold.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import modern_robotics as mr  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

import rbx  # noqa: E402
from rbx.systems import rrp_leg  # noqa: E402

K = rbx.kinematics
W1, W2, L1, L2, H1, H2 = 0.109, 0.082, 0.425, 0.392, 0.089, 0.095
UR5_S = np.array(
    [
        [0, 0, 1, 0, 0, 0],
        [0, 1, 0, -H1, 0, 0],
        [0, 1, 0, -H1, 0, L1],
        [0, 1, 0, -H1, 0, L1 + L2],
        [0, 0, -1, -W1, L1 + L2, 0],
        [0, 1, 0, H2 - H1, 0, L1 + L2],
    ],
    dtype=float,
)
UR5_M = np.array([[-1, 0, 0, L1 + L2], [0, 0, 1, W1 + W2], [0, 1, 0, H1 - H2], [0, 0, 0, 1.0]])


def timed(f, *args, reps):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t0)
    return out, first, statistics.median(times)


def row(name, n, first, steady, success, max_err):
    per = steady / n
    f = "–" if first is None else f"{first:.2f}"
    return (
        f"| {name} | {f} | {steady:.3f} | {per * 1e6:.2f} | {1 / per:,.0f} | "
        f"{success:.2%} | {max_err:.1e} |"
    )


HEADER = (
    "| solver | first call [s] | steady state [s] | per target [µs] | targets/s | success "
    "| max error |\n|---|---:|---:|---:|---:|---:|---:|"
)


def position_table(args):
    lo, hi = np.asarray(rrp_leg.DEFAULT_LOWER), np.asarray(rrp_leg.DEFAULT_UPPER)
    q0 = 0.5 * (lo + hi)
    n = args.targets
    P = np.asarray(jax.vmap(rrp_leg.fk)(rrp_leg.sample_joints(jax.random.PRNGKey(0), n)))
    fk = jax.jit(jax.vmap(rrp_leg.fk))

    def judge(q, P_):
        err = np.linalg.norm(np.asarray(fk(q)) - P_, axis=1)
        inside = np.all((q >= lo - 1e-12) & (q <= hi + 1e-12), axis=1)
        return float(np.mean((err <= 1e-10) & inside)), float(err.max())

    lines = []
    for restarts in (0, 4):
        ik = jax.jit(
            lambda P_, r=restarts: K.ik_dls_batch(
                rrp_leg.screws,
                rrp_leg.M_home,
                P_,
                q0,
                lower=lo,
                upper=hi,
                tol=1e-10,
                restarts=r,
                batch_size=32,
            )
        )
        res, first, steady = timed(ik, P, reps=args.reps)
        ok, e = judge(np.asarray(res.q), P)
        lines.append(row(f"rbx `ik_dls_batch` (LM, restarts {restarts})", n, first, steady, ok, e))

    def analytic(P_):
        sols, valid = jax.vmap(lambda p: rrp_leg.ik_analytic(p, lower=lo, upper=hi))(P_)
        return sols[jnp.arange(P_.shape[0]), jnp.argmax(valid, axis=1)]

    qa, first, steady = timed(jax.jit(analytic), P, reps=args.reps)
    ok, e = judge(np.asarray(qa), P)
    lines.append(row("rbx `ik_analytic` (closed form, 4 branches)", n, first, steady, ok, e))

    m = min(args.peer_sample, n)
    f1 = jax.jit(rrp_leg.fk)
    jac = jax.jit(rrp_leg.jacobian)
    f1(q0), jac(q0)  # compile outside the timed loop (numpy callbacks would be slower)
    qs = []
    t0 = time.perf_counter()
    for p in P[:m]:
        sol = least_squares(
            lambda q, p=p: np.asarray(f1(q)) - p,
            q0,
            jac=lambda q: np.asarray(jac(q)),
            bounds=(lo, hi),
            method="trf",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        qs.append(sol.x)
    t = (time.perf_counter() - t0) / m * n
    ok, e = judge(np.asarray(qs), P[:m])
    lines.append(row(f"SciPy `least_squares` (trf + bounds, loop; {m} of {n})", n, None, t, ok, e))
    return n, lines


def pose_table(args):
    rng = np.random.default_rng(1)
    n = args.pose_targets
    Qt = rng.uniform(-np.pi, np.pi, (n, 6))
    Q0 = Qt + rng.normal(scale=0.3, size=Qt.shape)
    T = np.asarray(jax.vmap(lambda q: K.fk_space(UR5_S, UR5_M, q))(Qt))
    twist_err = jax.jit(
        jax.vmap(
            lambda q, t: jnp.linalg.norm(
                K.log_se3(K.inverse_transform(K.fk_space(UR5_S, UR5_M, q)) @ t)
            )
        )
    )

    def judge(q, T_):
        err = np.asarray(twist_err(q, T_))
        return float(np.mean(err <= 1e-9)), float(err.max())

    ik = jax.jit(
        lambda T_, Q_: K.ik_dls_batch(
            UR5_S, UR5_M, T_, Q_, tol=1e-10, max_iters=50, restarts=0, batch_size=32
        )
    )
    res, first, steady = timed(ik, T, Q0, reps=args.reps)
    ok, e = judge(np.asarray(res.q), T)
    lines = [row("rbx `ik_dls_batch` (pose, LM, batch 32, restarts 0)", n, first, steady, ok, e)]
    m = min(args.peer_sample, n)
    qs = []
    t0 = time.perf_counter()
    for i in range(m):
        q, _ = mr.IKinSpace(UR5_S.T, UR5_M, T[i], Q0[i], 1e-10, 1e-10)
        qs.append(q)
    t = (time.perf_counter() - t0) / m * n
    ok, e = judge(np.asarray(qs), T[:m])
    lines.append(row(f"modern_robotics `IKinSpace` (loop; {m} of {n})", n, None, t, ok, e))
    return n, lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=20_000)
    ap.add_argument("--pose-targets", type=int, default=2_000)
    ap.add_argument("--peer-sample", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--only", choices=("position", "pose"), default=None)
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, jax {jax.__version__}, "
        f"scipy {scipy.__version__}, float64, load average {os.getloadavg()}"
    )
    if args.only != "pose":
        position(args)
    if args.only != "position":
        pose(args)
    print(f"\nload average after: {os.getloadavg()}")


def position(args):
    n, lines = position_table(args)
    print(f"\nPosition IK, RRP leg, {n} reachable targets (max error: ‖fk(q) − p*‖ [m])\n")
    print(HEADER)
    print("\n".join(lines))


def pose(args):
    n, lines = pose_table(args)
    print(f"\nPose IK, UR5, {n} targets (max error: ‖log(T(q)⁻¹T*)‖)\n")
    print(HEADER)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
