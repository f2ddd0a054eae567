"""The ``Robot`` structure: a static kinematic tree plus a params pytree.

A robot is a tree of links connected by joints. Every link has a frame; a
joint places its child link's frame at ``origin`` (a constant transform from
the parent link's frame) followed by the joint motion:

    revolute / continuous:  T = origin · [[exp([a] θ), 0], [0, 1]]
    prismatic:              T = origin · [[I, a d], [0, 1]]
    fixed:                  T = origin

with ``a`` the unit joint axis in the child frame. A mimic joint moves as
θ = multiplier · q_master + offset and owns no coordinate; an MJCF joint with
``ref`` moves as θ = q − ref (MuJoCo's frames are defined at qpos = ref). Links joined by
fixed joints move as one rigid *body*; the dynamics runs over bodies (one per
moving joint, plus the fixed base), with the inertia of merged links summed
into their body, while every link's frame stays addressable for kinematics.
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np

from ..core import Array
from ..core.internal import System, params_dataclass
from ._topology import Topology, build_topology

REVOLUTE, PRISMATIC = "revolute", "prismatic"


@params_dataclass
class RobotParams:
    """Every number of a robot's dynamics (a pytree: differentiable, identifiable).

    Attributes:
        mass: link masses, shape ``(L,)`` [kg] (L = number of links).
        com: centres of mass in each link's frame, shape ``(L, 3)`` [m].
        inertia: rotational inertia about the centre of mass, in the link
            frame's axes, shape ``(L, 3, 3)`` [kg·m²].
        damping: viscous damping of each moving joint, shape ``(n_m,)``
            [N·m·s/rad or N·s/m] (n_m = number of moving joints, mimic ones
            included, in the order of ``Robot.moving_joint_names``).
        friction: Coulomb friction of each moving joint, shape ``(n_m,)`` [N·m or N].
        armature: rotor inertia reflected to each moving joint, shape ``(n_m,)``
            [kg·m² or kg]; adds ½ a θ̇² to the kinetic energy.
        gravity: gravitational acceleration in the world frame, shape ``(3,)`` [m/s²].
        stiffness: linear spring of each moving joint, shape ``(n_m,)``
            [N·m/rad or N/m]: potential ½ k (θ − θ_s)² with θ the joint's value
            (θ = E q + θ₀, see :meth:`Robot.mimic_matrix`); 0 for none (URDF has
            none; MJCF's ``stiffness``).
        spring_reference: θ_s, the joint value at which each spring is at rest,
            shape ``(n_m,)`` [rad or m] (MJCF: ``springref − ref``).
    """

    mass: Array
    com: Array
    inertia: Array
    damping: Array
    friction: Array
    armature: Array
    gravity: Array
    stiffness: Array
    spring_reference: Array


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Limits of the coordinates q (NumPy, shape ``(n,)`` each; ±inf where none)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Body:
    """One rigid body of the dynamics tree (static).

    Attributes:
        parent: index of the parent body (−1 for the base).
        kind: ``"revolute"`` or ``"prismatic"`` (the base has ``"fixed"``).
        origin: transform parent-body frame → joint frame at θ = 0, ``(4, 4)``.
        axis: unit joint axis in the body frame, ``(3,)``.
        coordinate: index of the coordinate that drives it (−1 for the base).
        multiplier, offset: θ = multiplier · q[coordinate] + offset.
        joint: name of the moving joint.
    """

    parent: int
    kind: str
    origin: np.ndarray
    axis: np.ndarray
    coordinate: int
    multiplier: float
    offset: float
    joint: str


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """A robot model: the static tree, its ``rbx.System`` and default params.

    Built by :func:`rbx.robots.load_urdf` or :func:`rbx.robots.load_mjcf`.
    Hashable by identity (it can be a static argument of ``jax.jit``).

    Attributes:
        name: the model's name.
        joint_names: names of the coordinates, the order of q, length n: the
            moving joints depth first from the root (pre-order), the child
            joints of a link in the order of their names for a URDF (as
            Pinocchio: ``model.names[1:]``, less the mimic joints) and in file
            order for an MJCF (as MuJoCo's ``qpos``).
        moving_joint_names: every moving joint (mimic ones included), length n_m,
            in the same order.
        link_names: every link, root first (parents before children, the same
            depth-first order), length L.
        link_parent: parent link index of each link (−1 for the root).
        link_joint: name of the joint above each link ('' for the root).
        bodies: the dynamics tree, base first; ``bodies[b]`` for b ≥ 1 is moved
            by ``moving_joint_names[b − 1]``.
        link_body: the body each link is rigidly attached to, length L.
        link_offset: transform body frame → link frame of each link, ``(L, 4, 4)``.
        limits: :class:`JointLimits` of q.
        params: default :class:`RobotParams` read from the model file.
        floating_base: whether the base moves freely (a free-flyer root joint): then
            q = (base position [m], base quaternion (x, y, z, w), joint coordinates) and
            v = (base linear velocity, base angular velocity — both in the base frame —,
            joint rates), Pinocchio's layout (``rbx.kinematics.free_flyer_space``);
            ``n_q = 7 + n_joints``, ``n_v = 6 + n_joints``. Otherwise the base is fixed
            to the world and q holds the joint coordinates only.
        system: an ``rbx.System`` over q (Lagrangian: energies from link twists).
    """

    name: str
    joint_names: tuple[str, ...]
    moving_joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    link_parent: tuple[int, ...]
    link_joint: tuple[str, ...]
    bodies: tuple[Body, ...]
    link_body: tuple[int, ...]
    link_offset: np.ndarray
    limits: JointLimits
    params: RobotParams
    system: System = dataclasses.field(repr=False, default=None)
    floating_base: bool = False

    @property
    def n_joints(self) -> int:
        """Joint coordinates (``len(joint_names)``)."""
        return len(self.joint_names)

    @property
    def n_q(self) -> int:
        """Entries of a configuration q: the joint coordinates, plus 7 for a floating base."""
        return self.n_joints + 7 * self.floating_base

    @property
    def n_v(self) -> int:
        """Entries of a velocity (and of τ): the joint rates, plus 6 for a floating base."""
        return self.n_joints + 6 * self.floating_base

    def link_index(self, link: str | int) -> int:
        """Index of a link given by name or index; ValueError naming the link otherwise."""
        if isinstance(link, int | np.integer):
            if not 0 <= int(link) < len(self.link_names):
                raise ValueError(f"link index {link} out of range [0, {len(self.link_names)})")
            return int(link)
        try:
            return self.link_names.index(link)
        except ValueError:
            raise ValueError(
                f"robot {self.name!r} has no link {link!r}; links: {', '.join(self.link_names)}"
            ) from None

    @functools.cached_property
    def topology(self) -> Topology:
        """The tree's static :class:`~rbx.robots._topology.Topology` (parents, paths,
        ancestor masks, joint constants, home frames at q = 0), built once per robot."""
        return build_topology(self.bodies, self.n_joints, self.link_body)

    def mimic_matrix(self) -> np.ndarray:
        """E with θ = E q + θ₀ over the moving joints, shape ``(n_m, n)``."""
        return self.topology.mimic.copy()

    def replace(self, **changes) -> Robot:
        return dataclasses.replace(self, **changes)


def require_fixed_base(robot: Robot, what: str) -> None:
    """ValueError naming ``what`` for a floating-base robot (an algorithm over the joint
    coordinates of a fixed-base tree)."""
    if robot.floating_base:
        raise ValueError(
            f"{what} takes a fixed-base robot; {robot.name!r} has a floating base "
            f"(load it with floating_base=False to bolt its root link to the world)"
        )


def body_inertias(robot: Robot, params: RobotParams):
    """Merged inertia of each body in its own frame: (m, h = m c, I_O), summed over its links.

    I_O is the rotational inertia about the body-frame origin,
    I_O = Σ_l R_l I_l R_lᵀ + m_l (|c_l|² 𝟙 − c_l c_lᵀ), c_l the link's CoM in the body frame.

    Returns:
        mass ``(B,)``, first moment h ``(B, 3)`` [kg·m], I_O ``(B, 3, 3)`` [kg·m²].
    """
    off = np.asarray(robot.link_offset)
    R = jnp.asarray(off[:, :3, :3], dtype=params.com.dtype)
    p = jnp.asarray(off[:, :3, 3], dtype=params.com.dtype)
    m = params.mass
    c = jnp.einsum("lij,lj->li", R, params.com) + p
    I_c = jnp.einsum("lij,ljk,lmk->lim", R, params.inertia, R)
    eye = jnp.eye(3, dtype=c.dtype)
    I_o = I_c + m[:, None, None] * (
        jnp.sum(c * c, -1)[:, None, None] * eye - c[:, :, None] * c[:, None, :]
    )
    B = len(robot.bodies)
    seg = np.asarray(robot.link_body)
    mass = jnp.zeros(B, m.dtype).at[seg].add(m)
    h = jnp.zeros((B, 3), c.dtype).at[seg].add(m[:, None] * c)
    I = jnp.zeros((B, 3, 3), c.dtype).at[seg].add(I_o)
    return mass, h, I
