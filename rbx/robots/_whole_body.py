"""Whole-body quantities: total mass, centre of mass and centroidal momentum.

With every body's spatial inertia 𝕀_b about the world origin and its space Jacobian
J_b (V_b = J_b v, rows (ω, v)), the robot's spatial momentum about the world origin is

    h_O = Σ_b 𝕀_b V_b = A_O v,   A_O = Σ_b 𝕀_b J_b = [𝕀ᶜ_0 X | … 𝕀ᶜ_j S_j E …]

(the composite inertia 𝕀ᶜ_j of the subtree a joint carries, times its screw; X the
floating base's columns), rows (angular momentum about the origin L_O, linear momentum
P). The centroidal momentum (Orin & Goswami, *Autonomous Robots* 2013) moves the moment
to the centre of mass c, L_G = L_O − c × P, and is written, as Pinocchio's ``ccrba``,
linear first in world axes:

    h_G = (P, L_G) = A_G(q) v,   P = m ċ,   so  J_com = A_G[:3] / m.

For a floating robot with no contact the momentum balance is ḣ_G = (m g, 0).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core import eager_jit
from . import _spatial as sp
from ._looped import _frame_pass, _kinematic_pass, _mimic_matrix
from ._model import Robot, RobotParams, body_inertias


def _first_moments(robot: Robot, params: RobotParams, q):
    """(total mass m, Σ_b m_b p_b + R_b h_b) of every body, the base's included."""
    _, _, Rs, ps = _frame_pass(robot, q)
    mass, h, _ = body_inertias(robot, params)
    first = mass @ ps + jnp.einsum("bij,bj->i", Rs, h)
    return jnp.sum(mass), first


@eager_jit
def total_mass(robot: Robot, params: RobotParams):
    """m = Σ_l m_l [kg], every link's mass."""
    return jnp.sum(params.mass)


@eager_jit
def center_of_mass(robot: Robot, params: RobotParams, q):
    """c(q) = Σ_l m_l c_l / m, the centre of mass of every link in the world, ``(3,)`` [m].

    Args:
        q: configuration, shape ``(n_q,)``.
    """
    q = jnp.asarray(q)
    m, first = _first_moments(robot, params, q)
    return first / m


def _momentum_matrix(robot: Robot, params: RobotParams, q):
    """A_O ``(6, n_v)`` (module docstring) and the centre of mass."""
    q = jnp.asarray(q)
    dt = q.dtype
    tree, (S, _, _, In), _, base = _kinematic_pass(
        robot, params, q, jnp.zeros(robot.n_v, dt), base_pose=True
    )
    A = jnp.asarray(robot.topology.ancestor_mask, dt)  # A[i, j]: body i + 1 rides on joint j + 1
    Ic = jnp.einsum("ij,ikl->jkl", A, In)  # the composite inertia each joint carries
    cols = jnp.einsum("jkl,jl->kj", Ic, S) @ _mimic_matrix(robot, dt)  # (6, n_joints)
    if base is not None:
        X, _, In0 = base
        cols = jnp.concatenate([(In0 + jnp.sum(In, 0)) @ X, cols], axis=1)
    m, first = _first_moments(robot, params, q)
    return cols, first / m


@eager_jit
def centroidal_momentum_matrix(robot: Robot, params: RobotParams, q):
    """A_G(q) with h_G = (P, L_G) = A_G v, shape ``(6, n_v)``: linear momentum [kg·m/s] and
    angular momentum about the centre of mass [kg·m²/s] per unit velocity, world axes
    (Pinocchio's ``ccrba``; module docstring)."""
    A_O, c = _momentum_matrix(robot, params, q)
    P = A_O[3:]
    return jnp.concatenate([P, A_O[:3] - sp.skew(c) @ P])


@eager_jit
def centroidal_momentum(robot: Robot, params: RobotParams, q, v):
    """h_G = A_G(q) v = (P, L_G), shape ``(6,)`` (:func:`centroidal_momentum_matrix`)."""
    return centroidal_momentum_matrix(robot, params, q) @ jnp.asarray(v)


@eager_jit
def center_of_mass_jacobian(robot: Robot, params: RobotParams, q):
    """J_com(q) with ċ = J_com v, shape ``(3, n_v)``: the linear rows of A_G over m."""
    A_O, _ = _momentum_matrix(robot, params, q)
    return A_O[3:] / jnp.sum(body_inertias(robot, params)[0])
