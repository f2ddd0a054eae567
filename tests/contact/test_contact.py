"""Compliant contact against the model's closed forms, conservation laws and finite differences.

    rest:        k δ^p = m g                      → δ = (m g / k)^(1/p), Σ λ_n = m g
    restitution: m δ̈ = −k δ^p (1 + c δ̇) without gravity integrates to
                 v₀ − ln(1 + c v₀)/c = −v₁ − ln(1 − c v₁)/c   (v₀ in, v₁ out; any k, p, m)
    sliding:     v² = v₀² − 2 μ g s                → stops after s = v₀² / (2 μ g)
    incline θ:   slides with a = g (sin θ − μ cos θ) when tan θ > μ; below, the regularised
                 friction creeps at v = ε s/√(1 − s²), s = tan θ / μ
    pairs:       two spheres meet with the same restitution (relative speeds) and conserve
                 the momentum

The references are these closed forms (roots by SciPy's brentq), not rbx. Every scene is a
floating body (or two prismatic sliders) from a URDF string; the rollouts of one scene share
one compiled program across the tests.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import rbx
import rbx.contact as rc
import rbx.robots as rr

G = 9.81
M, R = 1.0, 0.1  # the ball: kg, m
K, C, P = 1e5, 0.4, 1.5  # N/m^1.5, s/m, Hertz exponent


def _body(name, mass, inertia):
    ixx, iyy, izz = inertia
    return (
        f'<robot name="{name}"><link name="body"><inertial><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
        "</inertial></link></robot>"
    )


@functools.cache
def _ball():
    robot = rr.load_urdf(_body("ball", M, [0.4 * M * R * R] * 3), floating_base=True)
    contacts = rc.robot_contacts(robot, [rc.Sphere("body", R)])
    return robot, contacts, rc.with_contact(robot.system, contacts)


# the box: 0.2 × 0.1 × 0.05 m, 1 kg, on four corner spheres of radius 5 mm
BOX_HALF = (0.1, 0.05, 0.025)
BOX_R = 0.005


@functools.cache
def _box():
    a, b, c = BOX_HALF
    inertia = [(b * b + c * c) / 3, (a * a + c * c) / 3, (a * a + b * b) / 3]
    robot = rr.load_urdf(_body("box", M, inertia), floating_base=True)
    corners = [(sx * a, sy * b, -c) for sx in (-1, 1) for sy in (-1, 1)]
    contacts = rc.robot_contacts(robot, [rc.Sphere("body", BOX_R, x) for x in corners])
    return robot, contacts, rc.with_contact(robot.system, contacts)


@functools.cache
def _compiled_rollout(scene, steps, save_every):
    _, _, system = scene()
    return jax.jit(
        lambda p, q0, v0, dt: rbx.simulate(
            system, p, q0, v0, dt=dt, steps=steps, save_every=save_every, method="rk4"
        )
    )


def _rollout(scene, dt, steps, save_every):
    """One compiled rollout per scene and length: (params, q0, v0) → trajectory (the step
    is traced, so scenes of one length share the program)."""
    return functools.partial(_compiled_rollout(scene, steps, save_every), dt=jnp.asarray(dt))


def _params(scene, *, gravity=True, **material):
    robot, contacts, _ = scene()
    base = robot.params
    if not gravity:
        base = base.replace(gravity=jnp.zeros(3))
    return rc.WithContact(base, rc.contact_params(contacts, **material))


def _restitution(c, v0):
    """v₁/v₀ from v₀ − ln(1 + c v₀)/c = −v₁ − ln(1 − c v₁)/c (c v₁ < 1)."""
    lhs = v0 - np.log1p(c * v0) / c
    g = lambda v1: -v1 - np.log1p(-c * v1) / c - lhs  # noqa: E731
    return brentq(g, 1e-12, (1 - 1e-15) / c, xtol=1e-15, rtol=1e-15) / v0


def test_impact_restitution_matches_the_hunt_crossley_closed_form():
    # zero gravity: the ball meets the plane at v₀ = 1 m/s and leaves at v₁
    p = _params(_ball, gravity=False, stiffness=K, damping=C)
    q0 = jnp.array([0.0, 0.0, R + 0.002, 0.0, 0.0, 0.0, 1.0])
    v0 = jnp.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    tr = _rollout(_ball, 1e-5, 6000, 100)(p, q0, v0)
    z, vz = np.asarray(tr.q[:, 2]), np.asarray(tr.qd[:, 2])
    assert z.min() < R and z[-1] > R  # in contact, then apart
    e = vz[-1] / 1.0
    want = _restitution(C, 1.0)
    # RK4 at h = 10 µs across the non-smooth onset: measured |Δe| = 2.7e-10 (e = 0.7885)
    assert e == pytest.approx(want, abs=1e-8), (e, want)
    assert np.all(np.asarray(tr.qd[:, [0, 1, 3, 4, 5]]) == 0.0)  # a normal impact only


def test_rest_penetration_and_force_balance():
    # dropped 2 mm with heavy damping: at rest k δ^p = m g
    _, contacts, _ = _ball()
    robot = _ball()[0]
    p = _params(_ball, stiffness=K, damping=20.0)
    q0 = jnp.array([0.0, 0.0, R + 0.002, 0.0, 0.0, 0.0, 1.0])
    tr = _rollout(_ball, 1e-4, 6000, 100)(p, q0, jnp.zeros(6))  # 0.6 s
    depth = R - float(tr.q[-1, 2])
    assert depth == pytest.approx((M * G / K) ** (1 / P), rel=1e-9)  # measured 5.9e-12
    f = rc.contact_forces(contacts, robot.system, p, tr.q[-1], tr.qd[-1])
    assert float(jnp.sum(f.force[:, 2])) == pytest.approx(M * G, rel=1e-9)  # measured 3e-14
    assert float(f.depth[0]) == pytest.approx(depth, rel=1e-12)


def _box_on(theta, *, mu, speed=0.0, eps=1e-3):
    """Params, q0, v0 of the box resting on a plane tilted by θ about y (normal
    (−sin θ, 0, cos θ)), each sphere at its share of the weight's depth, sliding
    uphill at ``speed``."""
    n = np.array([-np.sin(theta), 0.0, np.cos(theta)])
    p = _params(_box, stiffness=K, damping=5.0, friction=mu, slip_speed=eps, normal=n)
    depth = (M * G * np.cos(theta) / 4 / K) ** (1 / P)
    height = BOX_HALF[2] + BOX_R - depth
    quat = np.array([0.0, np.sin(-theta / 2), 0.0, np.cos(-theta / 2)])  # (x, y, z, w)
    q0 = jnp.asarray(np.r_[height * n, quat])
    v0 = jnp.asarray(np.r_[speed, 0.0, 0.0, 0.0, 0.0, 0.0])  # body frame: along the slope
    return p, q0, v0


BOX_DT, BOX_STEPS = 1e-4, 3000


def test_sliding_block_stops_after_v0_squared_over_2_mu_g():
    mu, v0 = 0.5, 1.0
    p, q0, v = _box_on(0.0, mu=mu, speed=v0)
    tr = _rollout(_box, BOX_DT, BOX_STEPS, 10)(p, q0, v)
    x = np.asarray(tr.q[:, 0])
    assert abs(float(tr.qd[-1, 0])) < 1e-3  # stopped (creeping at most)
    # measured −2.5e-4 relative (the box pitches onto its front spheres, which carry the
    # same total normal force while it decelerates)
    assert x[-1] == pytest.approx(v0**2 / (2 * mu * G), rel=1e-3)


@pytest.mark.parametrize("ratio", [0.5, 2.0], ids=["sticks", "slides"])
def test_incline_sticks_below_tan_theta_mu_and_slides_above(ratio):
    mu, eps = 0.4, 1e-3
    theta = float(np.arctan(ratio * mu))
    p, q0, v = _box_on(theta, mu=mu, eps=eps)
    tr = _rollout(_box, BOX_DT, BOX_STEPS, 10)(p, q0, v)
    s = np.asarray(tr.qd[:, 0])  # the body x axis is along the slope (uphill)
    t = np.asarray(tr.t)
    if ratio < 1:
        # held: creeps downhill at the regularisation's closed-form speed
        want = eps * ratio / np.sqrt(1 - ratio**2)
        assert -s[-1] == pytest.approx(want, rel=1e-4)  # measured 3.1e-6
    else:
        late = t > 0.1  # once the slip speed is ≫ ε
        a = np.polyfit(t[late], s[late], 1)[0]
        want = G * (np.sin(theta) - mu * np.cos(theta))
        assert -a == pytest.approx(want, rel=1e-4)  # measured 1.0e-5


@functools.cache
def _sliders():
    """Two spheres (0.05 m, 1 kg and 3 kg) on prismatic x joints from the world."""
    urdf = (
        '<robot name="sliders"><link name="world"/>'
        '<link name="a"><inertial><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" '
        'iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>'
        '<link name="b"><inertial><mass value="3.0"/><inertia ixx="1e-3" ixy="0" ixz="0" '
        'iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>'
        '<joint name="xa" type="prismatic"><parent link="world"/><child link="a"/>'
        '<axis xyz="1 0 0"/><limit lower="-10" upper="10" effort="1" velocity="1"/></joint>'
        '<joint name="xb" type="prismatic"><parent link="world"/><child link="b"/>'
        '<axis xyz="1 0 0"/><limit lower="-10" upper="10" effort="1" velocity="1"/></joint>'
        "</robot>"
    )
    robot = rr.load_urdf(urdf)
    spheres = [rc.Sphere("a", 0.05), rc.Sphere("b", 0.05)]
    contacts = rc.robot_contacts(robot, spheres, pairs=[(0, 1)], ground=False)
    return robot, contacts, rc.with_contact(robot.system, contacts)


def test_two_spheres_meet_with_the_same_restitution_and_keep_their_momentum():
    robot, contacts, system = _sliders()
    cp = rc.contact_params(contacts, stiffness=K, damping=C)
    p = rc.WithContact(robot.params, cp)
    q0, v0 = jnp.array([-0.101, 0.0]), jnp.array([0.75, -0.25])  # closing at 1 m/s
    tr = rbx.simulate(system, p, q0, v0, dt=1e-5, steps=6000, save_every=100)
    v = np.asarray(tr.qd)
    momentum = v @ np.array([1.0, 3.0])
    np.testing.assert_allclose(momentum, momentum[0], rtol=0, atol=1e-12)
    rel = v[-1, 1] - v[-1, 0]
    assert rel == pytest.approx(_restitution(C, 1.0), abs=1e-8)  # measured 1.7e-10


def test_mechanical_plus_elastic_energy_never_grows():
    # a spinning ball thrown at the plane with friction: T + V + U_contact is
    # non-increasing (damping and friction dissipate), up to RK4's error at h = 10 µs
    robot, contacts, system = _ball()
    p = _params(_ball, stiffness=K, damping=C, friction=0.5)
    q0 = jnp.array([0.0, 0.0, R + 0.002, 0.0, 0.0, 0.0, 1.0])
    v0 = jnp.array([0.5, 0.0, -1.0, 0.0, 20.0, 0.0])
    tr = _rollout(_ball, 1e-5, 6000, 100)(p, q0, v0)
    E = jax.vmap(
        lambda q, v: rbx.total_energy(system, p, q, v) + rc.contact_energy(contacts, p, q)
    )(tr.q, tr.qd)
    E = np.asarray(E)
    assert np.all(np.diff(E) <= 1e-9 * E[0]), np.diff(E).max()
    assert E[-1] < E[0]  # and the impact did dissipate


def test_recursive_route_equals_the_lagrangian_one_with_contact():
    robot, contacts, system = _box()
    p, q0, _ = _box_on(0.3, mu=0.4)
    v = jnp.array([0.3, -0.2, -0.1, 0.5, 0.4, -0.3])
    tau = jnp.array([0.1, 0.2, 0.3, 0.0, 0.01, -0.02])
    lagrangian = system.without_shortcuts()
    a = rbx.forward_dynamics(system, p, q0, v, tau)
    b = rbx.forward_dynamics(lagrangian, p, q0, v, tau)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rbx.inverse_dynamics(system, p, q0, v, a), tau, atol=1e-11)


def _relative_error(got, want):
    return float(np.max(np.abs(got - want)) / max(np.max(np.abs(want)), 1e-300))


def _central(f, x, scale, h=1e-6):
    """Central differences of f at x in the scaled coordinates x/scale (step h), all the
    2·size evaluations in one vmapped call; shape (outputs, inputs)."""
    x, scale = np.asarray(x, float), np.asarray(scale, float)
    E = h * np.eye(x.size) * scale
    values = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(np.concatenate([x + E, x - E]))))
    plus, minus = values[: x.size], values[x.size :]
    return ((plus - minus) / (2 * h)).T / scale


def test_one_step_gradient_matches_central_differences():
    # the box pressing in while sliding and turning: d(state⁺)/d(v, k, μ) of one RK4 step
    robot, contacts, system = _box()
    p, q0, _ = _box_on(0.2, mu=0.4)

    def step(v, k, mu):
        moved = p._replace(contact=p.contact.replace(stiffness=k, friction=mu))
        return rbx.sim.rk4_step(rbx.sim.make_accel(system, moved), (q0, v), 0.0, 1e-3)

    x = jnp.array([0.2, 0.05, -0.3, 0.4, 0.3, -0.2, K, 0.4])
    f = jax.jit(lambda x: jnp.concatenate(step(x[:6], x[6], x[7])))
    J = np.asarray(jax.jit(jax.jacfwd(f))(x))
    fd = _central(f, x, np.r_[np.ones(6), K, 1.0])
    assert _relative_error(J, fd) < 1e-8  # measured 8.6e-10


def test_rollout_gradient_through_bounces_matches_central_differences():
    # 0.5 s of a ball thrown spinning at the plane under gravity (two impacts): the
    # final state's derivative in (v₀, k, c, μ). The friction's slip speed ε = 5 cm/s keeps
    # its time constant ε m/(μ λ_n) above the step at the impacts' peak force (with ε = 1 mm
    # RK4 at h = 0.1 ms chatters there, and differences of the chattering map disagree by 3e-5;
    # at ε = 5 cm/s and h = 0.2 ms the time constant is 1.6e-4 s at the 184 N peak)
    robot, contacts, system = _ball()
    q0 = jnp.array([0.0, 0.0, R + 0.05, 0.0, 0.0, 0.0, 1.0])

    def final(x):
        cp = rc.contact_params(contacts, stiffness=K, damping=C, friction=0.5, slip_speed=0.05)
        cp = cp.replace(stiffness=x[3], damping=x[4], friction=x[5])
        p = rc.WithContact(robot.params, cp)
        v0 = jnp.array([x[0], 0.0, x[1], 0.0, x[2], 0.0])
        tr = rbx.simulate(system, p, q0, v0, dt=2e-4, steps=2500, save_every=2500)
        return jnp.concatenate([tr.q[-1, :3], tr.qd[-1]])

    x = jnp.array([0.5, -1.0, 10.0, K, C, 0.5])
    f = jax.jit(final)
    z = np.asarray(f(x))
    assert z[2] > R  # airborne at the end, after bouncing
    J = np.asarray(jax.jit(jax.jacfwd(final))(x))
    fd = _central(final, x, np.array([1.0, 1.0, 10.0, K, C, 0.5]))
    assert _relative_error(J, fd) < 1e-7, _relative_error(J, fd)  # measured 1.7e-9


@pytest.mark.parametrize(
    "where",
    ["touching", "apart", "resting_no_slip"],
)
def test_finite_values_and_gradients_at_the_contact_singular_points(where):
    # zero penetration, zero slip, a resting contact: values and derivatives finite
    robot, contacts, system = _ball()
    p = _params(_ball, stiffness=K, damping=C, friction=0.5)
    z = {"touching": R, "apart": R + 0.01, "resting_no_slip": R - 1e-4}[where]
    q = jnp.array([0.0, 0.0, z, 0.0, 0.0, 0.0, 1.0])
    v = jnp.zeros(6)

    for leaf in jax.tree_util.tree_leaves(_values_and_derivatives(p.base, q, v, p.contact)):
        assert np.all(np.isfinite(np.asarray(leaf))), where


@jax.jit
def _values_and_derivatives(base, q, v, cp):
    """The ball's v̇ = FD(q, v, 0), its Jacobians in (q, v, contact params) and its Hessian
    in v (one program for every point)."""

    def f(q, v, cp):
        return rbx.forward_dynamics(_ball()[2], rc.WithContact(base, cp), q, v, jnp.zeros(6))

    hess = jax.hessian(lambda v: jnp.sum(f(q, v, cp) ** 2))(v)
    return f(q, v, cp), jax.jacfwd(f, argnums=(0, 1, 2))(q, v, cp), hess


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(stiffness=-1.0), "stiffness = -1.0 is out of range: must be finite and > 0"),
        (dict(stiffness=1e5, damping=-0.1), "damping = -0.1 is out of range"),
        (dict(stiffness=1e5, friction=float("nan")), "friction = nan"),
        (dict(stiffness=1e5, slip_speed=0.0), "slip_speed = 0.0 is out of range"),
        (dict(stiffness=1e5, normal=(0, 0, 0)), "normal must be a finite nonzero"),
        (dict(stiffness=[1.0, 2.0]), r"stiffness must be a scalar or have shape \(1,\)"),
    ],
)
def test_bad_contact_params_name_the_argument(kw, match):
    _, contacts, _ = _ball()
    with pytest.raises(ValueError, match=match):
        rc.contact_params(contacts, **kw)


def test_bad_spheres_are_refused_with_the_links_there_are():
    robot = _ball()[0]
    with pytest.raises(ValueError, match=r"no link 'foot'; the robot's links are \['body'\]"):
        rc.robot_contacts(robot, [rc.Sphere("foot", 0.1)])
    with pytest.raises(ValueError, match="radius = 0.0 must be > 0"):
        rc.robot_contacts(robot, [rc.Sphere("body", 0.0)])
    with pytest.raises(ValueError, match="must be two different spheres"):
        rc.robot_contacts(robot, [rc.Sphere("body", 0.1)], pairs=[(0, 0)])


def test_collision_spheres_are_read_from_the_urdf():
    # a two-link arm whose URDF declares two collision spheres, a box and a mesh
    urdf = (
        '<robot name="arm"><link name="base"/>'
        '<link name="upper"><inertial><mass value="1"/><inertia ixx="1e-3" ixy="0" ixz="0" '
        'iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'
        '<collision><origin xyz="0 0 -0.25"/><geometry><sphere radius="0.05"/></geometry>'
        "</collision>"
        '<collision><geometry><box size="0.1 0.1 0.5"/></geometry></collision></link>'
        '<link name="tip"><collision><geometry><mesh filename="tip.stl"/></geometry>'
        '</collision><collision><origin xyz="0.01 0 0"/><geometry><sphere radius="0.02"/>'
        "</geometry></collision></link>"
        '<joint name="j1" type="revolute"><parent link="base"/><child link="upper"/>'
        '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        '<joint name="j2" type="fixed"><parent link="upper"/><child link="tip"/>'
        '<origin xyz="0 0 -0.5"/></joint></robot>'
    )
    spheres = rc.urdf_spheres(urdf)
    assert spheres == (
        rc.Sphere("upper", 0.05, (0.0, 0.0, -0.25)),
        rc.Sphere("tip", 0.02, (0.01, 0.0, 0.0)),
    )
    robot = rr.load_urdf(urdf)
    contacts = rc.robot_contacts(robot, spheres)
    cp = rc.contact_params(contacts, stiffness=K, offset=-0.52)  # the plane z = −0.52
    p = rc.WithContact(robot.params, cp)
    f = rc.contact_forces(contacts, robot.system, p, jnp.zeros(1), jnp.zeros(1))
    # hanging straight down: the tip sphere's bottom at z = −0.52 touches, the upper one not
    np.testing.assert_allclose(f.depth, [-0.52 + 0.3, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="has no <collision> sphere"):
        rc.urdf_spheres(_body("box", 1.0, [1.0, 1.0, 1.0]))
    with pytest.raises(rr.ModelError, match="radius = '-1' must be > 0"):
        rc.urdf_spheres(urdf.replace('radius="0.05"', 'radius="-1"'))


def test_float32_in_float32_out():
    f32 = jnp.float32
    robot = rr.load_urdf(_body("ball", M, [0.4 * M * R * R] * 3), floating_base=True, dtype=f32)
    contacts = rc.robot_contacts(robot, [rc.Sphere("body", R)])
    system = rc.with_contact(robot.system, contacts)
    cp = rc.contact_params(contacts, stiffness=K, damping=20.0, friction=0.5, dtype=f32)
    p = rc.WithContact(robot.params, cp)
    q0 = jnp.array([0.0, 0.0, R + 0.002, 0.0, 0.0, 0.0, 1.0], f32)
    v0 = jnp.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0], f32)
    tr = rbx.simulate(system, p, q0, v0, dt=1e-4, steps=5000, save_every=5000)
    f = rc.contact_forces(contacts, robot.system, p, tr.q[-1], tr.qd[-1])
    for x in (tr.q, tr.qd, *f):
        assert x.dtype == f32
    # at rest (rolling at most): the float64 closed form to float32's accuracy
    depth = R - float(tr.q[-1, 2])
    assert depth == pytest.approx((M * G / K) ** (1 / P), rel=1e-3)  # measured 3e-4
    assert float(f.normal_force[0]) == pytest.approx(M * G, rel=1e-4)


def test_frame_contacts_on_any_system_equal_the_robot_ones():
    # the ball's sphere declared on a frames function of the floating base's own pose
    # (q = (p, quaternion)): the same forces as on the robot's link
    robot, contacts, _ = _ball()

    def pose(params, q):
        R = rbx.kinematics.quat_to_matrix(jnp.r_[q[6], q[3:6]])
        return jnp.eye(4, dtype=q.dtype).at[:3, :3].set(R).at[:3, 3].set(q[:3])[None]

    on_frames = rc.frame_contacts(pose, [rc.Sphere(0, R)])
    material = dict(stiffness=K, damping=C, friction=0.5)
    q = jnp.array([0.1, -0.2, R - 0.003, 0.1, 0.2, 0.3, 0.9])
    q = q.at[3:].divide(jnp.linalg.norm(q[3:]))
    v = jnp.array([0.3, -0.2, -0.5, 1.0, -2.0, 0.5])
    a = rc.contact_forces(contacts, robot.system, _params(_ball, **material), q, v)
    pf = rc.WithContact(robot.params, rc.contact_params(on_frames, **material))
    b = rc.contact_forces(on_frames, robot.system, pf, q, v)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    assert float(a.normal_force[0]) > 0 and float(np.linalg.norm(a.slip)) > 0.1  # slipping
    with pytest.raises(ValueError, match="must be an index >= 0"):
        rc.frame_contacts(pose, [rc.Sphere("body", R)])
