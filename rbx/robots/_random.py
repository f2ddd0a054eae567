"""Random configurations of a robot (for tests, sampling and IK starts)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core import eager_jit
from ._model import Robot


def random_configuration(robot: Robot, key, *, base_range: float = 1.0, dtype=None):
    """A configuration q drawn uniformly, shape ``(n_q,)``.

    Each joint coordinate uniform within its limits; where a limit is infinite, within
    [−π, π] (a continuous joint: every angle once) or [−1, 1] m (a prismatic joint). A
    floating base's position uniform in the cube [−base_range, base_range]³ [m] and its
    orientation uniform on SO(3) (a normalised Gaussian quaternion, (x, y, z, w)).

    Args:
        key: a ``jax.random`` key (vmap over keys for a batch).
        base_range: half side of the base-position cube [m], ≥ 0.
        dtype: default JAX's default float.
    """
    if not (np.isfinite(base_range) and base_range >= 0):
        raise ValueError(f"base_range must be a finite number ≥ 0, got {base_range!r}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return _draw(robot, key, base_range, dtype)


@eager_jit(static_argnames=("dtype",))
def _draw(robot: Robot, key, base_range, dtype):
    prismatic = np.zeros(robot.n_joints, bool)
    for b in robot.bodies[1:]:
        prismatic[b.coordinate] |= b.kind == "prismatic"
    wide = np.where(prismatic, 1.0, np.pi)
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -wide)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, wide)
    k_joint, k_pos, k_rot = jax.random.split(key, 3)
    u = jax.random.uniform(k_joint, (robot.n_joints,), dtype)
    q = jnp.asarray(lo, dtype) + u * jnp.asarray(hi - lo, dtype)
    if not robot.floating_base:
        return q
    p = jax.random.uniform(k_pos, (3,), dtype, -base_range, base_range)
    quat = jax.random.normal(k_rot, (4,), dtype)
    return jnp.concatenate([p, quat / jnp.linalg.norm(quat), q])
