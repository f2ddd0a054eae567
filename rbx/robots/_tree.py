"""From a parsed model description (links, joints) to a validated :class:`Robot`.

Shared by the URDF and MJCF loaders: they produce :class:`LinkSpec` and
:class:`JointSpec` records; :func:`build_robot` checks the tree (one root, no
cycles, known names, supported joints, physical inertias), orders it depth
first, merges fixed joints into bodies and reads the default params.

**Order.** Links are visited depth first (pre-order) from the root, so every
parent precedes its children, and the coordinates q follow the moving joints
in that order. Among the child joints of one link the order is either their
names' (``sibling_order="name"``, code-point order, which is the byte order of
their UTF-8 text: what urdfdom, and so Pinocchio's URDF parser, does) or the
order of declaration (``"file"``: MuJoCo's compiled tree, whose ``qpos``
follows the XML).
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from ._kinematics import host_link_poses
from ._model import PRISMATIC, REVOLUTE, Body, JointLimits, Robot, RobotParams
from ._topology import host_body_frames

MOVING = ("revolute", "continuous", "prismatic")
UNSUPPORTED = ("floating", "planar", "spherical", "ball", "free")


class ModelError(ValueError):
    """A robot description rbx cannot use; the message names the link or joint."""


@dataclasses.dataclass
class LinkSpec:
    name: str
    mass: float  # [kg]; 0 for a massless frame
    com: np.ndarray  # (3,) in the link frame
    inertia: np.ndarray  # (3, 3) about the CoM, link-frame axes


@dataclasses.dataclass
class JointSpec:
    name: str
    kind: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,)
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf
    effort: float = np.inf
    damping: float = 0.0
    friction: float = 0.0
    armature: float = 0.0
    stiffness: float = 0.0  # spring ½ k (θ − spring_reference)²
    spring_reference: float = 0.0  # in θ (the joint's motion from its origin)
    offset: float = 0.0  # θ = q + offset for a joint with its own coordinate
    mimic: tuple[str, float, float] | None = None  # (master, multiplier, offset)


class InertiaWarning(UserWarning):
    """A link's inertia tensor was slightly outside the physical set (rounding in the
    file) and was replaced by the nearest physical tensor; the message names the
    link and the correction."""


# An inertia tensor whose principal moments miss the physical set by at most
# max(INERTIA_RTOL · λ_max, INERTIA_ATOL) is a rounded physical tensor: accepted,
# projected onto the set, with an InertiaWarning. 1e-6 relative is what printing
# six or seven significant digits leaves; 1e-7 kg·m² absolute is what printing
# seven decimals in kg·m² leaves (each eigenvalue moves by at most the spectral
# norm of the rounding error, ≤ 3 × half a unit of the last digit), and is the
# inertia of 10 g at 3 mm, below anything a robot's dynamics resolves. Beyond
# it the tensor is refused. Violations below 1e-9 · λ_max (floating-point
# rounding of the eigenvalues) are accepted unchanged, without a warning.
INERTIA_RTOL = 1e-6
INERTIA_ATOL = 1e-7  # kg·m²
_SILENT_RTOL = 1e-9
# principal moments λ are physical exactly when A λ ≥ 0: the second moments
# J_i = (λ_j + λ_k − λ_i)/2 of some mass distribution are non-negative (the
# triangle inequalities, which imply λ ≥ 0)
_TRIANGLE = np.array([[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0]])


def _nearest_principal_moments(lam: np.ndarray) -> np.ndarray:
    """Euclidean projection of λ ``(3,)`` onto the cone {A λ ≥ 0}: the closest of the
    projections onto each face (active set) that is feasible."""
    best, best_d = np.zeros(3), float(lam @ lam)  # all three active: the apex 0
    for active in ([0], [1], [2], [0, 1], [0, 2], [1, 2], []):
        A = _TRIANGLE[active]
        x = lam - A.T @ np.linalg.solve(A @ A.T, A @ lam) if active else lam
        if np.all(_TRIANGLE @ x >= -1e-15 * max(np.abs(lam).max(), 1e-300)):
            d = float((x - lam) @ (x - lam))
            if d < best_d:
                best, best_d = x, d
    return best


def check_inertia(link: LinkSpec, *, tol: float = _SILENT_RTOL) -> np.ndarray:
    """The link's inertia tensor if it is physical, else the nearest physical one
    (a slightly off tensor, see ``INERTIA_RTOL``), else ModelError naming the link.

    Physical: m ≥ 0 finite, a finite centre of mass, I finite and symmetric with
    principal moments obeying the triangle inequalities I₁ + I₂ ≥ I₃ (which imply
    I ≥ 0), and no inertia without mass. A tensor within
    max(``INERTIA_RTOL`` · λ_max, ``INERTIA_ATOL``) of that set is replaced by its
    nearest point in the Frobenius norm (same principal axes, the principal moments
    projected onto the set) with an :class:`InertiaWarning`.

    Violations up to ``tol`` · λ_max (rounding of the eigenvalues) are accepted
    unchanged, without a warning.

    Returns:
        the inertia to use, ``(3, 3)`` [kg·m²].
    """
    m, I = link.mass, np.asarray(link.inertia, float)
    where = f"link {link.name!r}"
    if not np.isfinite(m) or m < 0:
        raise ModelError(f"{where}: mass must be ≥ 0 (and finite), got {m}")
    if not np.all(np.isfinite(I)):
        raise ModelError(f"{where}: inertia must be finite, got {I.tolist()}")
    if not np.all(np.isfinite(link.com)):
        raise ModelError(f"{where}: centre of mass must be finite, got {list(link.com)}")
    scale = max(float(np.abs(I).max()), 1e-300)
    if np.abs(I - I.T).max() > tol * scale:
        raise ModelError(f"{where}: inertia tensor is not symmetric: {I.tolist()}")
    if m == 0 and np.abs(I).max() > 0:
        raise ModelError(f"{where}: mass 0 with a non-zero inertia tensor {I.tolist()}")
    ev, vec = np.linalg.eigh(0.5 * (I + I.T))
    lam_max = max(float(np.abs(ev).max()), 1e-300)
    negative, triangle = -ev[0], ev[2] - ev[0] - ev[1]
    violation = max(negative, triangle)
    if violation <= tol * lam_max:
        return I
    tol = max(INERTIA_RTOL * lam_max, INERTIA_ATOL)
    if violation > tol:
        what = (
            f"has a negative principal moment {ev[0]:.6g}"
            if negative > 0
            else f"has principal moments {ev.tolist()} that violate the triangle inequality "
            f"I1 + I2 >= I3 by {triangle:.3g}"
        )
        raise ModelError(
            f"{where}: inertia tensor {what} [kg·m²], beyond the rounding tolerance "
            f"max({INERTIA_RTOL:g}·λ_max, {INERTIA_ATOL:g}) = {tol:.3g}"
        )
    lam = _nearest_principal_moments(ev)
    fixed = vec @ np.diag(lam) @ vec.T
    warnings.warn(
        f"{where}: inertia tensor with principal moments {ev.tolist()} is outside the "
        f"physical set by {violation:.3g} kg·m² (rounding, within max({INERTIA_RTOL:g}·λ_max, "
        f"{INERTIA_ATOL:g})); replaced by the nearest physical tensor, principal moments "
        f"{lam.tolist()} (Frobenius change {np.linalg.norm(fixed - I):.3g})",
        InertiaWarning,
        stacklevel=4,
    )
    return fixed


def check_joint(j: JointSpec) -> None:
    """Raise ModelError naming the joint and the attribute for a number it cannot have:
    a non-finite origin or axis, NaN limits, lower > upper, negative (or NaN)
    velocity and effort limits, damping, friction or armature, a non-finite mimic
    multiplier or offset."""
    where = f"joint {j.name!r}"
    if not np.all(np.isfinite(j.origin)):
        raise ModelError(f"{where}: origin must be finite, got {np.asarray(j.origin).tolist()}")
    if not np.all(np.isfinite(j.axis)):
        raise ModelError(f"{where}: axis must be finite, got {np.asarray(j.axis).tolist()}")
    if np.isnan(j.lower) or np.isnan(j.upper) or j.lower == np.inf or j.upper == -np.inf:
        raise ModelError(
            f"{where}: position limits lower={j.lower}, upper={j.upper} must be numbers "
            f"(±inf only for no limit on that side)"
        )
    if j.lower > j.upper:
        raise ModelError(f"{where}: lower limit {j.lower} > upper limit {j.upper}")
    for attr in ("velocity", "effort"):
        v = getattr(j, attr)
        if not v >= 0:
            raise ModelError(f"{where}: {attr} limit {v} must be ≥ 0 (inf for none)")
    for attr in ("damping", "friction", "armature", "stiffness"):
        v = getattr(j, attr)
        if not (np.isfinite(v) and v >= 0):
            raise ModelError(f"{where}: {attr} {v} must be a finite number ≥ 0")
    for attr in ("spring_reference", "offset"):
        if not np.isfinite(getattr(j, attr)):
            raise ModelError(f"{where}: {attr} {getattr(j, attr)} must be finite")
    if j.mimic is not None and not np.all(np.isfinite(j.mimic[1:])):
        raise ModelError(
            f"{where}: mimic multiplier={j.mimic[1]}, offset={j.mimic[2]} must be finite"
        )


def _children_and_root(links, joints, sibling_order):
    names = [lk.name for lk in links]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ModelError(f"link {dup!r} is defined twice")
    jnames = [j.name for j in joints]
    if len(set(jnames)) != len(jnames):
        dup = next(n for n in jnames if jnames.count(n) > 1)
        raise ModelError(f"joint {dup!r} is defined twice (joint names must be unique)")
    known = set(names)
    child_of = {}
    for j in joints:
        if j.kind in UNSUPPORTED:
            raise ModelError(
                f"joint {j.name!r} has type {j.kind!r}: rbx supports revolute, continuous, "
                f"prismatic and fixed joints, and a free-flying root link "
                f"(load_urdf(..., floating_base=True), an MJCF <freejoint>)"
            )
        if j.kind not in MOVING + ("fixed",):
            raise ModelError(f"joint {j.name!r} has unknown type {j.kind!r}")
        for end in (j.parent, j.child):
            if end not in known:
                raise ModelError(f"joint {j.name!r} refers to unknown link {end!r}")
        if j.child in child_of:
            raise ModelError(
                f"link {j.child!r} is the child of two joints, {child_of[j.child].name!r} "
                f"and {j.name!r} (closed loops are not supported)"
            )
        child_of[j.child] = j
    roots = [n for n in names if n not in child_of]
    if len(roots) != 1:
        raise ModelError(f"the model must have exactly one root link, found {roots or 'none'}")
    children = {n: [] for n in names}
    for j in joints:
        children[j.parent].append(j)
    if sibling_order == "name":
        for n in names:
            children[n].sort(key=lambda j: j.name)
    return roots[0], children, child_of


def _depth_first(root, children, n_links):
    order, stack, seen = [], [(root, None)], set()
    while stack:
        name, joint = stack.pop()
        if name in seen:
            raise ModelError(f"the kinematic graph has a cycle through link {name!r}")
        seen.add(name)
        order.append((name, joint))
        for j in reversed(children[name]):
            stack.append((j.child, j))
    if len(order) != n_links:
        missing = set(children) - seen
        raise ModelError(f"links not connected to the root: {sorted(missing)}")
    return order


def _coordinates(order):
    joints = [j for _, j in order if j is not None and j.kind in MOVING]
    by_name = {j.name: j for j in joints}
    coords = [j for j in joints if j.mimic is None]
    index = {j.name: i for i, j in enumerate(coords)}
    for j in joints:
        if j.mimic is not None:
            master = by_name.get(j.mimic[0])
            if master is None:
                raise ModelError(f"joint {j.name!r} mimics unknown moving joint {j.mimic[0]!r}")
            if master.mimic is not None:
                raise ModelError(
                    f"joint {j.name!r} mimics {master.name!r}, itself a mimic joint "
                    f"(chains of mimic joints are not supported)"
                )
    return coords, index


SIBLING_ORDERS = ("name", "file")


def build_robot(
    name: str,
    links: list[LinkSpec],
    joints: list[JointSpec],
    *,
    sibling_order: str = "name",
    floating_base: bool = False,
    dtype=None,
) -> Robot:
    """Validate the tree and assemble the :class:`Robot` (see module docstring).

    ``sibling_order``: ``"name"`` (child joints of a link sorted by name, as
    Pinocchio orders a URDF) or ``"file"`` (as declared, as MuJoCo orders an MJCF).
    ``floating_base``: the root link moves freely (:attr:`Robot.floating_base`).
    """
    if sibling_order not in SIBLING_ORDERS:
        raise ValueError(f"sibling_order must be one of {SIBLING_ORDERS}, got {sibling_order!r}")
    checked = []
    for lk in links:  # a loop, not a comprehension: the warning's stacklevel reaches the caller
        checked.append(dataclasses.replace(lk, inertia=check_inertia(lk)))
    links = checked
    for j in joints:
        check_joint(j)
    root, children, _ = _children_and_root(links, joints, sibling_order)
    order = _depth_first(root, children, len(links))
    spec = {lk.name: lk for lk in links}
    coords, cindex = _coordinates(order)

    link_index, link_parent, link_joint, link_body, link_offset = {}, [], [], [], []
    bodies = [Body(-1, "fixed", np.eye(4), np.zeros(3), -1, 0.0, 0.0, "")]
    moving_names = []
    for i, (lname, j) in enumerate(order):
        link_index[lname] = i
        if j is None:
            link_parent.append(-1)
            link_joint.append("")
            link_body.append(0)
            link_offset.append(np.eye(4))
            continue
        p = link_index[j.parent]
        link_parent.append(p)
        link_joint.append(j.name)
        to_joint = link_offset[p] @ j.origin
        if j.kind == "fixed":
            link_body.append(link_body[p])
            link_offset.append(to_joint)
            continue
        axis = np.asarray(j.axis, float)
        if j.mimic is None:
            coord, mult, off = cindex[j.name], 1.0, float(j.offset)
        else:
            coord, mult, off = cindex[j.mimic[0]], float(j.mimic[1]), float(j.mimic[2])
        kind = PRISMATIC if j.kind == "prismatic" else REVOLUTE
        bodies.append(Body(link_body[p], kind, to_joint, axis, coord, mult, off, j.name))
        moving_names.append(j.name)
        link_body.append(len(bodies) - 1)
        link_offset.append(np.eye(4))

    movers = [j for _, j in order if j is not None and j.kind in MOVING]
    limits = JointLimits(
        lower=np.array([j.lower for j in coords], float),
        upper=np.array([j.upper for j in coords], float),
        velocity=np.array([j.velocity for j in coords], float),
        effort=np.array([j.effort for j in coords], float),
    )
    dt = dtype or jnp.result_type(float)
    names = [n for n, _ in order]
    params = RobotParams(
        mass=jnp.asarray([spec[n].mass for n in names], dt),
        com=jnp.asarray(np.stack([spec[n].com for n in names]), dt),
        inertia=jnp.asarray(np.stack([spec[n].inertia for n in names]), dt),
        damping=jnp.asarray([j.damping for j in movers], dt).reshape(-1),
        friction=jnp.asarray([j.friction for j in movers], dt).reshape(-1),
        armature=jnp.asarray([j.armature for j in movers], dt).reshape(-1),
        gravity=jnp.asarray([0.0, 0.0, -9.81], dt),
        stiffness=jnp.asarray([j.stiffness for j in movers], dt).reshape(-1),
        spring_reference=jnp.asarray([j.spring_reference for j in movers], dt).reshape(-1),
    )
    if not coords and not floating_base:
        raise ModelError(f"model {name!r} has no moving joints")
    from ._system import robot_system  # local: the system closes over the finished tree

    robot = Robot(
        name=name,
        joint_names=tuple(j.name for j in coords),
        moving_joint_names=tuple(moving_names),
        link_names=tuple(names),
        link_parent=tuple(link_parent),
        link_joint=tuple(link_joint),
        bodies=tuple(bodies),
        link_body=tuple(link_body),
        link_offset=np.stack(link_offset),
        limits=limits,
        params=params,
        floating_base=bool(floating_base),
    )
    if floating_base:
        _check_floating_inertia(
            robot,
            np.array([spec[n].mass for n in names], float),
            np.stack([spec[n].com for n in names]).astype(float),
            np.stack([spec[n].inertia for n in names]).astype(float),
        )
    _check_moving_inertia(
        robot,
        np.array([spec[n].mass for n in names], float),
        np.stack([spec[n].com for n in names]).astype(float),
        np.stack([spec[n].inertia for n in names]).astype(float),
        np.array([j.armature for j in movers], float).reshape(-1),
    )
    return robot.replace(system=robot_system(robot))


def configuration_q0(limits: JointLimits) -> np.ndarray:
    """The configuration the load-time checks use: the middle of each coordinate's
    limits where both are finite, else 0 clipped into them, shape ``(n,)``."""
    lo, hi = limits.lower, limits.upper
    both = np.isfinite(lo) & np.isfinite(hi)
    return np.where(both, 0.5 * (np.where(both, lo, 0) + np.where(both, hi, 0)), np.clip(0, lo, hi))


def mass_matrix_diagonal(robot: Robot, mass, com, inertia, armature, q) -> tuple:
    """Diagonal of M(q) and a bound on each entry's size, in NumPy (no JAX), ``(n,)`` each.

    With ω_lk, v_lk the angular velocity and the velocity of link l's centre of mass
    c_l for q̇ = e_k (each moving body b above l adds E_bk a_b, and E_bk a_b × (c_l − o_b)
    for a revolute joint at o_b, or E_bk a_b for a prismatic one),

        M_kk = Σ_l m_l |v_lk|² + ω_lkᵀ I_l ω_lk + Σ_b E_bk² armature_b,

    computed from the offsets c_l − o_b (no large cancelling terms), and the bound
    s_k = Σ_l m_l r_lk² + tr(I_l) w_lk² + Σ_b E_bk² armature_b ≥ M_kk with
    r_lk = Σ_b |E_bk| (‖c_l − o_b‖ or 1), w_lk = Σ_{b revolute} |E_bk|.
    """
    t = robot.topology
    E = t.mimic
    rev = t.revolute.astype(float)
    q = np.asarray(q, float)[None]
    _, pb, a = (x[0] for x in host_body_frames(t, q))
    anchor = pb[1:]  # o_b: on a revolute joint's axis (a prismatic one's is not used)
    T = host_link_poses(robot, q)[0]
    Rl, pl = T[:, :3, :3], T[:, :3, 3]
    c = pl + np.einsum("lij,lj->li", Rl, com)
    Iw = Rl @ inertia @ np.swapaxes(Rl, -1, -2)
    d = c[:, None, :] - anchor[None, :, :]  # (L, n_m, 3)
    v_b = rev[None, :, None] * np.cross(a[None], d) + (1 - rev)[None, :, None] * a[None]
    mask = t.link_mask  # (L, n_m)
    v = np.einsum("lb,lbi,bk->lki", mask, v_b, E)
    w = np.einsum("lb,b,bi,bk->lki", mask, rev, a, E)
    arm = (E**2).T @ armature
    diag = np.einsum("l,lki,lki->k", mass, v, v) + np.einsum("lki,lij,lkj->k", w, Iw, w) + arm
    r = np.einsum("lb,lb,bk->lk", mask, rev * np.linalg.norm(d, axis=-1) + (1 - rev), np.abs(E))
    wr = np.einsum("lb,b,bk->lk", mask, rev, np.abs(E))
    tr = np.trace(inertia, axis1=-2, axis2=-1)
    bound = np.einsum("l,lk->k", mass, r**2) + np.einsum("l,lk->k", tr, wr**2) + arm
    return diag, bound


def _check_floating_inertia(robot: Robot, mass, com, inertia) -> None:
    """A floating robot must have a positive total mass and a rotational inertia about its
    centre of mass that is positive definite at q0 (else the base's 6×6 block of M is
    singular: a point mass, or all mass on one line), and a base link that is not a bare
    frame carrying a single joint (whose motion would duplicate the base's)."""
    total = float(np.sum(mass))
    root_children = robot.topology.children[0]
    base_links = [i for i, b in enumerate(robot.link_body) if b == 0]
    bare = not np.any(mass[base_links]) and not np.any(inertia[base_links])
    if bare and len(root_children) == 1:
        joint = robot.bodies[root_children[0]].joint
        raise ModelError(
            f"model {robot.name!r}: the floating base link {robot.link_names[0]!r} has no "
            f"mass or inertia and carries one joint, {joint!r}: the base's motion along that "
            f"joint is the joint's own and the mass matrix is singular (give the base link "
            f"an <inertial>, or make that joint's child the root)"
        )
    if not total > 0:
        raise ModelError(
            f"model {robot.name!r} has a floating base but total mass {total}: a free body "
            f"needs mass > 0"
        )
    T = host_link_poses(robot, configuration_q0(robot.limits))[0]
    Rl, pl = T[:, :3, :3], T[:, :3, 3]
    c = pl + np.einsum("lij,lj->li", Rl, com)
    d = c - (mass @ c) / total
    I = np.einsum("lij,ljk,lmk->im", Rl, inertia, Rl)
    I = I + np.einsum("l,lij->ij", mass, np.einsum("li,li->l", d, d)[:, None, None] * np.eye(3))
    I = I - np.einsum("l,li,lj->ij", mass, d, d)
    lam = np.linalg.eigvalsh(I)
    if not lam[0] > 1e-12 * max(lam[-1], 1e-300):
        raise ModelError(
            f"model {robot.name!r} has a floating base but its rotational inertia about its "
            f"centre of mass has eigenvalues {lam.tolist()} at q = "
            f"{configuration_q0(robot.limits).tolist()}: the base's mass matrix is singular"
        )


def _check_moving_inertia(robot: Robot, mass, com, inertia, armature) -> None:
    """Every coordinate must move some inertia at q0 (:func:`configuration_q0`): a
    diagonal entry M_kk ≤ 1e-12 · s_k (:func:`mass_matrix_diagonal`), zero but for
    rounding, makes the mass matrix singular there. This catches massless subtrees
    and inertia that lies on the axis (a point mass on a revolute axis)."""
    q0 = configuration_q0(robot.limits)
    diag, bound = mass_matrix_diagonal(robot, mass, com, inertia, armature, q0)
    for k, name in enumerate(robot.joint_names):
        if diag[k] <= 1e-12 * bound[k]:
            why = (
                "its links are all massless"
                if bound[k] == 0
                else "its subtree's mass lies on its axis: a point mass on a revolute "
                "axis, say, has no moment of inertia about it"
            )
            raise ModelError(
                f"joint {name!r} moves no mass or inertia at q = {q0.tolist()} (M[{k}, {k}] = "
                f"{diag[k]:.3g}; {why}): the mass matrix would be singular"
            )
