"""Contact spheres on bodies, a plane, and the system they make: forces as Q = Σ Jᵢᵀ fᵢ.

A :class:`Contacts` is static structure: which body frame carries each sphere (a
function of the base system's params and q giving the frames' world poses), which
sphere pairs may touch, whether the spheres touch the plane, and the force law's
exponent. Every number (centres, radii, the plane, the material) lives in a
:class:`ContactParams`. :func:`with_contact` returns the ``rbx.System`` whose
non-conservative force adds the contact forces, so every rollout, sweep, optimiser and
identification path takes them unchanged.

For sphere i with centre cᵢ (world) and radius rᵢ, against the plane n·x = d:

    δᵢ = rᵢ − (n·cᵢ − d),   material point wᵢ = cᵢ − rᵢ n,

and for a pair (i, j) with u = (cⱼ − cᵢ)/‖cⱼ − cᵢ‖: δ = rᵢ + rⱼ − ‖cⱼ − cᵢ‖, points
cᵢ + rᵢ u (on i) and cⱼ − rⱼ u (on j), the force on j along u and its opposite on i.
A point's velocity is that of the body's material point at it, ẇ = J(q) v, with
J v = d/ds w(q ⊕ s v) at s = 0 (so a rolling sphere does not slip); the generalized
force is Q = Σ Jᵢᵀ fᵢ (the transpose of one linearisation), in the system's velocity coordinates (a
floating base's twist included).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, PyTree, base_params, eager_jit, with_generalized_force
from ..core.internal import System, integrate, params_dataclass
from ..robots import link_poses, urdf_collision_spheres
from ._forces import elastic_energy, friction_force, normal_force


@dataclasses.dataclass(frozen=True)
class Sphere:
    """A contact sphere fixed to a body frame.

    Attributes:
        frame: the frame's name (a robot link) or index.
        radius: r [m], > 0.
        centre: the centre in the frame's coordinates [m], shape ``(3,)``.
    """

    frame: str | int
    radius: float
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Contacts:
    """The static structure of a contact scene (hashable; compares by value).

    Attributes:
        frames: ``frames(base_params, q) -> (F, 4, 4)``, world poses of the frames that
            carry spheres.
        sphere_frame: the frame index of each sphere, length k.
        names: a name per sphere (reports and figures).
        centres, radii: the declared geometry (the defaults of :func:`contact_params`).
        pairs: sphere index pairs (i, j) that may touch each other.
        ground: whether every sphere touches the plane.
        exponent: p of λ_n = k δ^p (1 + c δ̇)₊ (3/2: Hertz).
    """

    frames: Callable[[PyTree, Array], Array]
    sphere_frame: tuple[int, ...]
    names: tuple[str, ...]
    centres: tuple[tuple[float, float, float], ...]
    radii: tuple[float, ...]
    pairs: tuple[tuple[int, int], ...] = ()
    ground: bool = True
    exponent: float = 1.5

    @property
    def count(self) -> int:
        """k, the number of spheres."""
        return len(self.sphere_frame)


@params_dataclass
class ContactParams:
    """Every number of a contact scene (a pytree: traced, differentiable, vmappable).

    Attributes:
        centres: sphere centres in their frames, shape ``(k, 3)`` [m].
        radii: shape ``(k,)`` [m].
        normal: the plane's unit normal n (world), shape ``(3,)``.
        offset: d of the plane n·x = d [m].
        stiffness: k [N/m^p]; damping: c [s/m] (Hunt–Crossley); friction: μ;
            slip_speed: ε [m/s], the friction's regularisation. Scalars, or one per
            contact (the k plane contacts, then the pairs).
    """

    centres: Array
    radii: Array
    normal: Array
    offset: Array
    stiffness: Array
    damping: Array
    friction: Array
    slip_speed: Array


class WithContact(NamedTuple):
    """Params of a system from :func:`with_contact`: the base system's and the contacts'."""

    base: PyTree
    contact: ContactParams


class ContactForces(NamedTuple):
    """What :func:`contact_forces` returns (k plane contacts, then the P pairs).

    Attributes:
        depth: penetration δ, shape ``(k + P,)`` [m] (negative: the gap).
        normal_force: λ_n ≥ 0, shape ``(k + P,)`` [N].
        force: f = λ_n n + f_t on the (second) body, world frame, shape ``(k + P, 3)`` [N].
        point: the contact point (on the second body for a pair), shape ``(k + P, 3)`` [m].
        slip: tangential slip velocity, shape ``(k + P, 3)`` [m/s].
        generalized: Q = Σ Jᵢᵀ fᵢ, shape ``(n_v,)``.
    """

    depth: Array
    normal_force: Array
    force: Array
    point: Array
    slip: Array
    generalized: Array


_POSITIVE = ("radii", "stiffness", "slip_speed")  # the others (damping, friction): ≥ 0


def contact_params(
    contacts: Contacts,
    *,
    stiffness,
    damping=0.0,
    friction=0.0,
    slip_speed=1e-3,
    normal=(0.0, 0.0, 1.0),
    offset=0.0,
    centres=None,
    radii=None,
    dtype=None,
) -> ContactParams:
    """The :class:`ContactParams` of ``contacts``, checked.

    Args:
        stiffness: k > 0 [N/m^p]; damping: c ≥ 0 [s/m]; friction: μ ≥ 0; slip_speed:
            ε > 0 [m/s]: scalars or one value per contact.
        normal: the plane's normal (normalised here), shape ``(3,)``, nonzero.
        offset: d of the plane n·x = d [m].
        centres, radii: default the declared geometry of ``contacts``.
        dtype: default JAX's default float.

    Raises:
        ValueError: naming the argument, its value and the allowed range.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    k = contacts.count
    centres = np.asarray(contacts.centres if centres is None else centres, float)
    radii = np.asarray(contacts.radii if radii is None else radii, float)
    normal = np.asarray(normal, float)
    if centres.shape != (k, 3):
        raise ValueError(f"contact_params: centres must have shape ({k}, 3), got {centres.shape}")
    if radii.shape != (k,):
        raise ValueError(f"contact_params: radii must have shape ({k},), got {radii.shape}")
    if normal.shape != (3,) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) == 0:
        raise ValueError(f"contact_params: normal must be a finite nonzero 3-vector, got {normal}")
    values = dict(
        radii=radii,
        stiffness=np.asarray(stiffness, float),
        damping=np.asarray(damping, float),
        friction=np.asarray(friction, float),
        slip_speed=np.asarray(slip_speed, float),
    )
    rows = k + len(contacts.pairs) if contacts.ground else len(contacts.pairs)
    for name, v in values.items():
        if name != "radii" and v.shape not in ((), (rows,)):
            raise ValueError(
                f"contact_params: {name} must be a scalar or have shape ({rows},), got {v.shape}"
            )
        bad = ~np.isfinite(v) | ((v <= 0) if name in _POSITIVE else (v < 0))
        if np.any(bad):
            bound = "> 0" if name in _POSITIVE else ">= 0"
            raise ValueError(
                f"contact_params: {name} = {v.tolist()} is out of range: must be finite and {bound}"
            )
    if not np.all(np.isfinite(centres)) or not np.isfinite(offset):
        raise ValueError("contact_params: centres and offset must be finite")
    as_ = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return ContactParams(
        centres=as_(centres),
        radii=as_(radii),
        normal=as_(normal / np.linalg.norm(normal)),
        offset=as_(offset),
        **{name: as_(v) for name, v in values.items() if name != "radii"},
    )


def _unit(x):
    """(x/‖x‖, ‖x‖) with finite derivatives at x = 0 (where both are 0)."""
    n2 = jnp.dot(x, x)
    safe = jnp.where(n2 > 0, n2, jnp.ones_like(n2))
    return jnp.where(n2 > 0, x / jnp.sqrt(safe), jnp.zeros_like(x)), jnp.sqrt(safe) * (n2 > 0)


def _geometry(contacts: Contacts, cp: ContactParams, T):
    """Depths, normals, and the material points (frame index, frame coordinates, world) of
    every contact row at the frame poses T ``(F, 4, 4)``: the k plane contacts, then for
    each pair its point on j (the row) and, after all rows, its point on i."""
    dtype = T.dtype
    idx = np.asarray(contacts.sphere_frame)
    R, p = T[idx, :3, :3], T[idx, :3, 3]
    c = p + jnp.einsum("kij,kj->ki", R, cp.centres.astype(dtype))
    r = cp.radii.astype(dtype)
    depth, normals, frame, world = [], [], [], []
    if contacts.ground:
        n = cp.normal.astype(dtype)
        depth.append(r - (c @ n - cp.offset))
        normals.append(jnp.broadcast_to(n, c.shape))
        frame.append(idx)
        world.append(c - r[:, None] * n)
    if contacts.pairs:
        i, j = (np.asarray(x) for x in zip(*contacts.pairs, strict=True))
        u, dist = jax.vmap(_unit)(c[j] - c[i])
        depth.append(r[i] + r[j] - dist)
        normals.append(u)
        frame.append(idx[j])
        world.append(c[j] - r[j][:, None] * u)
        # the points on i follow (their forces are the opposites)
        frame.append(idx[i])
        world.append(c[i] + r[i][:, None] * u)
    frame = np.concatenate(frame)
    world = jnp.concatenate(world)
    Rf, pf = T[frame, :3, :3], T[frame, :3, 3]
    body = jnp.einsum("kji,kj->ki", Rf, world - pf)  # Rᵀ (w − p)
    return jnp.concatenate(depth), jnp.concatenate(normals), frame, body, world


@eager_jit
def contact_forces(contacts: Contacts, system: System, params: WithContact, q, v) -> ContactForces:
    """Every contact's depth and force, and their generalized force Q = Σ Jᵢᵀ fᵢ.

    Args:
        contacts: the scene's structure; system: the base system (its configuration
            space gives q ⊕ s v); params: a :class:`WithContact`.
        q: configuration, shape ``(n_q,)``; v: velocity, shape ``(n_v,)``.
    """
    base, cp = base_params(params), params.contact
    q, v = jnp.asarray(q), jnp.asarray(v)
    # the frames' poses at q ⊕ δv, linearised once at δv = 0: the poses give the geometry,
    # the linear map dT(δv) the material points' velocities J v and, transposed, Jᵀ f
    zero = jnp.zeros_like(v)
    T, dT = jax.linearize(lambda dv: contacts.frames(base, integrate(system, q, dv)), zero)
    depth, normals, frame, body, world = _geometry(contacts, cp, T)

    def point_velocity(dv):
        D = dT(dv)
        return D[frame, :3, 3] + jnp.einsum("kij,kj->ki", D[frame, :3, :3], body)

    velocity = point_velocity(v)
    pull = jax.linear_transpose(point_velocity, zero)
    rows = depth.shape[0]
    pairs = len(contacts.pairs)
    # relative velocity of each row's body point: for a pair, point on j minus point on i
    rel = velocity[:rows]
    if pairs:
        rel = rel.at[rows - pairs :].add(-velocity[rows:])
    rate = -jnp.sum(rel * normals, axis=1)
    slip = rel + rate[:, None] * normals
    lam = normal_force(depth, rate, cp.stiffness, cp.damping, contacts.exponent)
    lam = jnp.broadcast_to(lam, depth.shape)
    f_t = jax.vmap(friction_force)(
        lam,
        slip,
        jnp.broadcast_to(cp.friction, depth.shape).astype(q.dtype),
        jnp.broadcast_to(cp.slip_speed, depth.shape).astype(q.dtype),
    )
    force = lam[:, None] * normals + f_t
    applied = force if not pairs else jnp.concatenate([force, -force[rows - pairs :]])
    (Q,) = pull(applied.astype(q.dtype))
    return ContactForces(depth, lam, force, world[:rows], slip, Q.astype(v.dtype))


@eager_jit
def contact_energy(contacts: Contacts, params: WithContact, q) -> Array:
    """Σ k δ₊^(p+1)/(p+1) [J]: the elastic energy stored in the contacts at q (so that
    T + V + this is non-increasing along a motion: the damping and friction dissipate)."""
    cp = params.contact
    depth = _geometry(contacts, cp, contacts.frames(base_params(params), jnp.asarray(q)))[0]
    return jnp.sum(
        jnp.broadcast_to(elastic_energy(depth, cp.stiffness, contacts.exponent), depth.shape)
    )


@dataclasses.dataclass(frozen=True)
class _ContactForce:
    contacts: Contacts
    system: System

    def __call__(self, params, q, qd):
        return contact_forces(self.contacts, self.system, params, q, qd).generalized


def with_contact(system: System, contacts: Contacts) -> System:
    """The system with the contact forces added to its non-conservative force:

        M(q) v̇ + C(q, v) v + G(q) = τ + Q_nc(q, v) + Σᵢ Jᵢ(q)ᵀ fᵢ(q, v)

    Its params are a :class:`WithContact` ``(base, contact)``. T, V, M and the bias are
    the base system's; its own forward and inverse dynamics (a robot's recursive route),
    when it has them, take the contact force as an applied one, and a configuration
    manifold (a floating base) is kept (:func:`rbx.core.with_generalized_force`).
    """
    return with_generalized_force(
        system, _ContactForce(contacts, system), name=f"{system.name}+contact"
    )


@dataclasses.dataclass(frozen=True)
class _LinkFrames:
    robot: object
    links: tuple[int, ...]

    def __call__(self, params, q):
        return link_poses(self.robot, params, q)[np.asarray(self.links)]


def urdf_spheres(source) -> tuple[Sphere, ...]:
    """The :class:`Sphere` of every ``<collision><geometry><sphere>`` of a URDF (a path or
    the text), on its link at its ``<origin xyz>``; other collision geometry is not read.

    Raises:
        ValueError: the file has no collision sphere (declare them with :class:`Sphere`).
    """
    spheres = tuple(Sphere(link, r, c) for link, r, c in urdf_collision_spheres(source))
    if not spheres:
        raise ValueError(
            "urdf_spheres: the URDF has no <collision> sphere; declare the contact spheres "
            "with rbx.contact.Sphere(link, radius, centre)"
        )
    return spheres


def robot_contacts(
    robot,
    spheres: Sequence[Sphere],
    *,
    pairs: Sequence[tuple[int, int]] = (),
    ground: bool = True,
    exponent: float = 1.5,
) -> Contacts:
    """The :class:`Contacts` of spheres on a robot's links (``Sphere.frame`` a link name or
    index of ``robot.link_names``); ``pairs`` index ``spheres``.

    Raises:
        ValueError: an unknown link (naming the links there are), a radius ≤ 0, a pair
            that repeats a sphere or is out of range, or an exponent outside [1, 3].
    """
    spheres = tuple(spheres)
    if not spheres:
        raise ValueError("robot_contacts: give at least one Sphere")
    links, frame_of = [], []
    for s in spheres:
        if isinstance(s.frame, str) and s.frame not in robot.link_names:
            raise ValueError(
                f"robot_contacts: no link {s.frame!r}; the robot's links are "
                f"{list(robot.link_names)}"
            )
        i = robot.link_index(s.frame)
        if i not in links:
            links.append(i)
        frame_of.append(links.index(i))
    names = tuple(
        s.frame if isinstance(s.frame, str) else robot.link_names[s.frame] for s in spheres
    )
    frames = _LinkFrames(robot, tuple(links))
    return _contacts(frames, frame_of, names, spheres, pairs, ground, exponent)


def frame_contacts(
    frames: Callable[[PyTree, Array], Array],
    spheres: Sequence[Sphere],
    *,
    pairs: Sequence[tuple[int, int]] = (),
    ground: bool = True,
    exponent: float = 1.5,
) -> Contacts:
    """The :class:`Contacts` of spheres on the frames of any system: ``frames(base_params,
    q) -> (F, 4, 4)`` their world poses, ``Sphere.frame`` an index in [0, F)."""
    spheres = tuple(spheres)
    if not spheres:
        raise ValueError("frame_contacts: give at least one Sphere")
    for s in spheres:
        if not isinstance(s.frame, int | np.integer) or s.frame < 0:
            raise ValueError(f"frame_contacts: Sphere.frame = {s.frame!r} must be an index >= 0")
    names = tuple(f"sphere{i}" for i in range(len(spheres)))
    frame_of = [int(s.frame) for s in spheres]
    return _contacts(frames, frame_of, names, spheres, pairs, ground, exponent)


def _contacts(frames, frame_of, names, spheres, pairs, ground, exponent) -> Contacts:
    for s in spheres:
        if not (np.isfinite(s.radius) and s.radius > 0):
            raise ValueError(f"Sphere on {s.frame!r}: radius = {s.radius} must be > 0")
        if np.shape(s.centre) != (3,) or not np.all(np.isfinite(s.centre)):
            raise ValueError(f"Sphere on {s.frame!r}: centre = {s.centre} must be 3 finite numbers")
    k = len(spheres)
    pairs = tuple((int(i), int(j)) for i, j in pairs)
    for i, j in pairs:
        if not (0 <= i < k and 0 <= j < k) or i == j:
            raise ValueError(f"contact pair ({i}, {j}): must be two different spheres in [0, {k})")
    if not pairs and not ground:
        raise ValueError("contacts with neither the ground nor any pair exert no force")
    if not 1.0 <= exponent <= 3.0:
        raise ValueError(f"contact exponent = {exponent} is out of range [1, 3]")
    return Contacts(
        frames=frames,
        sphere_frame=tuple(frame_of),
        names=tuple(names),
        centres=tuple(tuple(float(x) for x in s.centre) for s in spheres),
        radii=tuple(float(s.radius) for s in spheres),
        pairs=pairs,
        ground=ground,
        exponent=float(exponent),
    )
