"""Robots for experiments: a shipped model by name (``data/robots``) or any URDF path.

``load_robot(spec, key=)`` is cached per resolved file, so repeated runs in
one process share the ``Robot`` object (hashable by identity) and with it
every compiled function that takes it as a static argument. The cache is also
keyed by JAX's x64 flag: a robot's params take JAX's default float when it is
loaded, and the runner validates a config before it sets the run's precision.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
from rbx.run import ConfigError, option

_REPO = Path(__file__).resolve().parent.parent

ROBOTS = {
    "ur5": ("data/robots/ur5/ur5_robot.urdf", "tool0"),
    "panda": ("data/robots/panda/panda.urdf", "panda_hand_tcp"),
    "double_pendulum": ("data/robots/double_pendulum/double_pendulum_simple.urdf", "link3"),
    "solo12": ("data/robots/solo12/solo12.urdf", None),
}
"""name → (URDF in the repo, end-effector link or None where the tree has no single one)."""


def robot_path(spec: str, *, key: str = "robot") -> Path:
    """The URDF file of ``spec`` (a name in :data:`ROBOTS` or a path), ConfigError if none."""
    if spec in ROBOTS:
        return _REPO / ROBOTS[spec][0]
    for p in (Path(spec), Path.cwd() / spec, _REPO / spec):
        if p.is_file():
            return p.resolve()
    raise ConfigError(
        f"{key} = {spec!r}: neither a shipped robot ({', '.join(ROBOTS)}) nor a URDF file"
    )


@functools.lru_cache(maxsize=16)
def _load(path: str, x64: bool, floating_base: bool) -> rr.Robot:
    del x64  # part of the key: params are built in JAX's default float at load time
    return rr.load_urdf(path, floating_base=floating_base)


def load_robot(spec: str, *, key: str = "robot", floating_base: bool = False) -> rr.Robot:
    """The :class:`rbx.robots.Robot` of ``spec`` (on a floating base if asked); a bad file
    is a ConfigError naming ``key``."""
    path = robot_path(spec, key=key)
    try:
        return _load(str(path), bool(jax.config.jax_enable_x64), floating_base)
    except (rr.ModelError, OSError) as e:
        raise ConfigError(f"{key} = {spec!r}: {e}") from None


def check_joint_values(robot: rr.Robot, key: str, values) -> None:
    """ConfigError naming ``key`` unless ``values`` (or None) has one entry per joint."""
    if values is not None and len(values) != robot.n_joints:
        raise ConfigError(
            f"{key} = {list(values)}: {robot.name} has {robot.n_joints} joint coordinate(s) "
            f"{list(robot.joint_names)}, got {len(values)} values"
        )


def end_effector(spec: str, robot: rr.Robot) -> str:
    """The end-effector link of a shipped robot; else the last link (root first order)."""
    if spec in ROBOTS and ROBOTS[spec][1] is not None:
        return ROBOTS[spec][1]
    return robot.link_names[-1]


def joint_indices(robot: rr.Robot, names, *, key: str) -> tuple[int, ...]:
    """Coordinate indices of joint names; ConfigError naming ``key`` and the allowed names."""
    out = []
    for nm in names:
        if nm not in robot.joint_names:
            raise ConfigError(
                f"{key}: {robot.name!r} has no joint {nm!r}; joints: {', '.join(robot.joint_names)}"
            )
        out.append(robot.joint_names.index(nm))
    if len(set(out)) != len(out):
        raise ConfigError(f"{key} = {list(names)}: a joint is named twice")
    return tuple(out)


def per_joint(values, n: int, *, key: str) -> np.ndarray:
    """One value for every joint (broadcast) or one per joint, as an (n,) array."""
    v = np.asarray(values, float)
    if v.size == 1:
        return np.full(n, float(v.reshape(-1)[0]))
    if v.size != n:
        raise ConfigError(f"{key} = {list(values)}: give 1 value or {n} (one per moving joint)")
    return v


@dataclasses.dataclass(frozen=True)
class LockedRobotConfig:
    """``[robot]``: a URDF robot with only some joints free, the others locked at angles."""

    name: str = option("double_pendulum", doc="shipped robot name or URDF path")
    joints: tuple[str, ...] = option((), doc="the free joints (1 or 2); none given: all of ≤ 2")
    hold: tuple[float, ...] | None = option(
        None, doc="angles of the locked joints, in the robot's joint order [rad]; none: zeros"
    )

    def __post_init__(self):
        robot = load_robot(self.name, key="robot.name")
        names = self.joints or (robot.joint_names if robot.n_q <= 2 else ())
        if not 1 <= len(names) <= 2:
            raise ConfigError(
                f"robot.joints = {list(self.joints)}: name 1 or 2 of {list(robot.joint_names)}"
            )
        joint_indices(robot, names, key="robot.joints")
        object.__setattr__(self, "joints", tuple(names))
        n_held = robot.n_q - len(names)
        if self.hold is not None and len(self.hold) != n_held:
            raise ConfigError(
                f"robot.hold = {list(self.hold)}: need {n_held} angle(s), one per locked joint"
            )

    @property
    def robot(self) -> rr.Robot:
        return load_robot(self.name, key="robot.name")

    @property
    def system(self) -> rbx.System:
        r = self.robot
        free = joint_indices(r, self.joints, key="robot.joints")
        hold = (0.0,) * (r.n_q - len(free)) if self.hold is None else self.hold
        return locked_system(r, free, tuple(float(x) for x in hold))


@functools.lru_cache(maxsize=16)
def locked_system(robot: rr.Robot, free: tuple[int, ...], hold: tuple[float, ...]) -> rbx.System:
    """The robot with only the coordinates ``free`` moving, the others fixed at ``hold``.

    q = embed(q_f): q[free] = q_f, the rest = hold; q̇ likewise with zeros.
    T_f(q_f, q̇_f) = T(q, q̇), V_f(q_f) = V(q), Q_f = Q_nc(q, q̇)[free]; the
    locked joints' reactions do no work, so the free joints obey
    M_ff q̈_f = τ_f + Q_f − h_f, M from :func:`rbx.robots.crba` and h = C q̇ + G
    from :func:`rbx.robots.rnea` at q̈ = 0 (the forward-dynamics shortcut).
    """
    n, f = robot.n_q, np.asarray(free)
    locked = np.asarray([i for i in range(n) if i not in free], int)
    held = np.asarray(hold, float)

    def q_of(qf):
        return jnp.zeros(n, qf.dtype).at[f].set(qf).at[locked].set(held.astype(qf.dtype))

    def v_of(qdf):
        return jnp.zeros(n, qdf.dtype).at[f].set(qdf)

    full = robot.system
    names = [robot.joint_names[i] for i in free]

    # unrolled recursions compile for minutes on a 6-DoF arm inside an RK4 sweep; looped: seconds
    method = "auto" if len(robot.bodies) <= 3 else "looped"

    def fd(params, qf, qdf, tau):
        q, qd = q_of(qf), v_of(qdf)
        M = rr.crba(robot, params, q, method=method)[np.ix_(f, f)]
        h = rr.rnea(robot, params, q, qd, jnp.zeros_like(qd), method=method)[f]
        Q = full.generalized_force(params, q, qd)[f]
        return jnp.linalg.solve(M, tau + Q - h)

    return rbx.System(
        kinetic_energy=lambda p, qf, qdf: full.kinetic_energy(p, q_of(qf), v_of(qdf)),
        potential_energy=lambda p, qf: full.potential_energy(p, q_of(qf)),
        n_q=len(free),
        coordinate_names=tuple(robot.joint_names[i] for i in free),
        generalized_force=lambda p, qf, qdf: full.generalized_force(p, q_of(qf), v_of(qdf))[f],
        name=robot.name if len(free) == n else f"{robot.name} ({', '.join(names)} free)",
        forward_dynamics=fd,
    )
