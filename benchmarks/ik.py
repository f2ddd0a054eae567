"""Batched IK of the RRP leg: rbx Levenberg–Marquardt vs rbx analytic IK vs modern_robotics.

    .venv/bin/python benchmarks/ik.py [--targets 100000] [--mr-sample 300] [--reps 5]

One run, float64, this machine. Targets: fk(q) of q uniform in the default
limits (q1, q2 ∈ [−π/2, π/2], q3 ∈ [0.2, 1] m), all reachable. rbx's IK starts
every target from the middle of the limits. First-call (trace + compile) and
steady-state (median of --reps runs) are reported separately. IKinSpace is a
Newton–Raphson pose IK in a Python loop (given the full target pose, 20
iterations max), timed on a sample from the same start.
Targets: ≥ 99.9 % of targets converge to ‖fk(q) − p‖ ≤ 1e-10 within 30
iterations, ≥ 100,000 solves/s, ≥ 100× IKinSpace per solve.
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

import rbx  # noqa: E402
from rbx.systems import rrp_leg  # noqa: E402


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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=100_000)
    ap.add_argument("--mr-sample", type=int, default=300)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    n = args.targets
    lo = jnp.asarray(rrp_leg.DEFAULT_LOWER)
    hi = jnp.asarray(rrp_leg.DEFAULT_UPPER)
    q0 = 0.5 * (lo + hi)
    Q = rrp_leg.sample_joints(jax.random.PRNGKey(args.seed), n)
    P = jax.vmap(rrp_leg.fk)(Q)

    ik = jax.jit(
        lambda P_: rbx.kinematics.ik_dls_batch(
            rrp_leg.screws,
            rrp_leg.M_home,
            P_,
            q0,
            lower=lo,
            upper=hi,
            tol=1e-10,
            max_iters=30,
            batch_size=args.batch_size,
        )
    )
    res, ik_first, ik_steady = timed(ik, P, reps=args.reps)
    err = np.linalg.norm(np.asarray(jax.vmap(rrp_leg.fk)(res.q)) - np.asarray(P), axis=1)
    iters = np.asarray(res.iterations)
    ok = (
        (np.asarray(res.status) == rbx.kinematics.IKStatus.CONVERGED)
        & (err <= 1e-10)
        & (iters <= 30)
    )

    def analytic(P_):
        sols, valid = jax.vmap(lambda p: rrp_leg.ik_analytic(p, lower=lo, upper=hi))(P_)
        return sols[jnp.arange(P_.shape[0]), jnp.argmax(valid, axis=1)], valid.any(axis=1)

    (qa, va), an_first, an_steady = timed(jax.jit(analytic), P, reps=args.reps)
    err_a = np.linalg.norm(np.asarray(jax.vmap(rrp_leg.fk)(qa)) - np.asarray(P), axis=1)

    m = min(args.mr_sample, n)
    S = np.asarray(rrp_leg.screws).T
    T = np.asarray(jax.vmap(rrp_leg.fk_pose)(Q[:m]))
    q0n = np.asarray(q0)
    mr_ok, mr_err = [], []
    t0 = time.perf_counter()
    for i in range(m):
        qm, success = mr.IKinSpace(S, np.eye(4), T[i], q0n, 1e-10, 1e-10)
        mr_ok.append(success)
        mr_err.append(np.linalg.norm(mr.FKinSpace(np.eye(4), S, qm)[:3, 3] - T[i][:3, 3]))
    mr_per = (time.perf_counter() - t0) / m
    mr_ok, mr_err = np.asarray(mr_ok), np.asarray(mr_err)

    rate = n / ik_steady
    per = ik_steady / n
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"jax {jax.__version__} on {jax.devices()[0].platform}, float64"
    )
    print(f"{n} reachable targets of the RRP leg (mr: first {m})\n")
    print(
        "| method | first call [s] | steady state [s] | per solve [µs] | solves/s | success "
        "| max error [m] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    print(
        f"| rbx LM (`ik_dls_batch`, batch {args.batch_size}) | {ik_first:.2f} | {ik_steady:.3f} | "
        f"{per * 1e6:.2f} | {rate:,.0f} | {ok.mean():.4%} | {err.max():.1e} |"
    )
    print(
        f"| rbx analytic (`ik_analytic`, 4 branches) | {an_first:.2f} | {an_steady:.4f} | "
        f"{an_steady / n * 1e6:.3f} | {n / an_steady:,.0f} | {np.asarray(va).mean():.4%} | "
        f"{err_a.max():.1e} |"
    )
    print(
        f"| modern_robotics `IKinSpace` (pose, Python loop) | – | {mr_per * n:.1f} (extrap.) | "
        f"{mr_per * 1e6:.0f} | {1 / mr_per:,.0f} | {mr_ok.mean():.2%} | {mr_err.max():.1e} |"
    )
    print()
    print(f"iterations (rbx LM): mean {iters.mean():.2f}, max {iters.max()}")
    print(f"ratio IKinSpace / rbx LM per solve: {mr_per / per:,.0f}×")
    print(f"ratio rbx LM / analytic per solve: {ik_steady / an_steady:.1f}×")
    print(
        "targets: converged ≥ 99.9 %: "
        + ("met" if ok.mean() >= 0.999 else "MISSED")
        + f"; ≥ 100,000 solves/s: {'met' if rate >= 1e5 else 'MISSED'}"
        + f"; ≥ 100× IKinSpace: {'met' if mr_per / per >= 100 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
