"""Friction laws vs closed forms, smooth limits, gradients, and with_friction systems."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum, planar_2r

QD = np.array([-3.0, -0.5, -0.01, 0.0, 0.01, 0.5, 3.0])


def test_closed_forms():
    np.testing.assert_allclose(rbx.actuation.viscous_friction(QD, 0.3), 0.3 * QD)
    np.testing.assert_allclose(rbx.actuation.coulomb_friction(QD, 0.2), 0.2 * np.sign(QD))
    np.testing.assert_allclose(
        rbx.actuation.coulomb_friction(QD, 0.2, velocity_scale=0.1),
        0.2 * np.tanh(QD / 0.1),
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        rbx.actuation.coulomb_friction(QD, 0.2, velocity_scale=0.1, smoothing="atan"),
        0.2 * 2 / np.pi * np.arctan(QD / 0.1),
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        rbx.actuation.atan_friction(QD, 0.1839), 0.1839 * np.arctan(100 * QD)
    )
    Fc, Fs, vs, b = 0.2, 0.5, 0.3, 0.05
    ref = (Fc + (Fs - Fc) * np.exp(-((QD / vs) ** 2))) * np.sign(QD) + b * QD
    np.testing.assert_allclose(rbx.actuation.stribeck_friction(QD, Fc, Fs, vs, b), ref, rtol=1e-14)
    # the DFKI regression form is the normalised atan law at level F π/2
    np.testing.assert_allclose(
        rbx.actuation.atan_friction(QD, 0.18, gain=100.0),
        rbx.actuation.coulomb_friction(QD, 0.18 * np.pi / 2, velocity_scale=0.01, smoothing="atan"),
        rtol=1e-14,
    )


@pytest.mark.parametrize("smoothing", rbx.actuation._friction.SMOOTHINGS)
def test_smooth_tends_to_exact(smoothing):
    qd = np.array([-2.0, -0.3, 0.3, 2.0])
    errs = [
        float(
            jnp.max(
                jnp.abs(
                    rbx.actuation.smooth_sign(qd, velocity_scale=s, smoothing=smoothing)
                    - np.sign(qd)
                )
            )
        )
        for s in (1e-1, 1e-2, 1e-3, 1e-4)
    ]
    assert errs[0] > 0 and all(b <= a for a, b in zip(errs[:-1], errs[1:], strict=True))
    assert errs[1] < errs[0]
    assert errs[-1] < (1e-3 if smoothing == "atan" else 1e-12)
    # the Stribeck law too
    exact = rbx.actuation.stribeck_friction(qd, 0.2, 0.5, 0.3)
    smooth = rbx.actuation.stribeck_friction(
        qd, 0.2, 0.5, 0.3, velocity_scale=1e-5, smoothing=smoothing
    )
    np.testing.assert_allclose(smooth, exact, atol=1e-4)


def test_gradients_finite_and_match_closed_form():
    for smoothing in rbx.actuation._friction.SMOOTHINGS:
        f = lambda v, s=smoothing: rbx.actuation.stribeck_friction(
            v, 0.2, 0.5, 0.3, 0.05, velocity_scale=0.02, smoothing=s
        )
        g = jax.vmap(jax.grad(f))(jnp.asarray(QD))
        assert np.all(np.isfinite(g))
    # d/dq̇ of F tanh(q̇/v) at 0 is F/v; of F atan(k q̇) is F k
    assert float(
        jax.grad(lambda v: rbx.actuation.coulomb_friction(v, 0.2, velocity_scale=0.05))(0.0)
    ) == pytest.approx(4.0)
    assert float(jax.grad(lambda v: rbx.actuation.atan_friction(v, 0.2))(0.0)) == pytest.approx(
        20.0
    )
    # gradient in the scale (traced) is finite too, also at scale 0 (exact branch)
    gs = jax.grad(
        lambda s: jnp.sum(rbx.actuation.coulomb_friction(jnp.asarray(QD), 0.2, velocity_scale=s))
    )
    assert np.isfinite(gs(0.05)) and np.isfinite(gs(0.0))


def test_dtype_kept_float32():
    qd = jnp.asarray(QD, jnp.float32)
    for smoothing in rbx.actuation._friction.SMOOTHINGS:
        assert (
            rbx.actuation.coulomb_friction(qd, 0.2, velocity_scale=0.1, smoothing=smoothing).dtype
            == jnp.float32
        )
    assert (
        rbx.actuation.joint_friction(
            rbx.actuation.FrictionParams(viscous=0.1, coulomb=0.2), qd
        ).dtype
        == jnp.float32
    )


def test_joint_friction_params():
    fp = rbx.actuation.FrictionParams(viscous=0.1, coulomb=0.2)
    np.testing.assert_allclose(rbx.actuation.joint_friction(fp, QD), 0.1 * QD + 0.2 * np.sign(QD))
    fp = rbx.actuation.FrictionParams(viscous=0.1, coulomb=0.2, static=0.4, stribeck_velocity=0.2)
    np.testing.assert_allclose(
        rbx.actuation.joint_friction(fp, QD),
        rbx.actuation.stribeck_friction(QD, 0.2, 0.4, 0.2, 0.1),
    )


def test_with_friction_adds_to_generalized_force_per_joint():
    sys_f = rbx.actuation.with_friction(planar_2r.system)
    base = planar_2r.Params(damping=(0.05, 0.0))
    fp = rbx.actuation.FrictionParams(
        viscous=jnp.array([0.1, 0.3]), coulomb=jnp.array([0.2, 0.0]), velocity_scale=0.01
    )
    q, qd = jnp.array([0.1, 0.2]), jnp.array([0.4, -1.5])
    Q = rbx.generalized_force(sys_f, rbx.actuation.WithFriction(base, fp), q, qd)
    ref = (
        -np.array([0.05, 0.0]) * qd
        - np.array([0.1, 0.3]) * qd
        - np.array([0.2, 0.0]) * np.tanh(qd / 0.01)
    )
    np.testing.assert_allclose(Q, ref, rtol=1e-13)
    # M, G unchanged
    np.testing.assert_allclose(
        rbx.mass_matrix(sys_f, rbx.actuation.WithFriction(base, fp), q),
        rbx.mass_matrix(planar_2r.system, base, q),
    )
    np.testing.assert_allclose(
        rbx.gravity_vector(sys_f, rbx.actuation.WithFriction(base, fp), q),
        rbx.gravity_vector(planar_2r.system, base, q),
    )
    # a different law per joint: atan on joint 1, Stribeck on joint 2
    law = lambda fp_, v: jnp.stack(
        [
            rbx.actuation.atan_friction(v[0], fp_[0]),
            rbx.actuation.stribeck_friction(v[1], 0.1, fp_[1], 0.2),
        ]
    )
    sys_g = rbx.actuation.with_friction(planar_2r.system, law)
    Qg = rbx.generalized_force(
        sys_g, rbx.actuation.WithFriction(planar_2r.Params(), (0.18, 0.3)), q, qd
    )
    np.testing.assert_allclose(
        Qg, [-0.18 * np.arctan(40.0), -(0.1 + 0.2 * np.exp(-((1.5 / 0.2) ** 2))) * -1]
    )


def test_friction_dissipates_energy_and_matches_closed_form_fd():
    law = functools.partial(rbx.actuation.joint_friction, smoothing="atan")
    sys_f = rbx.actuation.with_friction(pendulum.system, law)
    assert sys_f == rbx.actuation.with_friction(pendulum.system, law)
    base = pendulum.Params(mass=0.6, length=0.45)
    fp = rbx.actuation.FrictionParams(viscous=0.05, coulomb=0.1, velocity_scale=0.01)
    params = rbx.actuation.WithFriction(base, fp)
    q, qd = jnp.array([0.4]), jnp.array([0.9])
    qdd = rbx.forward_dynamics(sys_f, params, q, qd, jnp.array([0.0]))
    J = 0.6 * 0.45**2
    ref = (
        -0.05 * 0.9 - 0.1 * 2 / math.pi * math.atan(90.0) - 0.6 * 9.81 * 0.45 * math.sin(0.4)
    ) / J
    np.testing.assert_allclose(qdd, [ref], rtol=1e-12)
    tr = rbx.simulate(sys_f, params, q, qd, dt=1e-3, steps=3000, save_every=10)
    E = jax.vmap(lambda a, b: rbx.total_energy(sys_f, params, a, b))(tr.q, tr.qd)
    assert np.all(np.diff(np.asarray(E)) <= 1e-12)
    assert float(E[-1]) < 0.5 * float(E[0])


def test_with_friction_keeps_a_robots_route_and_its_manifold():
    # the friction torque enters the robot's recursive forward and inverse dynamics as an
    # applied torque: the same q̈ as the Lagrangian path of the same energies and forces
    import pathlib

    import rbx.robots as rr

    data = pathlib.Path(__file__).resolve().parents[2] / "data" / "robots"
    robot = rr.load_urdf(data / "double_pendulum" / "double_pendulum_simple.urdf")
    fp = rbx.actuation.FrictionParams(viscous=jnp.array([0.3, 0.2]), coulomb=0.1)
    sys_f = rbx.actuation.with_friction(robot.system)
    p = rbx.actuation.WithFriction(base=robot.params, friction=fp)
    assert sys_f.forward_dynamics is not None and sys_f.inverse_dynamics is not None
    q, qd, tau = jnp.array([0.3, -0.8]), jnp.array([1.2, -0.4]), jnp.array([0.5, -0.2])
    a = rbx.forward_dynamics(sys_f, p, q, qd, tau)
    b = rbx.forward_dynamics(sys_f.without_shortcuts(), p, q, qd, tau)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rbx.inverse_dynamics(sys_f, p, q, qd, a), tau, atol=1e-12)
    ball = rr.load_urdf(
        '<robot name="b"><link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" '
        'ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>',
        floating_base=True,
    )
    floating = rbx.actuation.with_friction(ball.system)
    assert floating.configuration_space == ball.system.configuration_space
    with pytest.raises(ValueError, match="has a configuration manifold"):
        rbx.actuation.with_rotor_inertia(ball.system)
