"""MJCF loading through MuJoCo's compiler: M, C q̇ + G and body poses against MuJoCo itself."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco  # the test extra installs it; never skipped
import numpy as np
import pytest
from _robot_models import SHIPPED, UNSEEN, random_states
from rbx_experiments._mujoco_robot import mujoco_model

import rbx.robots as rr


def _mjcf_file(tmp_path, name):
    text = SHIPPED[name].read_text() if name in SHIPPED else UNSEEN[name]
    path = tmp_path / f"{name}.xml"
    mujoco.mj_saveLastXML(str(path), mujoco_model(text))
    return path


@pytest.mark.parametrize("name", ["ur5", "skew_chain"])
def test_mjcf_robot_matches_mujoco(tmp_path, name):
    path = _mjcf_file(tmp_path, name)
    robot = rr.load_mjcf(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    dof = [model.joint(n).dofadr[0] for n in robot.joint_names]
    q, qd, _ = random_states(robot, 16, seed=2)
    P = robot.params.replace(armature=jnp.zeros_like(robot.params.armature))

    def ours(q, qd):
        return (
            rr.crba(robot, P, q),
            rr.rnea(robot, P, q, qd, jnp.zeros_like(qd)),
            rr.link_poses(robot, P, q),
        )

    M, h, T = jax.jit(jax.vmap(ours))(q, qd)
    bodies = [i for i, n in enumerate(robot.link_names) if "/" not in n and i > 0]
    for k in range(len(q)):
        data.qpos[[model.joint(n).qposadr[0] for n in robot.joint_names]] = q[k]
        data.qvel[dof] = qd[k]
        mujoco.mj_forward(model, data)
        Mref = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, Mref)
        np.testing.assert_allclose(M[k], Mref[np.ix_(dof, dof)], atol=1e-10)
        np.testing.assert_allclose(h[k], data.qfrc_bias[dof], atol=1e-10)
        for i in bodies:
            bid = model.body(robot.link_names[i]).id
            np.testing.assert_allclose(T[k, i, :3, 3], data.xpos[bid], atol=1e-12)
            np.testing.assert_allclose(T[k, i, :3, :3], data.xmat[bid].reshape(3, 3), atol=1e-12)


def test_ball_joint_is_a_clear_error():
    xml = """<mujoco><worldbody><body name="b"><joint name="shoulder" type="ball"/>
    <geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""
    with pytest.raises(rr.ModelError, match="joint 'shoulder': only hinge and slide"):
        rr.load_mjcf(xml)


def test_free_joint_makes_a_floating_base():
    """A <freejoint> on the world's only child: a free body (q = position, quaternion);
    two free bodies are a clear error (tests/robots/test_floating_base.py checks M and
    the forward dynamics against MuJoCo)."""
    xml = """<mujoco><worldbody><body name="b"><freejoint name="float"/>
    <geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""
    robot = rr.load_mjcf(xml)
    assert robot.floating_base and (robot.n_q, robot.n_v) == (7, 6)
    two = xml.replace(
        "</worldbody>",
        '<body name="c"><freejoint name="other"/>'
        '<geom type="sphere" size="0.1" mass="1"/></body></worldbody>',
    )
    with pytest.raises(rr.ModelError, match="joint 'float': rbx supports one free joint"):
        rr.load_mjcf(two)


def test_hinges_with_anchors_and_two_joints_in_one_body():
    """Joint anchors off the body origin and two hinges in one body, against MuJoCo."""
    xml = """<mujoco><option gravity="0 0 -9.81"/><worldbody>
      <body name="a" pos="0 0 1" euler="10 20 30">
        <joint name="j1" type="hinge" pos="0.1 0 0.2" axis="0 1 0"/>
        <joint name="j2" type="hinge" pos="0 0.1 0" axis="1 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
        <body name="b" pos="0.3 0 0"><joint name="s" type="slide" pos="0 0 0.1" axis="0 0 1"/>
          <geom type="box" size="0.05 0.02 0.03" mass="0.5" pos="0.02 0 0"/></body>
      </body></worldbody></mujoco>"""
    robot = rr.load_mjcf(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    q = np.array([0.3, -0.7, 0.05])
    data.qpos[:] = q
    data.qvel[:] = [0.2, 0.1, -0.3]
    mujoco.mj_forward(model, data)
    Mref = np.zeros((3, 3))
    mujoco.mj_fullM(model, data, Mref)
    np.testing.assert_allclose(rr.crba(robot, robot.params, q), Mref, atol=1e-12)
    h = rr.rnea(robot, robot.params, q, data.qvel.copy(), np.zeros(3))
    np.testing.assert_allclose(h, data.qfrc_bias, atol=1e-12)
    T = rr.link_pose(robot, robot.params, q, "b")
    np.testing.assert_allclose(T[:3, 3], data.xpos[model.body("b").id], atol=1e-14)


def test_joint_order_of_a_branched_mjcf_is_mujocos_qpos_order():
    """Sibling bodies out of name order keep the file order, MuJoCo's qpos order."""
    xml = """<mujoco><worldbody><body name="torso"><joint name="waist" axis="0 0 1"/>
      <geom type="sphere" size="0.1" mass="1"/>
      <body name="zeta" pos="0.2 0 0"><joint name="z_b" axis="0 1 0"/><joint name="z_a"/>
        <geom type="sphere" size="0.05" mass="0.5"/></body>
      <body name="alpha" pos="-0.2 0 0"><joint name="a" type="slide" axis="1 0 0"/>
        <geom type="sphere" size="0.05" mass="0.5"/>
        <body name="alpha2" pos="0 0 0.1"><joint name="a2" axis="1 0 0"/>
          <geom type="sphere" size="0.05" mass="0.2"/></body></body>
      </body></worldbody></mujoco>"""
    robot = rr.load_mjcf(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    names = tuple(model.joint(i).name for i in range(model.njnt))
    assert robot.joint_names == names == ("waist", "z_b", "z_a", "a", "a2")
    assert [model.joint(n).qposadr[0] for n in robot.joint_names] == list(range(model.nq))


# hinges and slides with ref, stiffness/springref, springdamper, damping and armature;
# gravity off the z axis; angles in degrees (MuJoCo's default)
_SPRUNG = """<mujoco><option gravity="0.3 -0.2 -9.81"/><worldbody>
  <body name="a" pos="0 0 1" euler="10 20 30">
    <joint name="h1" pos="0.1 0 0.2" axis="0 1 0" ref="1.0" stiffness="3" springref="20"
           damping="0.2" armature="0.05"/>
    <joint name="h2" pos="0 0.1 0" axis="1 0 1" ref="-15" stiffness="1.5"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
    <body name="b" pos="0.3 0 0">
      <joint name="s" type="slide" pos="0 0 0.1" axis="0 0 1" ref="0.05" stiffness="40"
             springref="0.12" damping="1"/>
      <geom type="box" size="0.05 0.02 0.03" mass="0.5" pos="0.02 0 0"/>
      <body name="c" pos="0 0.2 0">
        <joint name="sd" axis="0 1 0" springdamper="0.4 0.7" springref="5" ref="3"/>
        <geom type="sphere" size="0.04" mass="0.3" pos="0.1 0 0"/></body></body>
  </body></worldbody></mujoco>"""


def _mujoco_forward(xml, q, qd, tau, disable=0):
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | disable
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qd, tau
    mujoco.mj_forward(model, data)
    return model, data


def test_joint_ref_is_an_offset_so_q_is_mujocos_qpos():
    """A hinge with ref = 1° turns its body by qpos − ref: 0.3 − π/180 = 0.2825 rad at
    q = 0.3, not 0.3; every body pose matches MuJoCo's at the same qpos."""
    xml = """<mujoco><worldbody><body name="a"><joint name="h" axis="0 0 1" ref="1.0"/>
      <geom type="sphere" size="0.05" mass="1" pos="0.2 0 0"/></body></worldbody></mujoco>"""
    robot = rr.load_mjcf(xml)
    T = np.asarray(rr.link_pose(robot, robot.params, jnp.array([0.3]), "a"))
    angle = np.arctan2(T[1, 0], T[0, 0])
    np.testing.assert_allclose(angle, 0.3 - np.pi / 180, atol=1e-15)
    _, data = _mujoco_forward(xml, [0.3], [0.0], [0.0])
    np.testing.assert_allclose(T[:3, :3], data.xmat[1].reshape(3, 3), atol=1e-15)
    robot = rr.load_mjcf(_SPRUNG)
    q = np.array([0.4, -0.3, 0.2, 0.9])
    model, data = _mujoco_forward(_SPRUNG, q, np.zeros(4), np.zeros(4))
    T = np.asarray(rr.link_poses(robot, robot.params, q))
    for name in ("a", "b", "c"):
        i, bid = robot.link_index(name), model.body(name).id
        np.testing.assert_allclose(T[i, :3, 3], data.xpos[bid], atol=1e-14)
        np.testing.assert_allclose(T[i, :3, :3], data.xmat[bid].reshape(3, 3), atol=1e-14)


def test_springs_damping_armature_and_ref_give_mujocos_qacc_on_every_path():
    """q̈ of the unrolled recursion, the articulated-body loop and the Lagrangian
    energies against MuJoCo's mj_forward (contacts off); the inverse dynamics
    returns τ; the potential and kinetic energies are MuJoCo's (springs included)."""
    import rbx

    robot = rr.load_mjcf(_SPRUNG)
    model = mujoco.MjModel.from_xml_string(_SPRUNG)
    np.testing.assert_allclose(robot.params.stiffness, model.jnt_stiffness, rtol=1e-15)
    np.testing.assert_allclose(
        robot.params.spring_reference, model.qpos_spring - model.qpos0, rtol=1e-15
    )
    lagrangian = robot.system.without_shortcuts()
    rng = np.random.default_rng(4)
    for _ in range(4):
        q, qd, tau = (rng.uniform(-1, 1, 4) for _ in range(3))
        _, data = _mujoco_forward(_SPRUNG, q, qd, tau)
        args = (jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau))
        for method in ("unrolled", "looped"):
            qdd = rr.recursive_forward_dynamics(robot, robot.params, *args, method=method)
            np.testing.assert_allclose(qdd, data.qacc, rtol=1e-10, atol=1e-10, err_msg=method)
        qdd = rbx.forward_dynamics(lagrangian, robot.params, *args)
        np.testing.assert_allclose(qdd, data.qacc, rtol=1e-10, atol=1e-10)
        back = rbx.inverse_dynamics(robot.system, robot.params, args[0], args[1], data.qacc)
        np.testing.assert_allclose(back, tau, atol=1e-10)
        V = rbx.potential_energy(robot.system, robot.params, args[0])
        T = rbx.kinetic_energy(robot.system, robot.params, args[0], args[1])
        np.testing.assert_allclose([V, T], data.energy, rtol=1e-12, atol=1e-12)
        G = rbx.gravity_vector(robot.system, robot.params, args[0])
        h = rbx.bias_force(robot.system, robot.params, args[0], jnp.zeros(4))
        np.testing.assert_allclose(h, G, atol=1e-12)  # the spring's G from V, both routes


@pytest.mark.parametrize(
    ("flag", "zeroed"),
    [
        ("mjDSBL_SPRING", "stiffness"),
        ("mjDSBL_DAMPER", "damping"),
        ("mjDSBL_GRAVITY", "gravity"),
    ],
)
def test_disable_flags_zero_what_mujoco_disables(flag, zeroed):
    option = '<option gravity="0.3 -0.2 -9.81"/>'
    xml = _SPRUNG.replace(option, option[:-2] + f'><flag {flag[7:].lower()}="disable"/></option>')
    robot = rr.load_mjcf(xml)
    assert not np.any(np.asarray(getattr(robot.params, zeroed)))
    q, qd, tau = np.array([0.4, -0.3, 0.2, 0.9]), np.array([0.5, -1, 0.3, 0.2]), np.zeros(4)
    _, data = _mujoco_forward(xml, q, qd, tau)
    qdd = rr.recursive_forward_dynamics(robot, robot.params, q, qd, tau)
    np.testing.assert_allclose(qdd, data.qacc, rtol=1e-10, atol=1e-10)


def test_symmetric_actuatorfrcrange_is_the_effort_limit():
    xml = """<mujoco><worldbody><body name="a"><joint name="h" axis="0 1 0"
      actuatorfrcrange="-7 7" range="-1 2"/>
      <geom type="sphere" size="0.05" mass="1" pos="0.2 0 0"/></body></worldbody></mujoco>"""
    lim = rr.load_mjcf(xml).limits
    assert lim.effort.tolist() == [7.0]
    np.testing.assert_allclose([lim.lower[0], lim.upper[0]], np.deg2rad([-1, 2]), rtol=1e-15)


_ONE = """<mujoco>{top}<worldbody><body name="a"{body}><joint name="h" axis="0 1 0" {attrs}/>
  <geom type="sphere" size="0.05" mass="1" pos="0.2 0 0"/></body></worldbody>{bottom}</mujoco>"""


@pytest.mark.parametrize(
    ("parts", "match"),
    [
        ({"attrs": 'stiffness="1 2 0"'}, "joint 'h': stiffness \\(polynomial"),
        ({"attrs": 'damping="1 0 3"'}, "joint 'h': damping \\(polynomial"),
        ({"attrs": 'stiffness="1" springyield="10"'}, "joint 'h': springyield"),
        ({"attrs": 'range="-30 30" margin="0.1"'}, "joint 'h': margin=0.1"),
        ({"attrs": 'actuatorfrcrange="-1 3"'}, "joint 'h': actuatorfrcrange=\\[-1.0, 3.0\\]"),
        ({"body": ' gravcomp="1"'}, "body 'a': gravcomp=1.0"),
        ({"top": '<option density="1.2"/>'}, "<option density=1.2>"),
        ({"top": '<option viscosity="0.1"/>'}, "<option viscosity=0.1>"),
        ({"top": '<option wind="1 0 0"/>'}, "<option wind="),
        (
            {
                "bottom": '<tendon><fixed name="t" stiffness="2"><joint joint="h" coef="1"/>'
                "</fixed></tendon>"
            },
            "tendon 't': stiffness=2.0",
        ),
        (
            {
                "bottom": '<tendon><fixed name="t" damping="2"><joint joint="h" coef="1"/>'
                "</fixed></tendon>"
            },
            "tendon 't': damping=2.0",
        ),
    ],
)
def test_dynamics_attributes_rbx_cannot_represent_are_refused(parts, match):
    xml = _ONE.format(**{"top": "", "body": "", "attrs": "", "bottom": "", **parts})
    mujoco.MjModel.from_xml_string(xml)  # valid MJCF
    with pytest.raises(rr.ModelError, match=match):
        rr.load_mjcf(xml)
