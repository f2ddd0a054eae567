"""A robot's ``rbx.System``: the link-twist energies plus the recursive shortcuts.

The energies (:mod:`rbx.robots._lagrangian`) define the system; the engine
derives G from them. Forward and inverse dynamics, which every rollout, sweep
and optimiser calls in its inner loop, the mass matrix and the bias force take
the recursive route (:func:`rbx.robots.recursive_forward_dynamics`,
:func:`rbx.robots.rnea`, :func:`rbx.robots.crba`), which solves the same
equations at a fraction of the cost (and gives C from one derivative of the
composite-rigid-body M instead of three of the energies). The Newton–Euler
passes are rigid-body only; the joint springs' torque (their part of G, from
the potential energy) is added to the bias force and the inverse dynamics,
and subtracted in the forward dynamics. The purely Lagrangian
system is ``robot.system.without_shortcuts()``; the tests check that both agree
with Pinocchio and with each other.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.internal import System
from ..kinematics import free_flyer_space
from ._lagrangian import (
    joint_friction_force,
    joint_spring_torque,
    kinetic_energy,
    potential_energy,
)
from ._model import Robot
from ._recursive import crba, joint_space_inverse_dynamics, recursive_forward_dynamics, rnea

BASE_COORDINATE_NAMES = ("base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw")
"""Names of a floating base's seven entries of q (position, quaternion (x, y, z, w))."""


def robot_system(robot: Robot) -> System:
    """The ``rbx.System`` of a robot over its configuration q (names: ``robot.joint_names``,
    after :data:`BASE_COORDINATE_NAMES` for a floating base, whose q lives on
    SE(3) × ℝⁿ: ``system.configuration_space``)."""

    def inverse(params, q, qd, qdd):
        return joint_space_inverse_dynamics(rnea, robot, params, q, qd, qdd)

    def bias(params, q, qd):
        h = rnea(robot, params, q, qd, jnp.zeros_like(qd))
        return h + joint_spring_torque(robot, params, q).astype(h.dtype)

    names, space = robot.joint_names, None
    if robot.floating_base:
        names = BASE_COORDINATE_NAMES + names
        space = free_flyer_space(robot.n_joints)
    return System(
        kinetic_energy=lambda params, q, qd: kinetic_energy(robot, params, q, qd),
        potential_energy=lambda params, q: potential_energy(robot, params, q),
        n_q=robot.n_q,
        coordinate_names=names,
        configuration_space=space,
        generalized_force=lambda params, q, qd: joint_friction_force(robot, params, q, qd),
        name=robot.name,
        forward_dynamics=lambda params, q, qd, tau: recursive_forward_dynamics(
            robot, params, q, qd, tau
        ),
        inverse_dynamics=inverse,
        mass_matrix=lambda params, q: crba(robot, params, q),
        bias_force=bias,
    )
