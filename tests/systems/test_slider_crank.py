"""The slider-crank: closed forms vs the generic closed-chain helper (autodiff + Newton) and FD."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from rbx import kinematics as closed_chain
from rbx.systems import slider_crank as sc

P = sc.Params(l1=1.0, l2=0.6)
Q1 = np.linspace(-3.0, 3.0, 41)
Q1 = Q1[np.abs(np.sin(Q1)) > 1e-3]


@jax.jit
def _closed_chain_quantities(q1):
    q3 = sc.inverse_position(P, q1)
    q = jnp.stack([q1, q3])
    fixed_q1 = sc.solve_position(P, jnp.stack([q1, 1.0]), free=(1,))
    guess = jnp.stack([q1 + 0.05 * jnp.sign(q1), q3])
    fixed_q3 = sc.solve_position(P, guess, free=(0,))
    return dict(
        q3=q3,
        phi=sc.constraint(P, q)[0],
        ratio=sc.velocity_ratio(P, q1),
        ratio_ad=sc.velocity_ratio_autodiff(P, q),
        torque=sc.joint_torque(P, q1, 10.0),
        torque_ad=sc.joint_torque_autodiff(P, q, 10.0),
        dq3_dq1=jax.grad(sc.inverse_position, argnums=1)(P, q1),
        proj_q3=fixed_q1.q[1],
        proj_ok=fixed_q1.converged,
        proj_q1=fixed_q3.q[0],
        proj_ok1=fixed_q3.converged,
        det=closed_chain.constraint_singularity(
            lambda q_: sc.constraint(P, q_), q, independent=(0,)
        ),
    )


@functools.cache
def _out():
    """The closed-chain quantities at every Q1, computed once per process when a test asks."""
    return {k: np.asarray(v) for k, v in jax.vmap(_closed_chain_quantities)(Q1).items()}


def test_constraint_and_position_maps():
    out = _out()
    np.testing.assert_allclose(out["phi"], 0.0, atol=1e-14)
    np.testing.assert_allclose(out["q3"] ** 2, 1.0 + 0.36 - 1.2 * np.cos(Q1), atol=1e-14)
    q1_pos, ok = jax.vmap(lambda q3: sc.forward_position(P, q3))(out["q3"])
    q1_neg, _ = jax.vmap(lambda q3: sc.forward_position(P, q3, branch=-1))(out["q3"])
    assert np.all(ok)
    # the two branches are ±q1: B above or below the line AC
    np.testing.assert_allclose(np.where(Q1 > 0, q1_pos, q1_neg), Q1, atol=1e-9)
    _, ok = sc.forward_position(P, jnp.array([0.3, 1.7]))  # outside [l1 − l2, l1 + l2]
    assert not np.asarray(ok).any()
    np.testing.assert_allclose(sc.inverse_position(P, 0.3, branch=-1), -sc.inverse_position(P, 0.3))
    # geometry: |AC| = l1, |AB| = l2, |BC| = q3
    A, B, C = np.asarray(sc.points(P, 1.1))
    np.testing.assert_allclose(
        [np.linalg.norm(C - A), np.linalg.norm(B - A), np.linalg.norm(C - B)],
        [1.0, 0.6, float(sc.inverse_position(P, 1.1))],
        atol=1e-15,
    )


def test_newton_projection_recovers_closed_forms():
    out = _out()
    assert out["proj_ok"].all() and out["proj_ok1"].all()
    np.testing.assert_allclose(out["proj_q3"], out["q3"], atol=1e-12)
    np.testing.assert_allclose(out["proj_q1"], Q1, atol=1e-10)


def test_velocity_ratio_and_torque_closed_form_vs_autodiff_vs_fd():
    out = _out()
    closed = 1.0 * 0.6 * np.sin(Q1) / out["q3"]
    np.testing.assert_allclose(out["ratio"], closed, atol=1e-14)
    np.testing.assert_allclose(out["ratio_ad"], closed, atol=1e-13)
    np.testing.assert_allclose(out["dq3_dq1"], closed, atol=1e-13)
    eps = 1e-6
    fd = (
        np.asarray(sc.inverse_position(P, Q1 + eps)) - np.asarray(sc.inverse_position(P, Q1 - eps))
    ) / (2 * eps)
    np.testing.assert_allclose(out["ratio"], fd, atol=1e-8)
    # virtual work: τ1 = f dq3/dq1
    np.testing.assert_allclose(out["torque"], 10.0 * closed, atol=1e-13)
    np.testing.assert_allclose(out["torque_ad"], 10.0 * closed, atol=1e-12)
    # the constraint Jacobian ∂φ/∂q3 = 2 q3 is regular away from q3 = 0
    np.testing.assert_allclose(out["det"], 2 * out["q3"], atol=1e-13)


def test_speed_limit_and_singularities():
    out = _out()
    v = 0.25
    speed = np.asarray(jax.vmap(lambda q: sc.max_crank_speed(P, q, v))(Q1))
    np.testing.assert_allclose(speed, v * out["q3"] / (0.6 * np.abs(np.sin(Q1))), rtol=1e-14)
    np.testing.assert_allclose(sc.crank_speed(P, 1.0, -v), -float(sc.max_crank_speed(P, 1.0, v)))
    q_sing = np.array([0.0, np.pi, -np.pi, 1e-4, 2.0])
    sing = np.asarray(sc.is_singular(P, q_sing, margin=1e-3))
    np.testing.assert_array_equal(sing, [True, True, True, True, False])
    s = np.asarray(sc.max_crank_speed(P, q_sing, v, margin=1e-3))
    assert np.all(np.isinf(s[:4])) and np.isfinite(s[4])
    t = np.asarray(sc.joint_torque(P, np.array([0.0, np.pi]), 10.0))
    np.testing.assert_allclose(t, 0.0, atol=1e-14)  # no torque transmitted at the singularity
    # l1 = l2: q3 = 0 at q1 = 0 is handled without NaN
    eq = sc.Params(l1=0.5, l2=0.5)
    assert np.isfinite(np.asarray(sc.velocity_ratio(eq, 0.0)))
    assert np.isfinite(np.asarray(jax.grad(lambda q: sc.velocity_ratio(eq, q))(0.3)))


def test_float32_and_params_grad():
    q1 = jnp.float32(0.7)
    assert sc.velocity_ratio(P, q1).dtype == jnp.float32
    assert sc.joint_torque(P, q1, jnp.float32(2.0)).dtype == jnp.float32
    g = jax.grad(lambda p: sc.velocity_ratio(p, 0.7))(P)  # params are a pytree
    eps = 1e-6
    fd = (
        sc.velocity_ratio(P.replace(l2=0.6 + eps), 0.7)
        - sc.velocity_ratio(P.replace(l2=0.6 - eps), 0.7)
    ) / (2 * eps)
    np.testing.assert_allclose(g.l2, fd, atol=1e-8)
