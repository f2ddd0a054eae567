"""Robots of the identification tests, loaded once per session (so the jitted
regressor of each compiles once for the whole run)."""

from __future__ import annotations

import functools

from _robot_models import SHIPPED
from rbx_experiments._mujoco_robot import fix_joints

import rbx.robots as rr

# The Panda arm without its gripper motion: both finger joints fixed (their links
# merge into panda_link7's body on both sides), 7 coordinates.
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
N_STATES = 400  # one batch size for every regressor evaluation in these tests


@functools.cache
def urdf_text(name: str) -> str:
    if name == "panda_arm":
        return fix_joints(SHIPPED["panda"].read_text(), FINGERS)
    return SHIPPED[name].read_text()


@functools.cache
def robot(name: str):
    return rr.load_urdf(urdf_text(name))


@functools.cache
def basis(name: str):
    """Base parameters from N_STATES random states."""
    return rr.base_parameters(robot(name), n_samples=N_STATES, seed=11)
