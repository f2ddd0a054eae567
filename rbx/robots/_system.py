"""A robot's ``rbx.System``: the link-twist energies plus the recursive shortcut.

The energies (:mod:`rbx.robots._lagrangian`) define the system; the engine
derives M, C and G from them. Forward and inverse dynamics, which every
rollout, sweep and optimiser calls in its inner loop, take the recursive
route (:func:`rbx.robots.recursive_forward_dynamics`, :func:`rbx.robots.rnea`),
which solves the same equations at a fraction of the cost. The purely
Lagrangian system is ``robot.system.replace(forward_dynamics=None,
inverse_dynamics=None)``; the tests check that both agree with Pinocchio.
"""

from __future__ import annotations

from ..core._system import System
from ._lagrangian import joint_friction_force, kinetic_energy, potential_energy
from ._model import Robot
from ._recursive import recursive_forward_dynamics, rnea


def robot_system(robot: Robot) -> System:
    """The ``rbx.System`` of a robot over its coordinates q (names: ``robot.joint_names``)."""

    def inverse(params, q, qd, qdd):
        return rnea(robot, params, q, qd, qdd) - joint_friction_force(robot, params, q, qd)

    return System(
        kinetic_energy=lambda params, q, qd: kinetic_energy(robot, params, q, qd),
        potential_energy=lambda params, q: potential_energy(robot, params, q),
        n_q=robot.n_q,
        coordinate_names=robot.joint_names,
        generalized_force=lambda params, q, qd: joint_friction_force(robot, params, q, qd),
        name=robot.name,
        forward_dynamics=lambda params, q, qd, tau: recursive_forward_dynamics(
            robot, params, q, qd, tau
        ),
        inverse_dynamics=inverse,
    )
