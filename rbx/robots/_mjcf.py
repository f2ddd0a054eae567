"""MJCF loading through MuJoCo's own compiler (the optional ``mujoco`` extra).

MuJoCo compiles the file (includes, defaults, ``<compiler angle>``, fromto,
inertia from geoms); the compiled tree is read back into the same
:class:`Robot` a URDF gives. A MuJoCo body's joints act at their anchors
``jnt_pos`` in the body frame, one after the other:

    T_body = T_parent · X_body · Π_t Trans(p_t) Rot(a_t, θ_t) Trans(−p_t)

so each joint gets a massless frame link ``"<body>/<joint>"`` at its anchor
and the body itself hangs from the last one by a fixed joint (which the tree
merges). Hinge and slide joints of fixed-base models only: ball and free
joints and equality constraints are a clear error naming them.
"""

from __future__ import annotations

import os

import numpy as np

from ._model import Robot
from ._tree import JointSpec, LinkSpec, ModelError, build_robot


def _quat_matrix(w, x, y, z):
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(R=None, p=None):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _compile(source):
    try:
        import mujoco
    except ImportError:
        raise ImportError("load_mjcf needs MuJoCo: pip install 'rbx[mujoco]'") from None
    text = os.fspath(source) if not isinstance(source, str) else source
    try:
        if text.lstrip().startswith("<"):
            return mujoco, mujoco.MjModel.from_xml_string(text)
        if not os.path.isfile(text):
            raise FileNotFoundError(f"MJCF file not found: {text}")
        return mujoco, mujoco.MjModel.from_xml_path(text)
    except ValueError as e:
        raise ModelError(f"MuJoCo could not compile the model: {e}") from None


def load_mjcf(source, *, dtype=None) -> Robot:
    """Load a fixed-base robot from MJCF (a path or the XML text) via MuJoCo's compiler.

    Inertias, joint damping (``dof_damping``), Coulomb friction
    (``dof_frictionloss``), armature and gravity come from the compiled model.
    """
    mujoco, m = _compile(source)
    name_of = lambda kind, i: mujoco.mj_id2name(m, kind, i) or f"{kind.name[6:].lower()}{i}"
    if m.neq:
        raise ModelError(
            f"equality constraint {name_of(mujoco.mjtObj.mjOBJ_EQUALITY, 0)!r}: "
            "MJCF equality constraints are not supported"
        )
    kinds = {
        int(mujoco.mjtJoint.mjJNT_HINGE): "revolute",
        int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic",
    }
    links = [LinkSpec(name_of(mujoco.mjtObj.mjOBJ_BODY, 0), 0.0, np.zeros(3), np.zeros((3, 3)))]
    joints = []
    for b in range(1, m.nbody):
        body = name_of(mujoco.mjtObj.mjOBJ_BODY, b)
        R = _quat_matrix(*m.body_iquat[b])
        links.append(
            LinkSpec(
                body,
                float(m.body_mass[b]),
                m.body_ipos[b].copy(),
                R @ np.diag(m.body_inertia[b]) @ R.T,
            )
        )
        parent = name_of(mujoco.mjtObj.mjOBJ_BODY, int(m.body_parentid[b]))
        X = _transform(_quat_matrix(*m.body_quat[b]), m.body_pos[b])
        back = np.zeros(3)  # −p of the previous joint's anchor
        for t in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            jname = name_of(mujoco.mjtObj.mjOBJ_JOINT, t)
            if int(m.jnt_type[t]) not in kinds:
                raise ModelError(f"joint {jname!r}: only hinge and slide joints are supported")
            frame = f"{body}/{jname}"
            links.append(LinkSpec(frame, 0.0, np.zeros(3), np.zeros((3, 3))))
            spec = JointSpec(
                jname,
                kinds[int(m.jnt_type[t])],
                parent,
                frame,
                X @ _transform(p=back + m.jnt_pos[t]),
                m.jnt_axis[t] / np.linalg.norm(m.jnt_axis[t]),
            )
            if m.jnt_limited[t]:
                spec.lower, spec.upper = (float(v) for v in m.jnt_range[t])
            d = m.jnt_dofadr[t]
            spec.damping, spec.friction = float(m.dof_damping[d]), float(m.dof_frictionloss[d])
            spec.armature = float(m.dof_armature[d])
            joints.append(spec)
            parent, X, back = frame, np.eye(4), -m.jnt_pos[t]
        joints.append(
            JointSpec(f"{body}/fixed", "fixed", parent, body, X @ _transform(p=back), np.zeros(3))
        )
    robot = build_robot("mjcf", links, joints, sibling_order="file", dtype=dtype)
    g = np.asarray(m.opt.gravity, float)
    return robot.replace(params=robot.params.replace(gravity=robot.params.gravity * 0 + g))
