"""Floating-base robots against Pinocchio's free-flyer, and the group they live on.

Pinocchio (``buildModelFromXML(text, JointModelFreeFlyer())`` on the same URDF text) is
the independent reference at 1,000 random states per robot: M (crba), the bias force and
gravity (rnea), inverse dynamics (rnea), forward dynamics (aba), every link's pose and
body Jacobian, the centre of mass, its Jacobian, the centroidal momentum matrix and the
total mass, on the robot's default route (unrolled on the UR5, looped on the larger
trees; both routes on a small branched tree). The configuration layout is Pinocchio's,
so arrays pass unchanged. The autodiff Lagrangian in the chart q ⊕ δ
(``robot.system.without_shortcuts()``) is checked against the same reference;
``integrate``/``difference`` against ``pin.integrate`` and ``pin.difference``; gradients
against central differences on the group; the shared structural properties (SPD M,
Ṁ − 2C skew, energy balance, vmap, float32) run on the floating Solo-12 in
tests/systems/test_structure.py; and a free body's rollout conserves energy and momentum.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin  # the test extra installs it; never skipped
import pytest
from _robot_models import SHIPPED, joint, link, random_chain, urdf

import rbx
import rbx.robots as rr
from rbx.kinematics import free_flyer_difference, free_flyer_integrate

N_STATES = 1000
TOL = 1e-10

CHAIN30 = random_chain(30, seed=30).replace('<link name="base"/>', link("base", 2.0), 1)
CASES = {
    "solo12": lambda: SHIPPED["solo12"].read_text(),
    "ur5": lambda: SHIPPED["ur5"].read_text(),
    "chain30": lambda: CHAIN30,  # unseen: 30 random axes, prismatic joints mid-chain
}
# The autodiff route's compile grows as n³ (docs/robots.md): M and G on Solo-12 and the
# UR5, G on the 30-link chain; its bias, inverse and forward dynamics against the recursive
# route on a small branched tree below.
LAGRANGIAN_KEYS = {"solo12": ("M", "G"), "ur5": ("M", "G"), "chain30": ("G",)}
FREE_BOX = """<robot name="box"><link name="box"><inertial><origin xyz="0.05 -0.02 0.01"
 rpy="0 0 0"/><mass value="2.0"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0"
 izz="0.3"/></inertial></link></robot>"""


def _free_flyer_model():
    m = pin.Model()
    m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    return m


def _random_quaternions(rng, n):
    Q = rng.normal(size=(n, 4))
    return Q / np.linalg.norm(Q, axis=1, keepdims=True)


def test_integrate_and_difference_match_pinocchio():
    """q ⊕ v and q₁ ⊖ q₀ at 300 random poses, small and large twists and rotations of
    exactly π, against pin.integrate / pin.difference (quaternions compared up to sign,
    which is free at π)."""
    m = _free_flyer_model()
    rng = np.random.default_rng(0)
    n = 300
    q0 = np.c_[rng.normal(size=(n, 3)), _random_quaternions(rng, n)]
    v = rng.normal(size=(n, 6)) * np.where(np.arange(n) % 2, 3.0, 1e-6)[:, None]
    v[::5, 3:] *= np.pi / np.linalg.norm(v[::5, 3:], axis=1, keepdims=True)  # |ω| = π
    v[1::7, 3:] = 0.0  # pure translation
    ours = np.asarray(jax.vmap(free_flyer_integrate)(q0, v))
    ref = np.stack([pin.integrate(m, a, b) for a, b in zip(q0, v, strict=True)])
    sign = np.sign(np.sum(ours[:, 3:] * ref[:, 3:], axis=1, keepdims=True))
    np.testing.assert_allclose(ours[:, :3], ref[:, :3], atol=1e-12)
    np.testing.assert_allclose(sign * ours[:, 3:], ref[:, 3:], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ours[:, 3:], axis=1), 1.0, atol=1e-15)
    d = np.asarray(jax.vmap(free_flyer_difference)(q0, ref))
    d_ref = np.stack([pin.difference(m, a, b) for a, b in zip(q0, ref, strict=True)])
    not_pi = np.abs(np.linalg.norm(d_ref[:, 3:], axis=1) - np.pi) > 1e-9  # ±ω both logs there
    np.testing.assert_allclose(d[not_pi], d_ref[not_pi], atol=1e-12)
    # at π both ±ω are logarithms: ours must lead back to the same pose
    back = np.asarray(jax.vmap(free_flyer_integrate)(q0[~not_pi], d[~not_pi]))
    sign = np.sign(np.sum(back[:, 3:] * ref[~not_pi, 3:], axis=1, keepdims=True))
    np.testing.assert_allclose(back[:, :3], ref[~not_pi, :3], atol=1e-12)
    np.testing.assert_allclose(sign * back[:, 3:], ref[~not_pi, 3:], atol=1e-12)


# compiled once, shared by every angle below
_GROUP_OPERATIONS = {
    f.__name__: (jax.jit(f), jax.jit(jax.jacfwd(f, argnums=(0, 1))))
    for f in (free_flyer_integrate, free_flyer_difference, rbx.kinematics.free_flyer_chart_rate)
}


@pytest.mark.parametrize("angle", [0.0, 1e-9, np.pi / 2, np.pi - 1e-7, np.pi])
def test_group_operations_are_finite_with_finite_gradients(angle):
    """Values and Jacobians of ⊕, ⊖ and the chart rate at θ = 0, near and at π, and at the
    quaternion sign flip (−Q is the same pose: ⊖ gives 0 and ⊕ the same rotation)."""
    axis = np.array([0.6, -0.8, 0.0])
    q = np.r_[0.1, 0.2, 0.3, np.sin(angle / 2) * axis, np.cos(angle / 2)]
    v = np.r_[0.1, -0.2, 0.3, angle * axis]
    flipped = np.r_[q[:3], -q[3:]]
    assert np.abs(np.asarray(free_flyer_difference(q, flipped))).max() < 1e-15
    for name, args in (
        ("free_flyer_integrate", (q, v)),
        ("free_flyer_difference", (q, flipped)),
        ("free_flyer_difference", (flipped, free_flyer_integrate(q, v))),
        ("free_flyer_chart_rate", (v, v)),
    ):
        f, jac = _GROUP_OPERATIONS[name]
        assert np.all(np.isfinite(np.asarray(f(*args))))
        for J in jac(*args):
            assert np.all(np.isfinite(np.asarray(J)))
    # (q ⊕ v) ⊖ q = v below π (the logarithm's branch)
    if angle < np.pi:
        back = free_flyer_difference(q, free_flyer_integrate(q, v))
        np.testing.assert_allclose(np.asarray(back), v, atol=1e-12)


@functools.cache
def _compared(name):
    """Max |rbx − Pinocchio| of every quantity at N_STATES random states of ``name``."""
    text = CASES[name]()
    robot = rr.load_urdf(text, floating_base=True, mimic=False)
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    data = model.createData()
    assert tuple(model.names[2:]) == robot.joint_names  # the same order: arrays carry over
    P = robot.params.replace(damping=0 * robot.params.damping, friction=0 * robot.params.friction)
    model.gravity.linear[:] = np.asarray(P.gravity)
    keys = jax.random.split(jax.random.PRNGKey(7), N_STATES)
    q = np.asarray(jax.vmap(lambda k: rr.random_configuration(robot, k))(keys))
    rng = np.random.default_rng(1)
    v, a, tau = (rng.uniform(-1, 1, (N_STATES, robot.n_v)) for _ in range(3))
    system = robot.system
    lagrangian = system.without_shortcuts()

    def ours(q, v, a, tau):
        return {
            "M": rbx.mass_matrix(system, P, q),
            "h": rbx.bias_force(system, P, q, v),
            "G": rbx.gravity_vector(system, P, q),
            "ID": rbx.inverse_dynamics(system, P, q, v, a),
            "FD": rbx.forward_dynamics(system, P, q, v, tau),
            "poses": rr.link_poses(robot, P, q),
            "J_body": rr.link_jacobians(robot, P, q, frame="body"),
            "com": rr.center_of_mass(robot, P, q),
            "J_com": rr.center_of_mass_jacobian(robot, P, q),
            "A_G": rr.centroidal_momentum_matrix(robot, P, q),
        }

    got = jax.jit(jax.vmap(ours))(q, v, a, tau)
    n_lag = 20  # the autodiff route differentiates the energies twice: fewer states
    lag_routes = {
        "M": lambda q, v: rbx.mass_matrix(lagrangian, P, q),
        "h": lambda q, v: rbx.bias_force(lagrangian, P, q, v),
        "G": lambda q, v: rbx.gravity_vector(lagrangian, P, q),
    }
    keys = LAGRANGIAN_KEYS[name]
    lag = jax.jit(jax.vmap(lambda q, v: {k: lag_routes[k](q, v) for k in keys}))(
        q[:n_lag], v[:n_lag]
    )
    frames = [model.getFrameId(n) for n in robot.link_names]
    err = {}

    def check(key, ours_k, ref):
        scale = max(1.0, float(np.abs(ref).max()))
        err[key] = max(err.get(key, 0.0), float(np.abs(np.asarray(ours_k) - ref).max()) / scale)

    for k in range(N_STATES):
        qk, vk, ak, tk = q[k], v[k], a[k], tau[k]
        M = pin.crba(model, data, qk)
        M = np.triu(M) + np.triu(M, 1).T
        ref = {
            "M": M,
            "h": pin.rnea(model, data, qk, vk, 0 * vk),
            "G": pin.computeGeneralizedGravity(model, data, qk),
            "ID": pin.rnea(model, data, qk, vk, ak),
            "FD": pin.aba(model, data, qk, vk, tk),
        }
        pin.computeJointJacobians(model, data, qk)
        pin.updateFramePlacements(model, data)
        ref["poses"] = np.stack([data.oMf[f].homogeneous for f in frames])
        J = np.stack([pin.getFrameJacobian(model, data, f, pin.LOCAL) for f in frames])
        ref["J_body"] = np.concatenate([J[:, 3:], J[:, :3]], axis=1)  # rows (ω, v) in rbx
        ref["com"] = pin.centerOfMass(model, data, qk)
        ref["J_com"] = pin.jacobianCenterOfMass(model, data, qk)
        ref["A_G"] = pin.ccrba(model, data, qk, vk).copy()
        for key, value in ref.items():
            check(key, got[key][k], value)
            if k < n_lag and key in lag:
                check(f"{key} (Lagrangian)", lag[key][k], value)
    err["mass"] = abs(float(rr.total_mass(robot, P)) - pin.computeTotalMass(model))
    return err


@pytest.mark.parametrize("name", list(CASES))
def test_floating_base_matches_pinocchio_free_flyer(name):
    """Every quantity within TOL of Pinocchio, relative to max(1, its largest entry)
    (forward dynamics of light limbs reach 10³ rad/s²)."""
    err = _compared(name)
    bad = {k: v for k, v in err.items() if not v <= TOL}
    assert not bad, f"{name}: {bad}"


def test_routes_agree_on_a_small_branched_floating_tree():
    """The chart's Euler–Lagrange equations with v̇ ≠ 0 (inverse dynamics) and the forward
    dynamics solved from them against the robot's recursive route, and the unrolled
    Newton–Euler, forward dynamics and M against the looped ones (checked against
    Pinocchio above; the unrolled Jacobians are checked there on the UR5), on a free base
    carrying an arm and a second limb (two children of the base) with joint damping."""
    text = urdf(
        "arm",
        [
            link("base", 2.0, xyz="0.02 0.01 -0.03"),
            link("upper", 0.7, xyz="0.1 0 0"),
            link("lower", 0.4, xyz="0 0.1 0.05"),
            link("side", 0.3, xyz="0 0.05 0", rpy="0.2 0 0.1"),
            joint("shoulder", "revolute", "base", "upper", xyz="0.1 0 0", axis="0 1 0"),
            joint("elbow", "prismatic", "upper", "lower", xyz="0.2 0 0", axis="1 0 0"),
            joint("hip", "revolute", "base", "side", xyz="0 -0.1 0", axis="0.6 0 0.8"),
        ],
    )
    robot = rr.load_urdf(text, floating_base=True)
    P = robot.params.replace(damping=jnp.asarray([0.3, 0.1, 0.2]))
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    q = jax.vmap(lambda k: rr.random_configuration(robot, k))(keys)
    rng = np.random.default_rng(2)
    v, a = (rng.uniform(-1, 1, (8, robot.n_v)) for _ in range(2))

    lagrangian = robot.system.without_shortcuts()

    def run(f):  # one program per route (XLA compiles the parts faster than their union)
        return jax.jit(jax.vmap(f))(q, v, a)

    def dynamics(system):
        return run(
            lambda q, v, a: (
                rbx.inverse_dynamics(system, P, q, v, a),
                rbx.forward_dynamics(system, P, q, v, a),
            )
        )

    def recursive(method):
        return run(
            lambda q, v, a: (
                rr.rnea(robot, P, q, v, a, method=method),
                rr.recursive_forward_dynamics(robot, P, q, v, a, method=method),
                rr.crba(robot, P, q, method=method),
            )
        )

    checks = [
        *zip(dynamics(lagrangian), dynamics(robot.system), strict=True),
        *zip(recursive("unrolled"), recursive("looped"), strict=True),
    ]
    for ours, ref in checks:
        np.testing.assert_allclose(np.asarray(ours), np.asarray(ref), rtol=1e-11, atol=1e-11)


def test_quaternion_sign_does_not_change_the_dynamics():
    robot = rr.load_urdf(SHIPPED["solo12"].read_text(), floating_base=True)
    q = np.asarray(rr.random_configuration(robot, jax.random.PRNGKey(3)))
    flipped = q.copy()
    flipped[3:7] *= -1
    v = np.linspace(-1, 1, robot.n_v)
    fd = jax.jit(lambda q: rbx.forward_dynamics(robot.system, robot.params, q, v, 0.0))
    np.testing.assert_allclose(np.asarray(fd(flipped)), np.asarray(fd(q)), rtol=0, atol=1e-11)


def _chart_gradient_error(f, q, v, tau, space, eps=1e-6):
    """max relative |autodiff − central difference| of f(q ⊕ δ, v, τ) in δ, v and τ at 0."""
    q, v, tau = (jnp.asarray(x) for x in (q, v, tau))
    g = lambda d, v, tau: f(space.integrate(q, d), v, tau)
    zero = jnp.zeros_like(v)
    J = jax.jacfwd(g, argnums=(0, 1, 2))(zero, v, tau)
    worst = 0.0
    for arg, Jk in enumerate(J):
        args = [zero, v, tau]
        cols = []
        for i in range(args[arg].shape[0]):
            e = jnp.zeros_like(args[arg]).at[i].set(eps)
            hi = list(args)
            lo = list(args)
            hi[arg], lo[arg] = args[arg] + e, args[arg] - e
            cols.append((g(*hi) - g(*lo)) / (2 * eps))
        fdiff = jnp.stack(cols, axis=1)
        worst = max(worst, float(jnp.abs(Jk - fdiff).max() / (1 + jnp.abs(fdiff).max())))
    return worst


@functools.cache
def _solo_forward_dynamics():
    """Solo-12 on a free base, and its FD in (q, v, τ) and in (masses, centres of mass) at
    fixed (q, v, τ) as jitted functions shared by every angle below (one compile each)."""
    robot = rr.load_urdf(SHIPPED["solo12"].read_text(), floating_base=True)
    P = robot.params
    L = P.mass.shape[0]
    fd = jax.jit(lambda q, v, tau: rbx.forward_dynamics(robot.system, P, q, v, tau))

    @jax.jit
    def fd_theta(theta, q, v, tau):
        Pt = P.replace(mass=theta[:L], com=theta[L:].reshape(L, 3))
        return rbx.forward_dynamics(robot.system, Pt, q, v, tau)

    return robot, fd, fd_theta, jax.jit(jax.jacfwd(fd_theta))


@pytest.mark.parametrize("angle", [0.3, np.pi])
def test_forward_dynamics_gradients_match_central_differences(angle):
    """∂FD/∂(δ, v, τ) on the group (δ the chart q ⊕ δ) and ∂FD/∂(masses, centres of mass),
    at a generic base rotation and at a rotation of π (quaternion w = 0, its sign flip)."""
    robot, fd, fd_theta, jac_theta = _solo_forward_dynamics()
    P = robot.params
    q = np.array(rr.random_configuration(robot, jax.random.PRNGKey(5)))
    axis = np.array([0.0, 0.6, 0.8])
    q[3:7] = np.r_[np.sin(angle / 2) * axis, np.cos(angle / 2)]
    v = np.linspace(-1, 1, robot.n_v)
    tau = np.linspace(0.5, -0.5, robot.n_v)
    err = _chart_gradient_error(fd, q, v, tau, robot.system.configuration_space)
    assert err < 1e-6, err
    # and the inertial parameters: every link's mass and centre of mass
    theta0 = jnp.concatenate([P.mass, P.com.ravel()])
    J = jac_theta(theta0, q, v, tau)
    eps = 1e-6
    cols = [
        (fd_theta(theta0.at[i].add(eps), q, v, tau) - fd_theta(theta0.at[i].add(-eps), q, v, tau))
        / (2 * eps)
        for i in range(theta0.shape[0])
    ]
    central = jnp.stack(cols, axis=1)
    rel = float(jnp.abs(J - central).max() / (1 + jnp.abs(central).max()))
    assert rel < 1e-6, rel


def test_rollout_gradients_match_central_differences():
    """∂q(T)/∂(δ₀, v₀) of a 1 s RK4 rollout of the free-falling Solo-12 with joint damping."""
    robot = rr.load_urdf(SHIPPED["solo12"].read_text(), floating_base=True)
    P = robot.params.replace(damping=0.05 + 0 * robot.params.damping)
    space = robot.system.configuration_space
    q0 = np.asarray(rr.random_configuration(robot, jax.random.PRNGKey(2)))
    v0 = np.linspace(-0.5, 0.5, robot.n_v)

    @jax.jit
    def final(q, v, tau):
        del tau
        tr = rbx.simulate(robot.system, P, q, v, dt=0.01, steps=100, save_every=100)
        return rbx.difference(robot.system, q0, tr.q[-1])

    err = _chart_gradient_error(final, q0, v0, jnp.zeros(1), space, eps=1e-6)
    assert err < 1e-6, err


@functools.cache
def _free_box_rollout(method):
    robot = rr.load_urdf(FREE_BOX, floating_base=True)
    P = robot.params.replace(gravity=jnp.zeros(3))
    q0 = jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    v0 = jnp.array([0.1, 0.0, 0.0, 0.01, 2.0, 0.0])  # near the intermediate axis
    tr = rbx.simulate(robot.system, P, q0, v0, dt=1e-3, steps=10_000, method=method)
    E = jax.vmap(lambda q, v: rbx.total_energy(robot.system, P, q, v))(tr.q, tr.qd)
    H = jax.vmap(lambda q, v: rr.centroidal_momentum(robot, P, q, v))(tr.q, tr.qd)
    return tr, np.asarray(E), np.asarray(H)


def test_free_body_conserves_energy_and_momentum_over_ten_seconds():
    """A box spun near its intermediate axis in zero gravity, RK4 on the group at 1 ms:
    energy and world momentum conserved to rounding, the quaternion unit, and the spin
    flips (the intermediate-axis theorem: ω_y goes from +2 to about −2 rad/s)."""
    tr, E, H = _free_box_rollout("rk4")
    assert np.abs(E - E[0]).max() < 1e-12 * E[0]
    assert np.abs(H - H[0]).max() < 1e-11
    assert np.abs(np.linalg.norm(np.asarray(tr.q[:, 3:7]), axis=1) - 1).max() < 1e-14
    assert np.asarray(tr.qd[:, 4]).min() < -1.9


def test_rk4_on_the_group_has_order_four():
    robot = rr.load_urdf(FREE_BOX, floating_base=True)
    P = robot.params.replace(gravity=jnp.zeros(3))
    q0 = jnp.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    v0 = jnp.array([0.5, 0.2, 0.0, 1.0, 2.0, 0.5])

    def end(dt):
        n = int(round(1.0 / dt))
        return rbx.simulate(robot.system, P, q0, v0, dt=dt, steps=n, save_every=n).q[-1]

    ref = end(1e-3)
    errors = [float(jnp.abs(rbx.difference(robot.system, ref, end(h))).max()) for h in (0.02, 0.01)]
    assert 14 < errors[0] / errors[1] < 18, errors


def test_semi_implicit_euler_keeps_the_quaternion_unit():
    tr, E, _ = _free_box_rollout("semi_implicit_euler")
    assert np.abs(np.linalg.norm(np.asarray(tr.q[:, 3:7]), axis=1) - 1).max() < 1e-14
    assert np.abs(E - E[0]).max() < 1e-2 * E[0]  # first order: bounded, not conserved


def test_falling_robot_momentum_balance():
    """Solo-12 falling freely with its joints under PD: ḣ_G = (m g, 0), so the linear
    momentum grows by m g t and the angular momentum about the centre of mass is constant."""
    robot = rr.load_urdf(SHIPPED["solo12"].read_text(), floating_base=True)
    P = robot.params
    q0 = np.asarray(rr.random_configuration(robot, jax.random.PRNGKey(4)))
    v0 = np.linspace(-0.5, 0.5, robot.n_v)
    target = jnp.asarray(q0[7:])  # hold the initial posture

    def pd(params, state, t):
        joints = -1.0 * (state.q[7:] - target) - 0.01 * state.qd[6:]
        return jnp.concatenate([jnp.zeros(6), joints])

    tr = rbx.simulate(robot.system, P, q0, v0, dt=1e-3, steps=500, controller=pd, save_every=50)
    H = np.asarray(jax.vmap(lambda q, v: rr.centroidal_momentum(robot, P, q, v))(tr.q, tr.qd))
    m = float(rr.total_mass(robot, P))
    t = np.asarray(tr.t)[:, None]
    np.testing.assert_allclose(H[:, :3] - H[0, :3], m * t * np.asarray(P.gravity), atol=1e-9)
    np.testing.assert_allclose(H[:, 3:], np.broadcast_to(H[0, 3:], H[:, 3:].shape), atol=1e-9)


def test_loading_floating_bases():
    """The "world → base" floating-joint idiom loads as a free-flyer; a bare base link
    carrying one joint, and MJCF free joints off the world's only child, are clear errors;
    an MJCF <freejoint> matches MuJoCo."""
    idiom = urdf(
        "idiom",
        [
            '<link name="world"/>',
            link("base", 2.0),
            link("arm"),
            joint("float", "floating", "world", "base"),
            joint("j", "revolute", "base", "arm"),
        ],
    )
    robot = rr.load_urdf(idiom)
    assert robot.floating_base and robot.n_q == 8 and robot.n_v == 7
    assert robot.link_names == ("base", "arm")
    bare = urdf("bare", ['<link name="base"/>', link("arm"), joint("j", "revolute", "base", "arm")])
    with pytest.raises(
        rr.ModelError, match="'base' has no mass or inertia and carries one joint, 'j'"
    ):
        rr.load_urdf(bare, floating_base=True)
    assert not rr.load_urdf(bare).floating_base
    two = """<mujoco><worldbody><body name="a"><freejoint name="float"/>
      <geom type="sphere" size="0.1" mass="1"/></body><body name="b" pos="0 0 1">
      <freejoint name="other"/><geom type="sphere" size="0.1" mass="1"/></body>
      </worldbody></mujoco>"""
    with pytest.raises(rr.ModelError, match="joint 'float': rbx supports one free joint"):
        rr.load_mjcf(two)


def test_mjcf_freejoint_matches_mujoco():
    """A free body with two hinges: M and the forward dynamics against MuJoCo, with
    qpos = (p, w, x, y, z, …) → q = (p, x, y, z, w, …) and qvel = (R ν, ω, …)."""
    mujoco = pytest.importorskip("mujoco")
    xml = """<mujoco><option><flag contact="disable"/></option><worldbody>
      <body name="torso" pos="0 0 1"><freejoint name="root"/>
        <geom type="box" size="0.2 0.1 0.05" mass="3"/>
        <body name="leg" pos="0.2 0 0"><joint name="hip" type="hinge" axis="0 1 0" pos="0 0 0.02"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.5"/>
          <body name="shin" pos="0 0 -0.3"><joint name="knee" type="hinge" axis="1 0 0"/>
            <geom type="capsule" fromto="0 0 0 0.1 0 -0.3" size="0.02" mass="0.3"/>
          </body></body></body></worldbody></mujoco>"""
    robot = rr.load_mjcf(xml)
    assert robot.floating_base and robot.joint_names == ("hip", "knee")
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    P = robot.params
    for _ in range(5):
        quat = _random_quaternions(rng, 1)[0]  # (w, x, y, z) for MuJoCo
        data.qpos[:] = np.r_[rng.normal(size=3), quat, rng.uniform(-1, 1, 2)]
        data.qvel[:] = rng.uniform(-1, 1, 8)
        data.qfrc_applied[:] = rng.uniform(-1, 1, 8)
        mujoco.mj_forward(model, data)
        q = np.r_[data.qpos[:3], data.qpos[4:7], data.qpos[3], data.qpos[7:]]
        R = np.asarray(rbx.kinematics.free_flyer_rotation(q[:7]))
        nu, w = R.T @ data.qvel[:3], data.qvel[3:6]
        v = np.r_[nu, w, data.qvel[6:]]
        tau = np.r_[R.T @ data.qfrc_applied[:3], data.qfrc_applied[3:]]
        D = np.eye(8)
        D[:3, :3] = R
        M_mj = np.zeros((8, 8))
        if hasattr(data, "qM"):
            mujoco.mj_fullM(model, M_mj, data.qM)
        else:  # MuJoCo ≥ 3.3: (model, data, dst)
            mujoco.mj_fullM(model, data, M_mj)
        M = np.asarray(rbx.mass_matrix(robot.system, P, q))
        np.testing.assert_allclose(D @ M @ D.T, M_mj, atol=1e-10)
        a = np.asarray(rbx.forward_dynamics(robot.system, P, q, v, tau))
        qacc = np.r_[R @ (a[:3] + np.cross(w, nu)), a[3:]]
        np.testing.assert_allclose(qacc, data.qacc, atol=1e-9)


def test_sweep_of_free_bodies_matches_single_rollouts():
    """rbx.sweep over initial states of a floating robot (q of size n_q, v of size n_v)
    gives the same final states as simulate one by one."""
    robot = rr.load_urdf(FREE_BOX, floating_base=True)
    P = robot.params
    keys = jax.random.split(jax.random.PRNGKey(6), 3)
    q0s = np.asarray(jax.vmap(lambda k: rr.random_configuration(robot, k))(keys))
    v0s = np.random.default_rng(0).uniform(-1, 1, (3, 6))
    res = rbx.sweep(robot.system, P, q0s, v0s, dt=0.01, steps=50)
    for k in range(3):
        tr = rbx.simulate(robot.system, P, q0s[k], v0s[k], dt=0.01, steps=50, save_every=50)
        np.testing.assert_allclose(np.asarray(res.q[k]), np.asarray(tr.q[-1]), atol=1e-12)
        np.testing.assert_allclose(np.asarray(res.qd[k]), np.asarray(tr.qd[-1]), atol=1e-12)


def test_fixed_base_algorithms_refuse_a_floating_robot():
    robot = rr.load_urdf(SHIPPED["ur5"].read_text(), floating_base=True)
    q = rr.random_configuration(robot, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="solve_ik takes a fixed-base robot"):
        rr.solve_ik(robot, jnp.eye(4), "tool0")
    with pytest.raises(ValueError, match="torque_regressor takes a fixed-base robot"):
        rr.torque_regressor(robot, robot.params, q, jnp.zeros(robot.n_v), jnp.zeros(robot.n_v))
    with pytest.raises(ValueError, match="state_derivative takes a system whose configuration"):
        rbx.control.state_derivative(robot.system, robot.params)
