"""URDF loading with the standard library's XML parser.

Reads ``<link><inertial>`` (mass, origin, inertia) and ``<joint>`` (type,
parent, child, origin, axis, limit, dynamics, mimic). Visual and collision
geometry, meshes, transmissions and Gazebo tags are ignored: kinematics and
dynamics never need them, and missing mesh files are fine.
"""

from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ET
from typing import NamedTuple

import numpy as np

from ._model import Robot
from ._tree import JointSpec, LinkSpec, ModelError, build_robot


def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention for ``rpy``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(el, attr, n, default, where):
    """``n`` finite numbers from ``el``'s attribute ``attr`` (``default`` when absent)."""
    text = el.get(attr) if el is not None else None
    if text is None:
        return np.array(default, float)
    try:
        vals = np.array([float(t) for t in text.split()], float)
    except ValueError:
        msg = f"{where}: {attr}={text!r} is not a list of numbers (<{el.tag}>)"
        raise ModelError(msg) from None
    if vals.shape != (n,):
        raise ModelError(f"{where}: {attr}={text!r} must have {n} numbers (<{el.tag}>)")
    if not np.all(np.isfinite(vals)):
        raise ModelError(
            f"{where}: {attr}={text!r} of <{el.tag}> must be finite numbers (no NaN or inf)"
        )
    return vals


def _float(el, attr, default, where):
    """A finite number from ``el``'s attribute ``attr`` (``default`` when absent)."""
    text = el.get(attr) if el is not None else None
    if text is None:
        return float(default)
    try:
        val = float(text)
    except ValueError:
        raise ModelError(f"{where}: {attr}={text!r} is not a number (<{el.tag}>)") from None
    if not np.isfinite(val):
        raise ModelError(f"{where}: {attr}={text!r} of <{el.tag}> must be a finite number")
    return val


def _nonnegative(el, attr, default, where):
    val = _float(el, attr, default, where)
    if val < 0:
        raise ModelError(f"{where}: {attr}={el.get(attr)!r} of <{el.tag}> must be ≥ 0")
    return val


def _origin(el, where):
    o = el.find("origin")
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(_floats(o, "rpy", 3, [0, 0, 0], where))
    T[:3, 3] = _floats(o, "xyz", 3, [0, 0, 0], where)
    return T


def _link(el) -> LinkSpec:
    name = el.get("name")
    where = f"link {name!r}"
    inertial = el.find("inertial")
    if inertial is None:  # a massless frame (valid URDF; Pinocchio and ROS load it)
        return LinkSpec(name, 0.0, np.zeros(3), np.zeros((3, 3)))
    mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
    if mass_el is None or inertia_el is None:
        raise ModelError(f"{where}: <inertial> needs both <mass> and <inertia>")
    if mass_el.get("value") is None:
        raise ModelError(f"{where}: <mass> has no value")
    mass = _float(mass_el, "value", 0.0, where)
    k = {a: _float(inertia_el, a, 0.0, where) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array(
        [
            [k["ixx"], k["ixy"], k["ixz"]],
            [k["ixy"], k["iyy"], k["iyz"]],
            [k["ixz"], k["iyz"], k["izz"]],
        ]
    )
    T = _origin(inertial, where)
    R = T[:3, :3]
    return LinkSpec(name, mass, T[:3, 3], R @ I @ R.T)


def _joint(el) -> JointSpec:
    name, kind = el.get("name"), el.get("type")
    where = f"joint {name!r}"
    if name is None:
        raise ModelError("a <joint> has no name")
    if kind is None:
        raise ModelError(f"{where} has no type")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or parent.get("link") is None or child.get("link") is None:
        raise ModelError(f"{where} needs <parent link=...> and <child link=...>")
    axis = _floats(el.find("axis"), "xyz", 3, [1, 0, 0], where)
    if kind in ("revolute", "continuous", "prismatic"):
        norm = np.linalg.norm(axis)
        if not norm > 0:
            raise ModelError(f"{where}: axis {axis.tolist()} has zero length")
        axis = axis / norm
    spec = JointSpec(name, kind, parent.get("link"), child.get("link"), _origin(el, where), axis)
    limit = el.find("limit")
    if limit is not None:
        # the URDF spec: lower and upper default to 0 (lower = upper = 0 locks the
        # joint, as in Pinocchio); a continuous joint has no position limits
        lower, upper = _float(limit, "lower", 0.0, where), _float(limit, "upper", 0.0, where)
        if kind != "continuous":
            if lower > upper:
                raise ModelError(
                    f"{where}: <limit> lower={lower} > upper={upper} (need lower ≤ upper)"
                )
            spec.lower, spec.upper = lower, upper
        spec.velocity = _nonnegative(limit, "velocity", np.inf, where)
        spec.effort = _nonnegative(limit, "effort", np.inf, where)
    dyn = el.find("dynamics")
    spec.damping = _nonnegative(dyn, "damping", 0.0, where)
    spec.friction = _nonnegative(dyn, "friction", 0.0, where)
    mimic = el.find("mimic")
    if mimic is not None:
        if mimic.get("joint") is None:
            raise ModelError(f"{where}: <mimic> has no joint attribute")
        spec.mimic = (
            mimic.get("joint"),
            _float(mimic, "multiplier", 1.0, where),
            _float(mimic, "offset", 0.0, where),
        )
    return spec


def _read_root(source) -> tuple[ET.Element, str]:
    if isinstance(source, str) and source.lstrip().startswith("<"):
        text, origin = source, "URDF string"
    else:
        path = pathlib.Path(os.fspath(source))
        if not path.is_file():
            raise FileNotFoundError(f"URDF file not found: {path}")
        text, origin = path.read_text(), str(path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ModelError(f"malformed XML in {origin}: {e}") from None
    if root.tag != "robot":
        raise ModelError(f"{origin}: the root element is <{root.tag}>, expected <robot>")
    return root, origin


def urdf_collision_spheres(source) -> tuple[tuple[str, float, tuple[float, float, float]], ...]:
    """The ``<collision>`` spheres of a URDF: (link, radius [m], centre in the link frame
    [m]) for each, in file order; other collision geometry (boxes, cylinders, meshes) is
    not returned.

    Args:
        source: a path to a ``.urdf`` file, or the XML text itself.

    Raises:
        ModelError: malformed XML, or a sphere whose radius is missing or not > 0.
    """
    root, origin = _read_root(source)
    out = []
    for link in root.findall("link"):
        name = link.get("name")
        for col in link.findall("collision"):
            sphere = col.find("geometry/sphere")
            if sphere is None:
                continue
            where = f"{origin}: link {name!r} collision sphere"
            radius = _float(sphere, "radius", 0.0, where)
            if not radius > 0:
                raise ModelError(f"{where}: radius = {sphere.get('radius')!r} must be > 0")
            xyz = _floats(col.find("origin"), "xyz", 3, (0.0, 0.0, 0.0), where)
            out.append((name, radius, tuple(float(x) for x in xyz)))
    return tuple(out)


class Visual(NamedTuple):
    """One ``<visual>`` of a URDF link.

    Attributes:
        link: the link's name.
        geometry: ``"box"``, ``"cylinder"``, ``"sphere"`` or ``"mesh"``.
        size: box (x, y, z) edge lengths, cylinder (radius, length), sphere (radius,) [m];
            a mesh's (sx, sy, sz) scale.
        origin: the geometry's pose in the link frame, shape ``(4, 4)`` [m].
        rgba: colour (r, g, b, a) in [0, 1], from the visual's ``<material>`` or the
            robot-level material it names; None when the file gives none.
        mesh: a mesh's filename as written (``package://…``, relative or absolute), else "".
        mesh_path: the mesh file found on disk, or None (not found, or not a mesh).
        mesh_data: a mesh's (vertices ``(V, 3)`` [m], faces ``(F, 3)``) when the model
            holds them (MJCF, compiled by MuJoCo), else None.

    ``geometry`` is also ``"capsule"`` (radius, length between the caps' centres) or
    ``"ellipsoid"`` (three radii) for an MJCF.
    """

    link: str
    geometry: str
    size: tuple[float, ...]
    origin: np.ndarray
    rgba: tuple[float, float, float, float] | None
    mesh: str
    mesh_path: pathlib.Path | None
    mesh_data: tuple[np.ndarray, np.ndarray] | None = None


_VISUAL_ATTRIBUTES = {
    "box": ("size",),
    "cylinder": ("radius", "length"),
    "sphere": ("radius",),
    "mesh": ("filename",),
}


def _mesh_file(filename: str, base: pathlib.Path | None, package_dirs) -> pathlib.Path | None:
    """Where ``filename`` is on disk: ``package://pkg/rest`` under each search folder as
    ``pkg/rest`` or ``rest``; ``file://`` and plain paths as given or beside the URDF."""
    search = [pathlib.Path(d) for d in package_dirs]
    if base is not None:
        search += [base, *base.parents][:4]
    search += [pathlib.Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(":") if d]
    if filename.startswith("package://"):
        rest = filename.removeprefix("package://")
        pkg, _, tail = rest.partition("/")
        candidates = [d / rest for d in search] + [d / tail for d in search]
    else:
        p = pathlib.Path(filename.removeprefix("file://"))
        candidates = [p] if p.is_absolute() else [d / p for d in search]
    return next((c.resolve() for c in candidates if c.is_file()), None)


def urdf_visuals(source, *, package_dirs=()) -> tuple[Visual, ...]:
    """The ``<visual>`` geometry of every link of a URDF, in file order.

    Mesh files are looked for as :class:`Visual` says (``package://`` under
    ``package_dirs``, the URDF's folder and three above it, then ``ROS_PACKAGE_PATH``);
    one not found keeps its filename with ``mesh_path=None``, so a viewer can say which
    and draw the rest.

    Args:
        source: a path to a ``.urdf`` file, or the XML text itself.
        package_dirs: folders to search for ``package://`` meshes.

    Raises:
        ModelError: malformed XML, a visual without geometry, or a size that is missing,
            not a number or not > 0 (naming the link and attribute).
    """
    root, origin = _read_root(source)
    base = None if origin == "URDF string" else pathlib.Path(origin).resolve().parent
    colours = {}
    for mat in root.findall("material"):
        c = mat.find("color")
        if mat.get("name") and c is not None:
            colours[mat.get("name")] = tuple(_floats(c, "rgba", 4, [1, 1, 1, 1], "material"))
    out = []
    for link in root.findall("link"):
        name = link.get("name")
        for vis in link.findall("visual"):
            where = f"{origin}: link {name!r} visual"
            geom = vis.find("geometry")
            shape = None if geom is None else next(iter(geom), None)
            if shape is None:
                raise ModelError(f"{where}: <geometry> has no shape")
            kind = shape.tag
            needed = _VISUAL_ATTRIBUTES.get(kind)
            if needed is None:
                raise ModelError(f"{where}: unknown geometry <{kind}>")
            missing = [a for a in needed if shape.get(a) is None]
            if missing:
                raise ModelError(f"{where}: <{kind}> has no {' or '.join(missing)}")
            if kind == "box":
                size = tuple(_floats(shape, "size", 3, [0, 0, 0], where))
            elif kind == "cylinder":
                size = (_float(shape, "radius", -1, where), _float(shape, "length", -1, where))
            elif kind == "sphere":
                size = (_float(shape, "radius", -1, where),)
            else:
                size = tuple(_floats(shape, "scale", 3, [1, 1, 1], where))
            if not all(s > 0 for s in size):
                raise ModelError(f"{where}: <{kind}> sizes {size} must all be > 0")
            mat = vis.find("material")
            rgba = None
            if mat is not None:
                c = mat.find("color")
                rgba = (
                    tuple(_floats(c, "rgba", 4, [1, 1, 1, 1], where))
                    if c is not None
                    else colours.get(mat.get("name"))
                )
            mesh = shape.get("filename", "") if kind == "mesh" else ""
            path = _mesh_file(mesh, base, package_dirs) if mesh else None
            rgba = None if rgba is None else tuple(float(x) for x in rgba)
            out.append(
                Visual(
                    name, kind, tuple(float(s) for s in size), _origin(vis, where), rgba, mesh, path
                )
            )
    return tuple(out)


def load_urdf(source, *, floating_base: bool = False, mimic: bool = True, dtype=None) -> Robot:
    """Load a robot from URDF, its root link fixed to the world or free.

    Args:
        source: a path to a ``.urdf`` file, or the XML text itself.
        floating_base: if True, the root link moves freely (a free-flyer root joint, as
            Pinocchio's ``buildModelFromUrdf(path, JointModelFreeFlyer())``): q gains the
            base pose (position, quaternion (x, y, z, w)) in front and v the base twist
            (:attr:`Robot.floating_base`). A URDF cannot say this itself, so the default
            (False) bolts the root link to the world, as Pinocchio's default does. A file
            whose root is a massless link joined to the robot by one ``floating`` joint
            (the "world → base" idiom) loads with that joint as the free-flyer either way.
        mimic: if True (default), a ``<mimic>`` joint follows its master exactly
            (θ = multiplier · q_master + offset) and owns no coordinate; if
            False it becomes an independent coordinate (as most parsers do).
        dtype: dtype of the default params (default: JAX's default float).

    Returns:
        a :class:`Robot` whose coordinates are ordered as Pinocchio orders the
        same file (depth first, each link's child joints by name; see
        :class:`Robot`); ``robot.params`` holds the file's masses, centres of
        mass, inertias (rotated from the ``<inertial><origin>`` frame into the
        link frame), joint damping and friction; armature and joint springs are 0
        (URDF has neither).

    A link without ``<inertial>`` is a massless frame (mass 0, zero inertia). An
    inertia tensor slightly outside the physical set (a rounded file, within
    ``max(1e-6 · λ_max, 1e-7 kg·m²)``) is replaced by the nearest physical tensor
    with an :class:`InertiaWarning` naming the link.

    Raises:
        ModelError (a ValueError) naming the link or joint (and the attribute and
        value, for numbers) for malformed XML, unsupported joint types (planar, and
        floating joints anywhere but at a massless root), unknown link references,
        duplicate names, numbers that do not parse or are not finite, negative masses,
        velocity or effort limits, damping or friction, inertia tensors that are not
        physical, and joints that move no inertia; FileNotFoundError for a missing file.
    """
    root, _ = _read_root(source)
    links = [_link(el) for el in root.findall("link")]
    for el in root.findall("link"):
        if el.get("name") is None:
            raise ModelError("a <link> has no name")
    joints = [_joint(el) for el in root.findall("joint")]
    if not mimic:
        for j in joints:
            j.mimic = None
    links, joints, floating_base = _floating_root(links, joints, floating_base)
    name = root.get("name") or "robot"
    return build_robot(name, links, joints, floating_base=floating_base, dtype=dtype)


def _floating_root(links, joints, floating_base):
    """The "world → base" idiom: a ``floating`` joint from a massless root link that holds
    nothing else becomes the free-flyer (the root link and the joint are dropped); any
    other ``floating`` joint is refused, naming it."""
    floating = [j for j in joints if j.kind == "floating"]
    if not floating:
        return links, joints, floating_base
    children = {lk.name for lk in links} - {j.child for j in joints}
    j = floating[0]
    root = next((lk for lk in links if lk.name == j.parent), None)
    others = [k for k in joints if k.parent == j.parent and k is not j]
    if len(floating) > 1 or root is None or j.parent not in children or others or root.mass:
        raise ModelError(
            f"joint {j.name!r} has type 'floating' below the root: rbx supports one floating "
            f"joint, from a massless root link with no other child (or floating_base=True on "
            f"a file without it)"
        )
    if not np.allclose(j.origin, np.eye(4), atol=0):
        raise ModelError(
            f"joint {j.name!r}: a floating root joint must have the identity <origin> (q holds "
            f"the base pose in the world), got {np.asarray(j.origin).tolist()}"
        )
    links = [lk for lk in links if lk.name != j.parent]
    return links, [k for k in joints if k is not j], True
