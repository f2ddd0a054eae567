"""Finite values and finite derivatives of every public function at its singular points.

Covers rbx.kinematics, rbx.analysis, rbx.systems.rrp_leg and rbx.systems.slider_crank:
`test_every_public_function_has_a_case` fails when a public function has no entry in CASES.
Each case is f(x) at a singular x (θ = 0, θ = π, identity rotations, a = b, reach boundaries,
gimbal lock, singular Jacobians); the float outputs must be free of NaN (and finite, unless the
case says the value is unbounded there by definition, e.g. the crank speed at a slider-crank
singularity, which is ±inf), and their derivatives with respect to x, by forward mode (jacfwd)
and, where the function has no while_loop, reverse mode (jacrev), must be finite.
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from _kinematics_chains import UR5_HOME, UR5_SCREWS

import rbx
from rbx import kinematics as K
from rbx.systems import pendulum, rrp_leg, slider_crank

MODULES = {
    "kinematics": K,
    "analysis": rbx.analysis,
    "rrp_leg": rrp_leg,
    "slider_crank": slider_crank,
}
PI = np.pi
LO = np.array(rrp_leg.DEFAULT_LOWER)
HI = np.array(rrp_leg.DEFAULT_UPPER)
EQ = slider_crank.Params(l1=0.5, l2=0.5)  # l1 = l2: q3 = 0 at q1 = 0
SC = slider_crank.Params(l1=1.0, l2=0.6)


class Case(NamedTuple):
    f: object  # x -> pytree of outputs
    x: np.ndarray  # the singular point
    unbounded: bool = False  # the value is ±inf there by definition (never NaN)
    reverse: bool = True  # also check jacrev (False for while_loop solvers)
    differentiable: bool = True  # False: integer/bool or NumPy outputs (values only)


def V(fn, xs, **kw):
    """One case for a batch of singular points: fn vmapped over their stack (one compile)."""
    return Case(jax.vmap(fn), np.stack([np.asarray(x, float) for x in xs]), **kw)


# The singular points are built on the host in NumPy (no compile while the module is
# collected, once per test process): Rodrigues' formula, R = Rz(yaw) Ry(pitch) Rx(roll),
# and the body screws B_i = Ad(M⁻¹) S_i.


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rot(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    W = _hat(a)
    return np.eye(3) + np.sin(angle) * W + (1.0 - np.cos(angle)) * (W @ W)


def _rpy(roll, pitch, yaw):
    return _rot([0, 0, 1], yaw) @ _rot([0, 1, 0], pitch) @ _rot([1, 0, 0], roll)


def _transform(R, p):
    return np.block([[R, np.asarray(p, float)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])


def _body_screws(S, M):
    """B_i = Ad(M⁻¹) S_i for twists (ω, v): (Rᵀ ω, Rᵀ (v + ω × p)), M = (R, p)."""
    R, p = M[:3, :3], M[:3, 3]
    S = np.asarray(S, float)
    return np.concatenate([S[:, :3] @ R, (S[:, 3:] + np.cross(S[:, :3], p)) @ R], axis=1)


R_PI_X = _rot([1, 0, 0], PI)
R_PI_GEN = _rot([1, 2, -2], PI)
R_NEAR_PI = _rot([0.3, -1, 0.2], PI - 1e-9)
LOCK = _rpy(0.7, PI / 2, 0.2)
LOCK_EXACT = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # pitch = π/2
Q_ID = np.array([1.0, 0.0, 0.0, 0.0])
Q_PI = np.array([0.0, 1.0, 0.0, 0.0])
ROTS = [np.eye(3), R_PI_X, R_PI_GEN, R_NEAR_PI, LOCK, LOCK_EXACT]
TWISTS = [
    np.zeros(6),
    np.r_[PI, 0, 0, 1, 2, 3],
    np.r_[0, 0, 0, 1, 0, 0],
    np.r_[0, 0, 1e-5, 0, 1, 0],
]
OMEGAS = [np.zeros(3), np.array([PI, 0, 0]), np.array([1e-9, 0, 0]), np.array([0, 0.1, 0])]
T_PI = _transform(R_PI_GEN, [0.1, -0.2, 0.3])
Q_UR5 = [np.zeros(6), np.array([0, 0, PI, 0, 0, 0])]  # q = 0 is a singular UR5 posture
Q_LEG = [np.zeros(3), np.array([0, PI / 2, 0.5]), np.array([PI, 0, 0.0])]
P_LEG = [np.array([0.0, 0.5, 0.0]), np.zeros(3), np.array([0.0, 0.0, 1.0])]  # y axis, origin, rim


def _leg_ik(p, **kw):
    return K.ik_dls(rrp_leg.screws, rrp_leg.M_home, p, 0.5 * (LO + HI), lower=LO, upper=HI, **kw)


def _cases():
    c = {}
    c["hat"] = [Case(K.hat, np.zeros(3)), Case(K.hat, np.zeros(6))]
    c["vee"] = [Case(K.vee, np.zeros((3, 3))), Case(K.vee, np.eye(4))]
    c["exp_so3"] = [V(K.exp_so3, OMEGAS)]
    c["log_so3"] = [V(K.log_so3, ROTS)]
    c["exp_se3"] = [V(K.exp_se3, TWISTS)]
    c["log_se3"] = [V(K.log_se3, [np.eye(4), T_PI])]
    c["left_jacobian_inverse_se3"] = [V(K.left_jacobian_inverse_se3, TWISTS)]
    c["make_transform"] = [Case(lambda R: K.make_transform(R, np.zeros(3)), np.eye(3))]
    c["inverse_transform"] = [Case(K.inverse_transform, np.eye(4)), Case(K.inverse_transform, T_PI)]
    c["adjoint"] = [Case(K.adjoint, np.eye(4))]
    c["ad"] = [Case(K.ad, np.zeros(6))]
    c["screw_axis"] = [Case(lambda a: K.screw_axis(a, np.zeros(3), 0.0), np.array([0, 0, 1.0]))]
    c["revolute_screw"] = [Case(lambda p: K.revolute_screw([0, 0, 1.0], p), np.zeros(3))]
    c["helical_screw"] = [Case(lambda h: K.helical_screw([0, 0, 1.0], np.zeros(3), h), 0.0)]
    c["prismatic_screw"] = [Case(K.prismatic_screw, np.array([0, 0, 1.0]))]
    c["body_screws"] = [Case(lambda M: K.body_screws(UR5_SCREWS, M), np.eye(4))]
    c["fk_space"] = [V(lambda q: K.fk_space(UR5_SCREWS, UR5_HOME, q), Q_UR5)]
    B = _body_screws(UR5_SCREWS, np.asarray(UR5_HOME))
    c["fk_body"] = [V(lambda q: K.fk_body(B, UR5_HOME, q), Q_UR5)]
    c["jacobian_space"] = [V(lambda q: K.jacobian_space(UR5_SCREWS, q), Q_UR5)]
    c["jacobian_body"] = [V(lambda q: K.jacobian_body(B, q), Q_UR5)]
    for name in ("point_position", "geometric_jacobian", "analytic_jacobian"):
        fn = getattr(K, name)
        c[name] = [V(lambda q, fn=fn: fn(rrp_leg.screws, rrp_leg.M_home, q), Q_LEG)]
    # rotations
    c["matrix_to_quat"] = [V(K.matrix_to_quat, ROTS)]
    c["matrix_to_rpy"] = [V(K.matrix_to_rpy, ROTS)]
    c["matrix_to_axis_angle"] = [V(K.matrix_to_axis_angle, ROTS)]
    c["quat_to_matrix"] = [V(K.quat_to_matrix, (Q_ID, Q_PI))]
    # free-flyer poses (p, x, y, z, w): identity, a half turn (w = 0) and its sign flip
    ff_id, ff_pi = np.r_[0.1, 0.2, 0.3, 0, 0, 0, 1.0], np.r_[0.1, 0.2, 0.3, 0, 1.0, 0, 0]
    ff_flip = np.r_[0.1, 0.2, 0.3, 0, 0, 0, -1.0]
    c["free_flyer_rotation"] = [V(K.free_flyer_rotation, (ff_id, ff_pi, ff_flip))]
    c["free_flyer_integrate"] = [
        V(lambda v: K.free_flyer_integrate(ff_pi, v), [np.r_[t[3:], t[:3]] for t in TWISTS])
    ]
    c["free_flyer_difference"] = [
        V(lambda q: K.free_flyer_difference(ff_id, q), (ff_id, ff_pi, ff_flip)),
        V(lambda q: K.free_flyer_difference(q, ff_pi), (ff_id, ff_pi)),
    ]
    c["free_flyer_chart_rate"] = [
        V(lambda d: K.free_flyer_chart_rate(d, np.ones(6)), [np.r_[t[3:], t[:3]] for t in TWISTS])
    ]
    c["free_flyer_space"] = [
        Case(lambda d: K.free_flyer_space(1).integrate(np.r_[ff_pi, 0.5], d), np.zeros(7))
    ]
    c["quat_to_rpy"] = [V(K.quat_to_rpy, (Q_ID, Q_PI, np.r_[0.5, 0.5, 0.5, 0.5]))]
    c["quat_to_axis_angle"] = [V(K.quat_to_axis_angle, (Q_ID, -Q_ID, Q_PI))]
    c["quat_canonical"] = [V(K.quat_canonical, (Q_ID, -Q_ID, Q_PI))]
    c["quat_conjugate"] = [Case(K.quat_conjugate, Q_ID)]
    c["quat_multiply"] = [V(lambda q: K.quat_multiply(q, q), (Q_ID, Q_PI))]
    c["quat_distance"] = [V(lambda q: K.quat_distance(q, Q_ID), (Q_ID, -Q_ID, Q_PI))]  # a = ±b, π
    c["quat_allclose"] = [Case(lambda q: K.quat_allclose(q, -q), Q_ID, differentiable=False)]
    RPYS = (np.array([0.7, PI / 2, 0.2]), np.zeros(3), np.array([PI, 0, 0]))
    c["rpy_to_matrix"] = [V(K.rpy_to_matrix, RPYS)]
    c["rpy_to_quat"] = [V(K.rpy_to_quat, RPYS)]
    c["is_gimbal_locked"] = [
        Case(K.is_gimbal_locked, np.array([0, PI / 2, 0]), differentiable=False)
    ]
    c["axis_angle_to_matrix"] = [V(lambda t: K.axis_angle_to_matrix([0, 0, 1.0], t), (0, PI))]
    c["axis_angle_to_quat"] = [V(lambda t: K.axis_angle_to_quat([0, 0, 1.0], t), (0, PI))]
    # units
    for name in (
        "degrees_to_radians",
        "radians_to_degrees",
        "inches_to_metres",
        "metres_to_inches",
        "foot_pounds_to_joules",
        "joules_to_foot_pounds",
    ):
        c[name] = [Case(getattr(K, name), 0.0)]
    c["pose_to_inches_rpy_degrees"] = [
        V(
            lambda q: K.pose_to_inches_rpy_degrees(np.zeros(3), q),
            (Q_ID, np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])),  # LOCK_EXACT
        )
    ]
    c["pose_from_inches_rpy_degrees"] = [
        V(
            lambda r: K.pose_from_inches_rpy_degrees(np.zeros(3), r),
            (np.zeros(3), np.array([10.0, 90.0, -20.0])),
        )
    ]
    # IK
    c["ik_dls"] = [
        Case(jax.vmap(lambda p: _leg_ik(p).q), np.stack(P_LEG), reverse=False),
        Case(  # pose target at a configuration where the 6×3 Jacobian has rank 3
            lambda q: K.ik_dls(rrp_leg.screws, rrp_leg.M_home, np.eye(4), q, restarts=0).q,
            np.zeros(3),
            reverse=False,
        ),
    ]
    c["ik_dls_batch"] = [
        Case(
            lambda P: (
                K.ik_dls_batch(
                    rrp_leg.screws, rrp_leg.M_home, P, 0.5 * (LO + HI), lower=LO, upper=HI
                ).q
            ),
            np.stack(P_LEG),
            reverse=False,
        )
    ]
    c["reach_ball"] = [
        Case(lambda hi: K.reach_ball(rrp_leg.screws, rrp_leg.M_home, lower=LO, upper=hi), HI),
        Case(lambda M: K.reach_ball(UR5_SCREWS, M), UR5_HOME),
    ]

    def posture(q):
        return K.position_posture_cost(UR5_SCREWS, UR5_HOME, np.zeros(3), q_rest=np.zeros(6))(q)

    c["position_posture_cost"] = [Case(posture, np.zeros(6))]

    def optax_ik(p):
        cost = K.position_posture_cost(rrp_leg.screws, rrp_leg.M_home, p, q_rest=np.zeros(3))
        return K.ik_optax(cost, np.zeros(3), optax.sgd(1e-2), steps=5)[0]

    c["ik_optax"] = [Case(jax.vmap(optax_ik), np.stack(P_LEG))]
    # closed chains (the slider-crank constraint; l1 = l2 and q = 0 makes J_d = 2 q3 = 0)
    phi_eq = lambda q: slider_crank.constraint(EQ, q)  # noqa: E731
    phi = lambda q: slider_crank.constraint(SC, q)  # noqa: E731
    q_sing, q_line = np.zeros(2), np.array([0.0, 0.4])
    c["constraint_jacobian"] = [Case(lambda q: K.constraint_jacobian(phi_eq, q), q_sing)]
    c["constraint_singularity"] = [
        Case(lambda q: K.constraint_singularity(phi_eq, q, independent=(0,)), q_sing)
    ]
    c["dependent_velocity"] = [
        Case(lambda q: K.dependent_velocity(phi_eq, q, independent=(0,)), q_sing, unbounded=True),
        Case(lambda q: K.dependent_velocity(phi, q, independent=(0,)), q_line),
    ]
    c["independent_force"] = [
        Case(
            lambda q: K.independent_force(phi_eq, q, 1.0, independent=(0,)), q_sing, unbounded=True
        ),
        Case(lambda q: K.independent_force(phi, q, 1.0, independent=(0,)), q_line),
    ]
    c["project_onto_constraint"] = [
        Case(lambda q: K.project_onto_constraint(phi_eq, q, free=(1,)), q_sing, reverse=False),
        Case(
            lambda q: K.project_onto_constraint(phi, q, free=(0,)),
            np.array([0.1, 0.4]),
            reverse=False,
        ),
    ]
    # analysis
    E = lambda p, q, qd: 0.5 * jnp.sum(qd**2) + jnp.sum(1 - jnp.cos(q))  # noqa: E731
    PP = pendulum.Params()

    def rate(x):
        return rbx.analysis.lyapunov_rate(pendulum.system, PP, E, x[:1], x[1:])

    c["lyapunov_rate"] = [Case(rate, np.zeros(2)), Case(rate, np.array([PI, 0.0]))]

    def counterexamples(x):
        out = rbx.analysis.find_lyapunov_counterexamples(
            pendulum.system, PP, E, x[:, :1], x[:, 1:], ascent_steps=3
        )
        return out.vdot, out.q

    c["stable_equilibrium"] = [
        Case(
            lambda m: rbx.analysis.stable_equilibrium(pendulum.system, pendulum.Params(mass=m)),
            1.0,
            differentiable=False,
        )
    ]
    c["energy_barrier"] = [
        Case(
            lambda q: rbx.analysis.energy_barrier(pendulum.system, PP, q),
            np.zeros(1),
            differentiable=False,
        ),
        Case(
            lambda q: rbx.analysis.energy_barrier(pendulum.system, PP, q),
            np.array([PI]),
            differentiable=False,
        ),
    ]
    c["find_lyapunov_counterexamples"] = [
        Case(counterexamples, np.array([[0.0, 0.0], [PI, 0.0]]), differentiable=False),
        Case(counterexamples, np.zeros((0, 2)), differentiable=False),
    ]
    # the RRP leg
    c["fk"] = [V(rrp_leg.fk, Q_LEG)]
    c["fk_pose"] = [V(rrp_leg.fk_pose, Q_LEG)]
    c["jacobian"] = [V(rrp_leg.jacobian, Q_LEG)]
    c["space_jacobian"] = [V(rrp_leg.space_jacobian, Q_LEG)]
    key = jax.random.PRNGKey(0)
    c["sample_joints"] = [Case(lambda hi: rrp_leg.sample_joints(key, 3, lower=LO, upper=hi), HI)]
    c["sample_workspace"] = [
        Case(lambda hi: rrp_leg.sample_workspace(key, 3, lower=LO, upper=hi), HI)
    ]
    c["classify_target"] = [V(rrp_leg.classify_target, P_LEG, differentiable=False)]
    c["ik_analytic"] = [
        V(lambda p: rrp_leg.ik_analytic(p)[0], P_LEG),
        V(lambda p: rrp_leg.ik_analytic(p, lower=LO, upper=HI)[0], P_LEG),
    ]
    # the slider-crank: q1 = 0, π (B on AC), l1 = l2 (q3 = 0), reach boundaries of q3
    Q1 = (0.0, PI)
    for name in ("inverse_position", "points", "velocity_ratio"):
        fn = getattr(slider_crank, name)
        c[name] = [V(lambda q, fn=fn, p=p: fn(p, q), Q1) for p in (SC, EQ)]
    c["constraint"] = [Case(lambda q: slider_crank.constraint(EQ, q), q_sing)]
    c["forward_position"] = [
        V(lambda q3: slider_crank.forward_position(SC, q3)[0], (1.6, 0.4, 2.0)),
        V(lambda q3: slider_crank.forward_position(EQ, q3)[0], (0.0, 1.0)),
    ]
    for name in ("crank_speed", "max_crank_speed"):
        fn = getattr(slider_crank, name)
        c[name] = [
            V(lambda q, fn=fn: fn(SC, q, 0.2), Q1, unbounded=True),
            Case(lambda v, fn=fn: fn(SC, 0.0, v), 0.0, unbounded=True),
        ]
    c["joint_torque"] = [
        V(lambda q, p=p: slider_crank.joint_torque(p, q, 10.0), Q1) for p in (SC, EQ)
    ]
    c["is_singular"] = [V(lambda q: slider_crank.is_singular(SC, q), Q1, differentiable=False)]
    c["solve_position"] = [
        Case(lambda q: slider_crank.solve_position(EQ, q, free=(1,)).q, q_sing, reverse=False),
        Case(
            lambda q: slider_crank.solve_position(SC, q, free=(0,)).q,
            np.array([0.01, 0.4]),
            reverse=False,
        ),
    ]
    c["velocity_ratio_autodiff"] = [
        Case(lambda q: slider_crank.velocity_ratio_autodiff(EQ, q), q_sing, unbounded=True),
        Case(lambda q: slider_crank.velocity_ratio_autodiff(SC, q), q_line),
    ]
    c["joint_torque_autodiff"] = [
        Case(lambda q: slider_crank.joint_torque_autodiff(EQ, q, 10.0), q_sing, unbounded=True),
        Case(lambda q: slider_crank.joint_torque_autodiff(SC, q, 10.0), q_line),
    ]
    return c


CASES = _cases()


def _public_functions():
    names = set()
    for mod in MODULES.values():
        exported = getattr(mod, "__all__", None) or [n for n in dir(mod) if not n.startswith("_")]
        for n in exported:
            obj = getattr(mod, n)
            if inspect.isfunction(obj):
                names.add(n)
    return sorted(names)


def test_every_public_function_has_a_case():
    missing = [n for n in _public_functions() if n not in CASES]
    assert not missing, f"public functions without a singular-point case: {missing}"


def _float_leaves(tree):
    leaves = jax.tree_util.tree_leaves(tree)
    return tuple(
        jnp.asarray(x) for x in leaves if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)
    )


PARAMS = [(name, i) for name in sorted(CASES) for i in range(len(CASES[name]))]


@pytest.mark.parametrize(("name", "i"), PARAMS, ids=[f"{n}-{i}" for n, i in PARAMS])
def test_finite_values_and_derivatives_at_singular_points(name, i):
    case = CASES[name][i]
    x = jnp.asarray(case.x, float)
    out = case.f(x)
    for v in jax.tree_util.tree_leaves(out):
        v = np.asarray(v)
        if np.issubdtype(v.dtype, np.floating):
            assert not np.any(np.isnan(v)), (name, v)
            if not case.unbounded:
                assert np.all(np.isfinite(v)), (name, v)
    if not case.differentiable:
        return
    f = lambda x_: _float_leaves(case.f(x_))  # noqa: E731
    modes = (jax.jacfwd, jax.jacrev) if case.reverse else (jax.jacfwd,)
    derivatives = jax.jit(lambda x_: [mode(f)(x_) for mode in modes])(x)  # one compile
    for mode, d in zip(modes, derivatives, strict=True):
        for leaf in jax.tree_util.tree_leaves(d):
            assert np.all(np.isfinite(np.asarray(leaf))), (name, mode.__name__, leaf)
