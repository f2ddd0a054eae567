"""Inertial parameters, the torque regressor and base parameters against Pinocchio;
the log-Cholesky parameterisation; excitation design.

Pinocchio's ``computeJointTorqueRegressor`` on the same URDF text is the reference:
its joint frames are the child link frames of the URDF joints, as rbx's body
frames are, and it merges fixed-joint links into their parent joint's body as
rbx does, so its columns of joint j (found by name) equal rbx's columns of the
body moved by j. ``Inertia.toDynamicParameters`` gives the same order of π.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin  # the test extra installs it; never skipped
import pytest
from _identification_models import N_STATES, basis, robot, urdf_text
from _robot_models import MASSLESS_FRAME, UNSEEN, random_states

import rbx.robots as rr
from rbx.identification import FourierCoefficients
from rbx.robots._inertial import body_from_inertial, inertial_from_body
from rbx.robots._tree import LinkSpec, check_inertia

NAMES = ["ur5", "panda_arm", "double_pendulum"]
TOL = 1e-10


def _rigid(params):
    z = jnp.zeros_like(params.damping)
    return params.replace(damping=z, friction=z, armature=z)


@pytest.fixture(scope="module", params=NAMES)
def compared(request):
    """(robot, Pinocchio model, states, rbx's stacked Y (T, n, P), Pinocchio's Y and τ)."""
    name = request.param
    rob = robot(name)
    model = pin.buildModelFromXML(urdf_text(name))
    assert model.nv == rob.n_q
    data = model.createData()
    q, qd, qdd = random_states(rob, N_STATES, seed=3)
    iv = [model.joints[model.getJointId(n)].idx_v for n in rob.joint_names]
    cols = [
        c
        for j in rob.moving_joint_names
        for c in range(10 * (model.getJointId(j) - 1), 10 * model.getJointId(j))
    ]
    Y_pin, tau_pin = [], []
    for x, xd, xdd in zip(q, qd, qdd, strict=True):  # rbx's order is Pinocchio's for these
        Y_pin.append(pin.computeJointTorqueRegressor(model, data, x, xd, xdd)[np.ix_(iv, cols)])
        tau_pin.append(pin.rnea(model, data, x, xd, xdd)[iv])
    Y = np.asarray(rr.stacked_regressor(rob, rob.params, q, qd, qdd)).reshape(N_STATES, rob.n_q, -1)
    return name, rob, model, (q, qd, qdd), Y, np.stack(Y_pin), np.stack(tau_pin)


def test_inertial_parameters_match_pinocchio(compared):
    name, rob, model, *_ = compared
    pi = np.asarray(rr.inertial_parameters(rob, rob.params))
    ref = np.stack(
        [model.inertias[model.getJointId(j)].toDynamicParameters() for j in rob.moving_joint_names]
    )
    assert np.abs(pi - ref).max() <= 1e-12, name
    # back to params (each body on its first link) and again: same π, same dynamics
    P2 = rr.with_inertial_parameters(rob, rob.params, pi, rr.joint_parameters(rob.params))
    assert np.abs(np.asarray(rr.inertial_parameters(rob, P2)) - pi).max() <= 1e-12
    theta = rr.parameter_vector(rob, rob.params)
    P3 = rr.params_from_vector(rob, rob.params, theta)
    assert np.abs(np.asarray(rr.parameter_vector(rob, P3) - theta)).max() <= 1e-12


def test_regressor_matches_pinocchio(compared):
    """Column for column, and Y θ = Pinocchio's rnea (no joint terms)."""
    name, rob, _, _, Y, Y_pin, tau_pin = compared
    nb = len(rob.bodies) - 1
    scale = max(1.0, np.abs(Y_pin).max())
    assert np.abs(Y[..., : 10 * nb] - Y_pin).max() <= TOL * scale, name
    theta = np.asarray(rr.parameter_vector(rob, _rigid(rob.params)))
    err = np.abs(Y @ theta - tau_pin).max()
    assert err <= TOL * max(1.0, np.abs(tau_pin).max()), (name, err)


def test_regressor_joint_terms_match_rnea(compared):
    """With damping, Coulomb friction and armature: Y θ = rnea + d q̇ + f sign q̇."""
    name, rob, _, (q, qd, qdd), Y, _, tau_pin = compared
    n = rob.n_q
    rng = np.random.default_rng(1)
    d, f, a = (jnp.asarray(rng.uniform(0.1, 1.0, n)) for _ in range(3))
    P = rob.params.replace(damping=d, friction=f, armature=a)
    theta = np.asarray(rr.parameter_vector(rob, P))
    ref = tau_pin + np.asarray(d) * qd + np.asarray(f) * np.sign(qd) + np.asarray(a) * qdd
    assert np.abs(Y @ theta - ref).max() <= TOL * max(1.0, np.abs(ref).max()), name
    one = rr.motor_torque(rob, P, q[0], qd[0], qdd[0])
    assert np.abs(np.asarray(one) - ref[0]).max() <= TOL * max(1.0, np.abs(ref).max())


def test_base_parameters_rank_and_map(compared):
    """Rank of the inertial columns = rank of Pinocchio's stacked regressor; Y θ = Y_b K θ
    at states the base map never saw, for random θ."""
    name, rob, _, _, Y, Y_pin, _ = compared
    bp = basis(name)
    nb = len(rob.bodies) - 1
    W_pin = Y_pin.reshape(-1, Y_pin.shape[-1])
    rank_pin = int(np.linalg.matrix_rank(W_pin))  # SVD, tolerance σ_max · N · eps
    inertial_rank = int(np.sum(bp.independent < 10 * nb))
    assert inertial_rank == rank_pin, (name, inertial_rank, rank_pin)
    assert bp.K.shape == (bp.rank, 13 * nb)
    theta = np.random.default_rng(2).normal(size=(5, bp.K.shape[1]))
    W = Y.reshape(-1, Y.shape[-1])
    lhs = W @ theta.T
    rhs = np.asarray(bp.base_regressor(W)) @ np.asarray(bp.base(theta)).T
    assert np.abs(lhs - rhs).max() <= 1e-9 * np.abs(lhs).max(), name
    assert len(bp.base_names) == bp.rank and all(bp.base_names)


def test_base_parameters_named_by_physics():
    """The double pendulum (two parallel x-axis joints 0.1 m apart, gravity along −z)."""
    bp = basis("double_pendulum")
    names = set(bp.base_names)
    # the second link's mass acts on the first joint at the joint offset l1 = 0.1 m
    assert "hz[link1] + 0.1·m[link2]" in names
    assert "Ixx[link1] + 0.01·m[link2] + armature[joint1]" in names
    assert "m[link1]" in bp.unidentifiable and "Izz[link2]" in bp.unidentifiable
    # (Ixx, hy, hz) per link, m[link2] regrouped as above; damping and friction per joint;
    # armature[joint1] regrouped with Ixx[link1], armature[joint2] alone
    assert bp.rank == 11


def _random_valid_inertial(rng, n):
    m = rng.uniform(0.1, 5.0, n)
    c = rng.normal(0, 0.2, (n, 3))
    out = []
    for k in range(n):
        p = np.sort(rng.uniform(0.01, 1.0, 3))
        p[2] = min(p[2], 0.98 * (p[0] + p[1]))
        Rq = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        Ic = Rq @ np.diag(p) @ Rq.T
        I = Ic + m[k] * (c[k] @ c[k] * np.eye(3) - np.outer(c[k], c[k]))
        out.append(np.asarray(inertial_from_body(m[k], m[k] * c[k], I)))
    return np.stack(out)


def test_log_cholesky_round_trip_and_validity():
    rng = np.random.default_rng(0)
    pi = _random_valid_inertial(rng, 200)
    assert rr.is_physically_consistent(pi).all()
    z = rr.log_cholesky_from_inertial(jnp.asarray(pi))
    back = np.asarray(rr.inertial_from_log_cholesky(z))
    assert np.abs(back - pi).max() <= 1e-12 * np.abs(pi).max()
    # any unconstrained z gives m > 0 and a valid inertia about the CoM
    zs = rng.normal(0, 1.5, (500, 10))
    m, h, I = (np.asarray(x) for x in body_from_inertial(rr.inertial_from_log_cholesky(zs)))
    assert np.all(m > 0)
    for mk, hk, Ik in zip(m, h, I, strict=True):
        c = hk / mk
        Ic = Ik - mk * (c @ c * np.eye(3) - np.outer(c, c))
        check_inertia(LinkSpec("z", float(mk), c, Ic), tol=1e-7)
    # a violated triangle inequality is not consistent (and has no log-Cholesky point)
    bad = pi[:1].copy()
    bad[0, 4:] = [1.0, 0.0, 1.0, 0.0, 0.0, 3.0]  # I = diag(1, 1, 3) about the origin
    bad[0, 1:4] = 0.0
    assert not rr.is_physically_consistent(bad).any()
    assert np.isnan(np.asarray(rr.log_cholesky_from_inertial(jnp.asarray(bad)))).any()


def test_excitation_design_beats_its_start_within_limits():
    """Double pendulum with explicit limits: log det grows, every limit holds."""
    rob = robot("double_pendulum")
    bp = basis("double_pendulum")
    n, K = rob.n_q, 3
    rng = np.random.default_rng(0)
    c0 = FourierCoefficients(
        jnp.zeros(n),
        jnp.asarray(rng.normal(0, 0.2, (n, K))),
        jnp.asarray(rng.normal(0, 0.2, (n, K))),
    )
    kw = dict(
        base_frequency=0.25,
        n_samples=60,
        q_limits=np.array([[-2.0, 2.0], [-1.5, 1.5]]),
        qd_max=np.array([4.0, 4.0]),
        tau_max=np.array([1.0, 0.5]),
    )
    s0 = rr.excitation_score(rob, rob.params, bp, c0, **kw)
    c, hist = rr.design_robot_excitation(
        rob, rob.params, bp, c0, steps=150, learning_rate=0.05, **kw
    )
    s1 = rr.excitation_score(rob, rob.params, bp, c, **kw)
    assert float(s0.max_violation) == 0.0
    assert float(s1.max_violation) == 0.0
    assert float(s1.logdet) > float(s0.logdet) + 5.0, (float(s0.logdet), float(s1.logdet))
    assert np.all(np.isfinite(np.asarray(hist)))
    with pytest.raises(ValueError, match="qd_max"):
        rr.excitation_score(
            rob,
            rob.params,
            bp,
            c0,
            base_frequency=0.25,
            n_samples=10,
            q_limits=kw["q_limits"],
            tau_max=kw["tau_max"],
        )


def test_vmap_and_grad_of_the_regressor():
    rob = robot("double_pendulum")
    q, qd, qdd = (jnp.asarray(x) for x in random_states(rob, 3, seed=0))
    Y = jax.vmap(lambda a, b, c: rr.torque_regressor(rob, rob.params, a, b, c))(q, qd, qdd)
    assert Y.shape == (3, 2, 26)
    # ∂(Y θ)/∂q̈ = M (the mass matrix from CRBA)
    theta = rr.parameter_vector(rob, rob.params)
    M = jax.jacfwd(lambda a: rr.torque_regressor(rob, rob.params, q[0], qd[0], a) @ theta)(qdd[0])
    assert np.abs(np.asarray(M - rr.crba(rob, rob.params, q[0]))).max() <= 1e-12


@pytest.mark.parametrize("name", ["skew_chain", "branched_mimic"])
def test_regressor_on_prismatic_continuous_and_mimic_joints(name):
    """Skewed axes, a prismatic joint, a continuous joint, fixed joints in the chain, a
    mimic joint (multiplier −1.5, offset 0.2): Y θ = rnea + Eᵀ(d θ̇ + f sign θ̇) with
    joint terms, rnea being checked against Pinocchio in test_vs_pinocchio.py."""
    rob = rr.load_urdf(UNSEEN[name])
    q, qd, qdd = random_states(rob, 8, seed=4)
    rng = np.random.default_rng(0)
    nm = len(rob.bodies) - 1
    d, f, a = (jnp.asarray(rng.uniform(0.1, 1.0, nm)) for _ in range(3))
    P = rob.params.replace(damping=d, friction=f, armature=a)
    Y = np.asarray(rr.stacked_regressor(rob, P, q, qd, qdd)).reshape(8, rob.n_q, -1)
    theta = np.asarray(rr.parameter_vector(rob, P))
    E = rob.mimic_matrix()
    rate = qd @ E.T
    ref = np.asarray(jax.vmap(lambda *x: rr.rnea(rob, P, *x))(q, qd, qdd))
    ref = ref + (np.asarray(d) * rate + np.asarray(f) * np.sign(rate)) @ E
    assert np.abs(Y @ theta - ref).max() <= TOL * max(1.0, np.abs(ref).max()), name


def test_a_massless_body_is_consistent_and_has_a_finite_log_cholesky_start():
    """A link without <inertial> between two joints makes a massless body (π = 0):
    physically consistent; its log-Cholesky point is the finite floor (a 1e-12 kg
    body), with finite derivatives, and the other bodies still round-trip."""
    from rbx.robots._inertial import MASSLESS_FLOOR

    text = MASSLESS_FRAME
    rob = rr.load_urdf(text)
    pi = np.asarray(rr.inertial_parameters(rob, rob.params))
    assert not np.any(pi[1]) and np.all(pi[[0, 2], 0] > 0)
    assert rr.is_physically_consistent(pi).all()
    z = rr.log_cholesky_from_inertial(jnp.asarray(pi))
    assert np.all(np.isfinite(np.asarray(z)))
    np.testing.assert_allclose(z[1], [0.5 * np.log(MASSLESS_FLOOR)] + [0.0] * 9, atol=1e-12)
    back = np.asarray(rr.inertial_from_log_cholesky(z))
    np.testing.assert_allclose(back[[0, 2]], pi[[0, 2]], rtol=1e-12, atol=1e-14)
    # the floor: m = 1e-12 kg, h = 0, I = 2e-12 𝟙 about the origin
    np.testing.assert_allclose(back[1], [1e-12, 0, 0, 0, 2e-12, 0, 2e-12, 0, 0, 2e-12], atol=1e-24)
    assert rr.is_physically_consistent(back).all()
    Jz = jax.jacfwd(rr.log_cholesky_from_inertial)(jnp.asarray(pi))
    assert np.all(np.isfinite(np.asarray(Jz)))
    g = jax.grad(lambda p: jnp.sum(rr.log_cholesky_from_inertial(p) ** 2))(jnp.asarray(pi))
    assert np.all(np.isfinite(np.asarray(g)))
    # and the consistent fit's start is finite
    from rbx.robots._inertial_fit import consistent_start

    z0, w0, _ = consistent_start(rob, rob.params)
    assert np.all(np.isfinite(np.asarray(z0))) and np.all(np.isfinite(np.asarray(w0)))


def test_zero_inertial_parameters_are_consistent_and_not_nan_in_log_cholesky():
    pi = np.zeros((2, 10))
    pi[0] = _random_valid_inertial(np.random.default_rng(1), 1)[0]
    assert rr.is_physically_consistent(pi).tolist() == [True, True]
    z = np.asarray(rr.log_cholesky_from_inertial(jnp.asarray(pi)))
    assert np.all(np.isfinite(z))
    # a mass-0 body with inertia is still inconsistent, and has no log-Cholesky point
    bad = np.zeros((1, 10))
    bad[0, 4] = bad[0, 6] = bad[0, 9] = 1.0
    assert not rr.is_physically_consistent(bad).any()
    assert np.isnan(np.asarray(rr.log_cholesky_from_inertial(jnp.asarray(bad)))).any()


def test_joint_springs_are_known_torques_outside_theta():
    """With springs k (θ − θ_s): motor_torque is the robot's inverse dynamics (springs,
    damping and friction included), and the regressor gives it less the springs' torque,
    which the fit subtracts (a sprung robot's torques are fitted exactly)."""
    import rbx

    rob = robot("double_pendulum")
    rng = np.random.default_rng(5)
    n = rob.n_q
    P = rob.params.replace(
        stiffness=jnp.asarray(rng.uniform(1.0, 5.0, n)),
        spring_reference=jnp.asarray(rng.uniform(-0.5, 0.5, n)),
        damping=jnp.asarray(rng.uniform(0.1, 1.0, n)),
    )
    q, qd, qdd = (jnp.asarray(x) for x in random_states(rob, 40, seed=6))
    tau = jax.vmap(lambda a, b, c: rr.motor_torque(rob, P, a, b, c))(q, qd, qdd)
    inv = jax.vmap(lambda a, b, c: rbx.inverse_dynamics(rob.system, P, a, b, c))(q, qd, qdd)
    np.testing.assert_allclose(tau, inv, rtol=1e-12, atol=1e-12)
    spring = np.asarray(P.stiffness) * (np.asarray(q) - np.asarray(P.spring_reference))
    Y = jax.vmap(lambda a, b, c: rr.torque_regressor(rob, P, a, b, c))(q, qd, qdd)
    np.testing.assert_allclose(
        np.einsum("tnp,p->tn", Y, rr.parameter_vector(rob, P)) + spring, tau, atol=1e-12
    )
    fit = rr.fit_inertial_parameters(rob, basis("double_pendulum"), q, qd, qdd, tau, prior=P)
    assert float(fit.rms_ls) < 1e-10
