"""Robots the tests run on: the shipped URDFs and small unseen trees written here.

The unseen ones exercise what the shipped files do not: unaligned joint axes,
rpy joint origins, rotated inertial frames, a prismatic joint in the middle of
a chain, a continuous joint, fixed joints inside a chain and at a leaf,
branching trees and mimic joints with a multiplier and an offset.
"""

from __future__ import annotations

import pathlib

import numpy as np

DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "robots"

SHIPPED = {
    "ur5": DATA / "ur5" / "ur5_robot.urdf",
    "panda": DATA / "panda" / "panda.urdf",
    "double_pendulum": DATA / "double_pendulum" / "double_pendulum_simple.urdf",
    "solo12": DATA / "solo12" / "solo12.urdf",
}


def _inertial(m, xyz="0 0 0", rpy="0 0 0", I=(0.01, 0.0, 0.0, 0.02, 0.0, 0.015)):
    ixx, ixy, ixz, iyy, iyz, izz = I
    return (
        f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{m}"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
        f"</inertial>"
    )


def link(name, m=1.0, **kw):
    return f'<link name="{name}">{_inertial(m, **kw)}</link>'


def joint(name, kind, parent, child, xyz="0 0 0", rpy="0 0 0", axis="0 0 1", extra=""):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
        f'<limit lower="-2" upper="2" effort="10" velocity="3"/>{extra}</joint>'
    )


def urdf(name, parts):
    return f'<?xml version="1.0"?><robot name="{name}">{"".join(parts)}</robot>'


# A 5-coordinate chain: skewed axes, a prismatic joint between two revolute
# ones, a continuous joint, a fixed joint inside the chain and a fixed leaf.
SKEW_CHAIN = urdf(
    "skew_chain",
    [
        '<link name="base"/>',
        link(
            "a",
            1.3,
            xyz="0.05 0.02 0.1",
            rpy="0.3 -0.2 0.5",
            I=(0.02, 0.001, -0.002, 0.03, 0.0015, 0.025),
        ),
        link("b", 0.8, xyz="0.1 0 0.02", I=(0.005, 0.0, 0.0, 0.006, 0.0, 0.004)),
        link(
            "b_fixed",
            0.4,
            xyz="0 0.03 0",
            rpy="0.1 0.2 0.3",
            I=(0.002, 0.0001, 0.0, 0.003, 0.0, 0.0025),
        ),
        link("c", 0.6, xyz="0 0 0.15", I=(0.01, 0.0, 0.001, 0.012, 0.0, 0.003)),
        link(
            "d",
            0.5,
            xyz="0.02 -0.01 0.05",
            rpy="1.0 0.4 -0.7",
            I=(0.004, 0.0, 0.0, 0.005, 0.0, 0.006),
        ),
        link("e", 0.3, xyz="0.01 0.01 0.01", I=(0.001, 0.0, 0.0, 0.0012, 0.0, 0.0009)),
        link("tool", 0.0, I=(0, 0, 0, 0, 0, 0)),
        joint("j1", "revolute", "base", "a", xyz="0 0 0.2", rpy="0.1 0 0", axis="0.3 -0.5 0.8"),
        joint("j2", "revolute", "a", "b", xyz="0.3 0.1 0", rpy="0 0.7 0.2", axis="1 1 0"),
        joint("weld", "fixed", "b", "b_fixed", xyz="0.1 0 0.05", rpy="0.4 0 -0.3"),
        joint(
            "slide",
            "prismatic",
            "b_fixed",
            "c",
            xyz="0 0.1 0.1",
            rpy="-0.2 0.3 0",
            axis="0.2 0.9 -0.4",
        ),
        joint(
            "spin", "continuous", "c", "d", xyz="0.05 0 0.3", rpy="0.5 0.5 0.5", axis="0 0.6 0.8"
        ),
        joint("j5", "revolute", "d", "e", xyz="0 0.2 0", axis="-0.7 0.1 0.7"),
        joint("tool_joint", "fixed", "e", "tool", xyz="0 0 0.1", rpy="3.0 0 1.0"),
    ],
)

# A branching tree: two arms on one torso, a mimic joint with multiplier and
# offset on the second arm, a prismatic finger on the first.
_MIMIC = '<mimic joint="l1" multiplier="-1.5" offset="0.2"/>'
BRANCHED_MIMIC = urdf(
    "branched_mimic",
    [
        '<link name="world"/>',
        link("torso", 2.0, xyz="0 0 0.1", I=(0.05, 0.0, 0.0, 0.06, 0.0, 0.04)),
        link("l_upper", 0.7, xyz="0.1 0 0", rpy="0 0.3 0"),
        link("l_lower", 0.5, xyz="0.1 0 0"),
        link("l_finger", 0.1, xyz="0.02 0 0", I=(0.0001, 0.0, 0.0, 0.0002, 0.0, 0.00015)),
        link("r_upper", 0.7, xyz="-0.1 0 0", rpy="0.2 0 0"),
        link("r_lower", 0.5, xyz="-0.1 0 0"),
        joint("waist", "revolute", "world", "torso", xyz="0 0 0.5", axis="0 0 1"),
        joint("l1", "revolute", "torso", "l_upper", xyz="0 0.2 0.3", rpy="0.3 0 0", axis="0 1 0"),
        joint("l2", "revolute", "l_upper", "l_lower", xyz="0.3 0 0", axis="0.6 0 0.8"),
        joint("lf", "prismatic", "l_lower", "l_finger", xyz="0.2 0 0", axis="1 0 0"),
        joint("r1", "revolute", "torso", "r_upper", xyz="0 -0.2 0.3", axis="0 1 0", extra=_MIMIC),
        joint("r2", "revolute", "r_upper", "r_lower", xyz="-0.3 0 0", axis="1 0 0"),
    ],
)


def random_chain(n, *, seed=0, prismatic_every=7):
    """A serial chain of ``n`` moving joints with random unit axes, random rpy
    origins, random (valid) inertias rotated off the link axes, and every
    ``prismatic_every``-th joint prismatic (so some sit mid-chain)."""
    rng = np.random.default_rng(seed)
    parts = ['<link name="base"/>']
    for i in range(n):
        A = rng.normal(size=(3, 3))
        Q, _ = np.linalg.qr(A)
        d0, d1 = rng.uniform(0.01, 0.05, 2)
        d = np.array([d0, d1, rng.uniform(abs(d0 - d1) + 1e-3, d0 + d1 - 1e-3)])  # triangle
        I = Q @ np.diag(d) @ Q.T
        rpy = " ".join(f"{x:.6f}" for x in rng.uniform(-0.6, 0.6, 3))
        com = " ".join(f"{x:.6f}" for x in rng.uniform(-0.05, 0.15, 3))
        Ivals = (I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2])
        parts.append(link(f"l{i}", rng.uniform(0.3, 2.0), xyz=com, rpy=rpy, I=Ivals))
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        kind = "prismatic" if (i + 1) % prismatic_every == 0 else "revolute"
        parent = "base" if i == 0 else f"l{i - 1}"
        xyz = " ".join(f"{x:.6f}" for x in rng.uniform(-0.1, 0.25, 3))
        rpy_j = " ".join(f"{x:.6f}" for x in rng.uniform(-1.0, 1.0, 3))
        parts.append(
            joint(
                f"j{i}",
                kind,
                parent,
                f"l{i}",
                xyz=xyz,
                rpy=rpy_j,
                axis=" ".join(f"{x:.12f}" for x in axis),
            )
        )
    return urdf(f"chain{n}", parts)


# a link without <inertial> ("bare") between two moving joints: a massless body
MASSLESS_FRAME = urdf(
    "frame",
    [
        '<link name="base"/>',
        link("a", 1.2, xyz="0.1 0 0"),
        '<link name="bare"/>',
        link("c", 0.7, xyz="0 0.1 0"),
        joint("j1", "revolute", "base", "a"),
        joint("j2", "revolute", "a", "bare", xyz="0.3 0 0", axis="0 1 0"),
        joint("j3", "revolute", "bare", "c", xyz="0 0 0.2", axis="1 0 0"),
    ],
)

UNSEEN = {
    "skew_chain": SKEW_CHAIN,
    "branched_mimic": BRANCHED_MIMIC,
    "chain30": random_chain(30, seed=30),
}


def random_states(robot, n, seed):
    """q within the joint limits (±π where unbounded), q̇ and q̈ in [−1, 1]."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    q = rng.uniform(lo, hi, (n, robot.n_q))
    qd = rng.uniform(-1, 1, (n, robot.n_q))
    qdd = rng.uniform(-1, 1, (n, robot.n_q))
    return q, qd, qdd
