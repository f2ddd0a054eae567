"""The 2R arm against Pinocchio and MuJoCo at 1000 random states, to 1e-10.

Both reference models are built here from the same parameters, in the arm's
conventions: two revolute joints about z, angles from +x, joint 2 at l1 along
body 1's x axis, gravity along −y. Body j has mass m_j with its centre of
mass at mx_j/m_j on its x axis and inertia zz_j − mx_j²/m_j about the centre
of mass (zz_j is about the joint axis). Body 1's mass m1 does not enter the
dynamics (it turns about its fixed origin) but the references need one.
"""

import jax
import mujoco
import numpy as np
import pinocchio as pin
import pytest

import rbx
from rbx.systems import planar_2r

N = 1000
TOL = 1e-10
M1 = 2.0  # body 1's mass, only for the references
ARM = planar_2r.Params(l1=0.7, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35, gravity=9.81)
assert ARM.zz1 > ARM.mx1**2 / M1 and ARM.zz2 > ARM.mx2**2 / ARM.m2


def _bodies(p):
    """(mass, COM on x, inertia about the COM) of each body."""
    return [
        (M1, p.mx1 / M1, p.zz1 - p.mx1**2 / M1),
        (p.m2, p.mx2 / p.m2, p.zz2 - p.mx2**2 / p.m2),
    ]


def pinocchio_model(p):
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -p.gravity, 0.0])
    parent = 0
    for j, ((m, c, izz), offset) in enumerate(zip(_bodies(p), [0.0, p.l1], strict=True)):
        placement = pin.SE3(np.eye(3), np.array([offset, 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{j + 1}")
        inertia = pin.Inertia(m, np.array([c, 0.0, 0.0]), np.diag([izz, izz, izz]))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        parent = jid
    return model


def mujoco_model(p):
    (m1, c1, i1), (m2, c2, i2) = _bodies(p)
    xml = f"""
<mujoco model="planar_2r">
  <compiler angle="radian"/>
  <option gravity="0 {-p.gravity!r} 0" timestep="0.001"/>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 0 1" pos="0 0 0"
             armature="0" damping="0" frictionloss="0" stiffness="0"/>
      <inertial pos="{c1!r} 0 0" mass="{m1!r}" diaginertia="{i1!r} {i1!r} {i1!r}"/>
      <body name="link2" pos="{p.l1!r} 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1" pos="0 0 0"
               armature="0" damping="0" frictionloss="0" stiffness="0"/>
        <inertial pos="{c2!r} 0 0" mass="{m2!r}" diaginertia="{i2!r} {i2!r} {i2!r}"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
    return mujoco.MjModel.from_xml_string(xml)


def _full_mass_matrix(model, data, out):
    """Dense M from MuJoCo's sparse inertia (qM via mj_fullM; MuJoCo ≥ 4 takes the data)."""
    try:
        mujoco.mj_fullM(model, out, data.qM)
    except AttributeError:
        mujoco.mj_fullM(model, data, out)


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, (N, 2))
    qd = rng.normal(0.0, 2.0, (N, 2))
    qdd = rng.normal(0.0, 4.0, (N, 2))
    tau = rng.normal(0.0, 5.0, (N, 2))
    return q, qd, qdd, tau


@pytest.fixture(scope="module")
def engine(states):
    q, qd, qdd, tau = states
    s = planar_2r.system

    def one(q, v, a, t):
        return dict(
            M=rbx.mass_matrix(s, ARM, q),
            C=rbx.coriolis_matrix(s, ARM, q, v),
            G=rbx.gravity_vector(s, ARM, q),
            h=rbx.bias_force(s, ARM, q, v),
            tau=rbx.inverse_dynamics(s, ARM, q, v, a),
            qdd=rbx.forward_dynamics(s, ARM, q, v, t),
        )

    out = jax.jit(jax.vmap(one))(q, qd, qdd, tau)
    return {k: np.asarray(v) for k, v in out.items()}


def test_against_pinocchio(states, engine):
    q, qd, qdd, tau = states
    model = pinocchio_model(ARM)
    data = model.createData()
    ref = {k: np.empty_like(engine[k]) for k in ("M", "C", "G", "tau", "qdd")}
    for n in range(N):
        M = pin.crba(model, data, q[n]).copy()
        ref["M"][n] = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        ref["C"][n] = pin.computeCoriolisMatrix(model, data, q[n], qd[n])
        ref["G"][n] = pin.computeGeneralizedGravity(model, data, q[n])
        ref["tau"][n] = pin.rnea(model, data, q[n], qd[n], qdd[n])
        ref["qdd"][n] = pin.aba(model, data, q[n], qd[n], tau[n])
    for k in ref:
        np.testing.assert_allclose(engine[k], ref[k], rtol=0, atol=TOL, err_msg=k)


def test_against_mujoco(states, engine):
    q, qd, _, _ = states
    model = mujoco_model(ARM)
    data = mujoco.MjData(model)
    assert model.nv == 2
    np.testing.assert_array_equal(model.dof_armature, 0.0)
    np.testing.assert_array_equal(model.dof_damping, 0.0)
    M = np.empty((N, 2, 2))
    bias = np.empty((N, 2))
    for n in range(N):
        data.qpos[:] = q[n]
        data.qvel[:] = qd[n]
        mujoco.mj_forward(model, data)
        _full_mass_matrix(model, data, M[n])
        bias[n] = data.qfrc_bias
    np.testing.assert_allclose(engine["M"], M, rtol=0, atol=TOL)
    np.testing.assert_allclose(engine["h"], bias, rtol=0, atol=TOL)
