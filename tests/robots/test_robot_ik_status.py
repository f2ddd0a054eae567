"""Robot pose IK statuses: a stall is LOCAL_MINIMUM, UNREACHABLE only beyond the proven reach.

The URDF double pendulum (two parallel x axes) reaches only rotations about x,
so a pose rotated about z is inside its reach ball yet unreachable: the solver
stalls, and a stall proves nothing (LOCAL_MINIMUM). A target farther from joint
1 than the sum of the chain's offsets, read from the URDF with ElementTree, is
out of reach for every q (UNREACHABLE).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import rbx.robots as rr
from rbx.kinematics import IKStatus

URDF = (
    Path(__file__).resolve().parents[2] / "data/robots/double_pendulum/double_pendulum_simple.urdf"
)


def _reach_from_urdf():
    """(joint-1 position, Σ ‖offsets‖ from joint 1 to link3) from the file's <origin> tags."""
    joints = {e.get("name"): e for e in ET.parse(URDF).getroot().iter("joint")}
    xyz = {k: np.array(v.find("origin").get("xyz").split(), float) for k, v in joints.items()}
    return xyz["joint1"], np.linalg.norm(xyz["joint2"]) + np.linalg.norm(xyz["joint3"])


@pytest.mark.slow
def test_statuses_are_honest():
    robot = rr.load_urdf(str(URDF))
    T = np.asarray(rr.link_pose(robot, robot.params, jnp.array([0.3, -0.5]), "link3"))
    c, s = np.cos(0.5), np.sin(0.5)
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    pivot, reach = _reach_from_urdf()
    far = T.copy()
    far[:3, 3] = pivot + 1.5 * reach * np.array([0.0, 0.6, 0.8])
    bad = T.copy()
    bad[0, 3] = np.nan
    res = rr.solve_ik(robot, jnp.asarray(np.stack([T, T @ Rz, far, bad])), "link3", n_starts=4)
    status = [IKStatus(int(x)) for x in res.status]
    assert status == [
        IKStatus.CONVERGED,
        IKStatus.LOCAL_MINIMUM,
        IKStatus.UNREACHABLE,
        IKStatus.INVALID_INPUT,
    ]
    err = np.asarray(res.position_error)
    assert err[0] <= 1e-10
    # the rotated target's position is reachable (it is T's); the stall is on the rotation
    assert float(res.rotation_error[1]) > 0.1
    assert err[2] >= 0.5 * reach - 1e-12  # at least the distance beyond the reach
