"""How often ``rbx.robots.solve_ik`` converges, with its defaults, on robots it was and was
not tuned on, the errors recomputed from the forward kinematics.

    python benchmarks/ik_success.py [--targets 1000] [--robots ur5 chain30 ...]

Targets: T* = T(q*) of the link, q* uniform within the joint limits (±π where a joint is
unbounded), seed 0, so every target is reachable within the limits. Success: q within the
limits (1e-12 slack), ‖p(q) − p*‖ ≤ 1e-9 m and the rotation angle of R(q)ᵀR* ≤ 1e-9 rad, from
``rbx.robots.link_pose``; "honest" checks that every target reported CONVERGED is a success.
Robots: the shipped UR5, Panda arm (fingers fixed), Panda with its fingers (a prismatic
joint and a mimic), double pendulum and Solo-12 (fixed base, one foot), and the test
suite's unseen models (tests/robots/_robot_models.py): a 5-coordinate chain with skewed
axes, a prismatic joint mid-chain and a continuous joint; two arms on a waist with a mimic
shoulder and a prismatic finger; a random 30-joint chain. First call: trace and compile
under ``jax.jit``; rate: one further call, one host device.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from rbx_experiments._timing import first_and_second_call  # noqa: E402

import rbx.robots as rr  # noqa: E402
from rbx.kinematics import IKStatus  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "robots"))  # the suite's model generator
from _robot_models import SHIPPED, UNSEEN  # noqa: E402

TOL = 1e-9


def cases():
    panda = SHIPPED["panda"].read_text()
    return {
        "ur5": (SHIPPED["ur5"].read_text(), "tool0"),
        "panda_arm": (panda.replace('type="prismatic"', 'type="fixed"'), "panda_hand_tcp"),
        "panda_finger": (panda, "panda_leftfinger"),
        "double_pendulum": (SHIPPED["double_pendulum"].read_text(), "link3"),
        "solo12_leg": (SHIPPED["solo12"].read_text(), "FL_FOOT"),
        "skew_chain": (UNSEEN["skew_chain"], "tool"),
        "two_arms_finger": (UNSEEN["branched_mimic"], "l_finger"),
        "two_arms_mimic": (UNSEEN["branched_mimic"], "r_lower"),
        "chain30": (UNSEEN["chain30"], "l29"),
    }


def run(name, text, link, N):
    robot = rr.load_urdf(text)
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    q = np.random.default_rng(0).uniform(lo, hi, (N, robot.n_q))
    pose = jax.jit(jax.vmap(lambda q_: rr.link_pose(robot, robot.params, q_, link)))
    T = pose(jnp.asarray(q))
    f = jax.jit(lambda T_: rr.solve_ik(robot, T_, link))
    r, first, dt = first_and_second_call(lambda: f(T))
    P, Tn = np.asarray(pose(r.q)), np.asarray(T)
    dp = np.linalg.norm(P[:, :3, 3] - Tn[:, :3, 3], axis=1)
    M = np.einsum("bji,bjk->bik", P[:, :3, :3], Tn[:, :3, :3])
    skew = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]])
    dr = np.arctan2(0.5 * np.linalg.norm(skew, axis=0), (np.trace(M, axis1=1, axis2=2) - 1) / 2)
    qq = np.asarray(r.q)
    inside = np.all((qq >= robot.limits.lower - 1e-12) & (qq <= robot.limits.upper + 1e-12), 1)
    ok = inside & (dp <= TOL) & (dr <= TOL)
    st = np.asarray(r.status)
    statuses = {s.name: int(np.sum(st == s)) for s in IKStatus if np.any(st == s)}
    print(
        f"| {name} | {robot.n_q} | {link} | {ok.mean():.2%} | {bool(np.all(ok[st == 0]))} | "
        f"{np.asarray(r.iterations).mean():.1f} | {first:.1f} | {N / dt:.3g} | {statuses} |",
        flush=True,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--robots", nargs="*", default=None)
    args = ap.parse_args(argv)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"rbx IK success  {stamp}, jax {jax.__version__}")
    print(f"{args.targets} targets per robot; success: within limits, <= {TOL:g} m and rad\n")
    cols = "robot | n | link | success | honest | iterations | first call [s] | solves/s | statuses"
    print(f"| {cols} |")
    print("|---|---:|---|---:|---|---:|---:|---:|---|")
    for name, (text, link) in cases().items():
        if args.robots and name not in args.robots:
            continue
        run(name, text, link, args.targets)


if __name__ == "__main__":
    main()
