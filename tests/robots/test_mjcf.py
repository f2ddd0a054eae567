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


def test_free_joint_is_a_clear_error():
    xml = """<mujoco><worldbody><body name="b"><freejoint name="float"/>
    <geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""
    with pytest.raises(rr.ModelError, match="joint 'float'"):
        rr.load_mjcf(xml)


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
