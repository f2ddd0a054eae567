"""MJCF loading through MuJoCo's own compiler (the optional ``mujoco`` extra).

MuJoCo compiles the file (includes, defaults, ``<compiler angle>``, fromto,
inertia from geoms); the compiled tree is read back into the same
:class:`Robot` a URDF gives. A MuJoCo body's joints act at their anchors
``jnt_pos`` in the body frame, one after the other:

    T_body = T_parent · X_body · Π_t Trans(p_t) Rot(a_t, θ_t) Trans(−p_t)

so each joint gets a massless frame link ``"<body>/<joint>"`` at its anchor
and the body itself hangs from the last one by a fixed joint (which the tree
merges). A joint's ``ref`` becomes its offset θ = q − ref (MuJoCo moves a body
by qpos − qpos0), so q is MuJoCo's qpos. Hinge and slide joints, and one free
joint on the world's only child (a floating base, in Pinocchio's layout); ball
joints, other free joints, equality constraints and every attribute that changes
the dynamics in a way rbx cannot represent are a clear error naming them (see
:func:`load_mjcf`).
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


def _refuse_unsupported(mujoco, m, name_of):
    """ModelError naming the element and attribute of anything in the compiled model that
    changes the dynamics and that rbx cannot represent (see :func:`load_mjcf`)."""
    obj = mujoco.mjtObj
    if m.neq:
        raise ModelError(
            f"equality constraint {name_of(obj.mjOBJ_EQUALITY, 0)!r}: "
            "MJCF equality constraints are not supported"
        )
    if getattr(m, "nplugin", 0):
        raise ModelError("the model uses an engine plugin (<plugin>): plugins are not supported")
    for attr in ("density", "viscosity"):
        if float(getattr(m.opt, attr)) != 0:
            raise ModelError(
                f"<option {attr}={float(getattr(m.opt, attr))}>: fluid forces are not "
                f"supported (need {attr} = 0)"
            )
    if np.any(np.asarray(m.opt.wind) != 0):
        raise ModelError(f"<option wind={list(m.opt.wind)}>: fluid forces are not supported")
    for b in range(m.nbody):
        if m.body_gravcomp[b] != 0:
            raise ModelError(
                f"body {name_of(obj.mjOBJ_BODY, b)!r}: gravcomp={float(m.body_gravcomp[b])} "
                f"(gravity compensation) is not supported (need 0)"
            )
    for t in range(m.ntendon):
        where = f"tendon {name_of(obj.mjOBJ_TENDON, t)!r}"
        for attr, values in (
            ("stiffness", m.tendon_stiffness[t]),
            ("damping", m.tendon_damping[t]),
            ("frictionloss", m.tendon_frictionloss[t]),
            ("armature", getattr(m, "tendon_armature", np.zeros(m.ntendon))[t]),
        ):
            if np.any(np.asarray(values) != 0):
                raise ModelError(
                    f"{where}: {attr}={float(values)} acts on the joints through the tendon, "
                    f"which rbx does not model (need 0)"
                )
        if m.tendon_limited[t]:
            raise ModelError(f"{where}: limited tendons are not supported")
    for t in range(m.njnt):
        where = f"joint {name_of(obj.mjOBJ_JOINT, t)!r}"
        d = m.jnt_dofadr[t]
        checks = (
            ("stiffness (polynomial terms b, c)", getattr(m, "jnt_stiffnesspoly", None), t),
            ("damping (polynomial terms)", getattr(m, "dof_dampingpoly", None), d),
            ("springyield (a plastic spring)", getattr(m, "jnt_springyield", None), t),
        )
        for attr, table, i in checks:
            if table is not None and np.any(np.asarray(table[i]) != 0):
                raise ModelError(
                    f"{where}: {attr} = {np.asarray(table[i]).tolist()} is not supported "
                    f"(rbx's joint spring and damper are linear; need 0)"
                )
        if m.jnt_limited[t] and m.jnt_margin[t] != 0:
            raise ModelError(
                f"{where}: margin={float(m.jnt_margin[t])} makes MuJoCo's limit constraint act "
                f"inside range; rbx keeps the range as data and applies no limit force "
                f"(need margin = 0)"
            )
        if m.jnt_actfrclimited[t]:
            lo, hi = (float(v) for v in m.jnt_actfrcrange[t])
            if lo != -hi:
                raise ModelError(
                    f"{where}: actuatorfrcrange=[{lo}, {hi}] is not symmetric; rbx's effort "
                    f"limit is a magnitude |τ| ≤ effort (need lower = −upper)"
                )


def _free_body(mujoco, m, name_of):
    """The body of the model's ``freejoint`` (``None`` without one): it must be a child of
    the world, its only joint, and the world's only child (one floating robot per model)."""
    free = [t for t in range(m.njnt) if int(m.jnt_type[t]) == int(mujoco.mjtJoint.mjJNT_FREE)]
    if not free:
        return None
    t = free[0]
    jname = name_of(mujoco.mjtObj.mjOBJ_JOINT, t)
    b = int(m.jnt_bodyid[t])
    roots = [k for k in range(1, m.nbody) if int(m.body_parentid[k]) == 0]
    if len(free) > 1 or int(m.body_parentid[b]) != 0 or m.body_jntnum[b] != 1 or roots != [b]:
        raise ModelError(
            f"joint {jname!r}: rbx supports one free joint, alone on the world's only child "
            f"body (a floating-base robot); this model has {len(free)} free joint(s) and "
            f"{len(roots)} bodies on the world"
        )
    return b


def load_mjcf(source, *, dtype=None) -> Robot:
    """Load a robot from MJCF (a path or the XML text) via MuJoCo's compiler.

    The robot's q is MuJoCo's ``qpos`` (same order, same values). Read from the
    compiled model, per hinge or slide joint:

    - ``ref`` (``qpos0``): MuJoCo defines the body frames at qpos = ref and moves
      a body by qpos − ref, so the joint gets the offset θ = q − ref;
    - ``stiffness`` (``jnt_stiffness``) and ``springref`` (``qpos_spring``): the
      spring ½ k (q − springref)², i.e. ``params.stiffness`` = k and
      ``params.spring_reference`` = springref − ref (in θ); ``springdamper`` is
      compiled into both by MuJoCo;
    - ``damping`` (``dof_damping``), ``armature`` (``dof_armature``) and
      ``frictionloss`` (``dof_frictionloss``, as Coulomb friction f sign θ̇:
      MuJoCo's dry friction is a soft constraint bounded by f, equal to it once
      the joint slides fast enough to saturate it);
    - ``range`` where ``limited`` (``robot.limits``, data: no limit force), and a
      symmetric ``actuatorfrcrange`` [−e, e] where ``actuatorfrclimited`` as the
      effort limit e;
    - ``<option gravity>``; the disable flags ``gravity``, ``spring``, ``damper``,
      ``frictionloss`` and ``constraint`` zero what they disable.

    A ``<freejoint>`` (a free joint) on the world's only child body makes that body a
    floating base (:attr:`Robot.floating_base`). rbx then uses Pinocchio's layout, not
    MuJoCo's: q = (p, x, y, z, w, joints) where ``qpos`` = (p, w, x, y, z, joints), and
    v = (Rᵀ ν_world, ω_body, joints) where ``qvel`` = (ν_world, ω_body, joints), ν the
    velocity of the body origin; τ's base part likewise (base-frame force, then moment).

    Not read, because they are not the joint's dynamics: ``group``, ``user``,
    ``solref``/``solimp``, ``timestep`` and the integrator, actuators (their
    ``gear``, gains and biases: τ is the generalised joint force, MuJoCo's
    ``qfrc_applied``), geoms and contacts. Refused with a ModelError naming the
    element and the attribute: ball joints, free joints elsewhere, equality
    constraints, plugins, fluid forces (``density``, ``viscosity``, ``wind``), body
    ``gravcomp``, tendons with stiffness, damping, frictionloss, armature or
    limits, joints with polynomial stiffness or damping terms, ``springyield``,
    a limit ``margin`` or an asymmetric ``actuatorfrcrange``.
    """
    mujoco, m = _compile(source)
    name_of = lambda kind, i: mujoco.mj_id2name(m, kind, i) or f"{kind.name[6:].lower()}{i}"
    _refuse_unsupported(mujoco, m, name_of)
    off = int(m.opt.disableflags)
    flag = lambda name: bool(off & int(getattr(mujoco.mjtDisableBit, name)))
    no_friction = flag("mjDSBL_FRICTIONLOSS") or flag("mjDSBL_CONSTRAINT")
    kinds = {
        int(mujoco.mjtJoint.mjJNT_HINGE): "revolute",
        int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic",
    }
    free_body = _free_body(mujoco, m, name_of)
    links = []
    if free_body is None:
        links.append(
            LinkSpec(name_of(mujoco.mjtObj.mjOBJ_BODY, 0), 0.0, np.zeros(3), np.zeros((3, 3)))
        )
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
        if b == free_body:  # the floating base: the root link, placed by q
            continue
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
            if m.jnt_actfrclimited[t]:
                spec.effort = float(m.jnt_actfrcrange[t][1])
            d, a = m.jnt_dofadr[t], m.jnt_qposadr[t]
            ref = float(m.qpos0[a])
            spec.offset = -ref  # θ = qpos − ref
            if not flag("mjDSBL_SPRING"):
                spec.stiffness = float(m.jnt_stiffness[t])
                spec.spring_reference = float(m.qpos_spring[a]) - ref
            if not flag("mjDSBL_DAMPER"):
                spec.damping = float(m.dof_damping[d])
            if not no_friction:
                spec.friction = float(m.dof_frictionloss[d])
            spec.armature = float(m.dof_armature[d])
            joints.append(spec)
            parent, X, back = frame, np.eye(4), -m.jnt_pos[t]
        joints.append(
            JointSpec(f"{body}/fixed", "fixed", parent, body, X @ _transform(p=back), np.zeros(3))
        )
    robot = build_robot(
        "mjcf",
        links,
        joints,
        sibling_order="file",
        floating_base=free_body is not None,
        dtype=dtype,
    )
    g = np.zeros(3) if flag("mjDSBL_GRAVITY") else np.asarray(m.opt.gravity, float)
    return robot.replace(params=robot.params.replace(gravity=robot.params.gravity * 0 + g))


def mjcf_visuals(source, *, groups=(0, 1, 2)) -> tuple:
    """The geoms of an MJCF as :class:`rbx.robots.Visual` s, compiled by MuJoCo, in its
    geom order: boxes (full edge lengths), spheres, cylinders and capsules (radius, full
    length), ellipsoids (radii) and meshes (their compiled vertices and faces in
    ``mesh_data``), each in its body's frame (the link of that name in
    :func:`load_mjcf`'s robot). Planes and height fields are left out, and so are geoms
    outside ``groups`` (MuJoCo's viewer shows groups 0–2).

    Raises:
        ImportError without MuJoCo; ModelError if MuJoCo cannot compile the file.
    """
    from ._urdf import Visual

    mujoco, m = _compile(source)
    name_of = lambda kind, i: mujoco.mj_id2name(m, kind, i) or f"{kind.name[6:].lower()}{i}"
    G = mujoco.mjtGeom
    out = []
    for g in range(m.ngeom):
        if int(m.geom_group[g]) not in groups:
            continue
        kind, size = int(m.geom_type[g]), m.geom_size[g]
        data = None
        if kind == G.mjGEOM_BOX:
            geometry, dims = "box", 2 * size
        elif kind == G.mjGEOM_SPHERE:
            geometry, dims = "sphere", size[:1]
        elif kind in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
            geometry = "cylinder" if kind == G.mjGEOM_CYLINDER else "capsule"
            dims = (size[0], 2 * size[1])
        elif kind == G.mjGEOM_ELLIPSOID:
            geometry, dims = "ellipsoid", size
        elif kind == G.mjGEOM_MESH:
            i = int(m.geom_dataid[g])
            v0, nv = int(m.mesh_vertadr[i]), int(m.mesh_vertnum[i])
            f0, nf = int(m.mesh_faceadr[i]), int(m.mesh_facenum[i])
            data = (m.mesh_vert[v0 : v0 + nv].copy(), m.mesh_face[f0 : f0 + nf].copy())
            geometry, dims = "mesh", (1.0, 1.0, 1.0)
        else:  # planes and height fields: the ground, not the robot
            continue
        body = name_of(mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
        origin = _transform(_quat_matrix(*m.geom_quat[g]), m.geom_pos[g])
        rgba = tuple(float(c) for c in m.geom_rgba[g])
        dims = tuple(float(d) for d in dims)
        out.append(Visual(body, geometry, dims, origin, rgba, "", None, data))
    return tuple(out)
