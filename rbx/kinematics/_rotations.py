"""Rotation representations: matrix, unit quaternion, roll-pitch-yaw, axis-angle.

Conventions (stated once, used everywhere in rbx):

- **Quaternion**: Hamilton product, component order **(w, x, y, z)** (scalar
  first), unit norm. q and −q are the same rotation; functions that return a
  quaternion pick the representative with w ≥ 0, and comparisons go through
  :func:`quat_distance` / :func:`quat_allclose`, which ignore the sign.
- **Roll-pitch-yaw**: ``rpy = (roll φ, pitch θ, yaw ψ)`` [rad] with
  ``R = Rz(ψ) Ry(θ) Rx(φ)``: intrinsic Z-Y′-X″ (yaw, then pitch, then roll
  about the moving axes), equivalently extrinsic X-Y-Z about the fixed axes
  (SciPy ``Rotation.from_euler("xyz", [φ, θ, ψ])``). θ ∈ [−π/2, π/2],
  φ, ψ ∈ (−π, π]. At gimbal lock (θ = ±π/2) only φ ∓ ψ is defined; there
  :func:`matrix_to_rpy` returns ψ = 0 and puts the whole rotation in φ.
- **Axis-angle**: unit axis ``(3,)`` and angle [rad]; the rotation vector is
  axis · angle.

Single-example functions (batch with ``jax.vmap``); dtypes are kept.
"""

from __future__ import annotations

import jax.numpy as jnp


def _safe_sqrt(x, floor):
    return jnp.sqrt(jnp.maximum(x, floor))


def _safe_norm(x):
    """‖x‖ (last axis) with derivative 0 instead of NaN at x = 0 (the 'double where')."""
    n2 = jnp.sum(x * x, axis=-1)
    zero = n2 <= 0
    return jnp.where(zero, jnp.zeros_like(n2), jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2)))


def matrix_to_quat(R):
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method).

    The branch is chosen by the largest of (tr R, R₀₀, R₁₁, R₂₂), so the
    square root argument is ≥ 2/3 on the active branch and values and
    gradients are finite everywhere, including the identity and θ = π.

    Args:
        R: shape ``(3, 3)``.

    Returns:
        q, shape ``(4,)``.
    """
    R = jnp.asarray(R)
    d0, d1, d2 = R[0, 0], R[1, 1], R[2, 2]
    tr = d0 + d1 + d2
    floor = jnp.asarray(0.1, R.dtype)
    # branch 0: w largest
    s0 = 2.0 * _safe_sqrt(1.0 + tr, floor)  # = 4 w
    q0 = jnp.stack(
        [0.25 * s0, (R[2, 1] - R[1, 2]) / s0, (R[0, 2] - R[2, 0]) / s0, (R[1, 0] - R[0, 1]) / s0]
    )
    s1 = 2.0 * _safe_sqrt(1.0 + d0 - d1 - d2, floor)  # = 4 x
    q1 = jnp.stack(
        [(R[2, 1] - R[1, 2]) / s1, 0.25 * s1, (R[0, 1] + R[1, 0]) / s1, (R[0, 2] + R[2, 0]) / s1]
    )
    s2 = 2.0 * _safe_sqrt(1.0 - d0 + d1 - d2, floor)  # = 4 y
    q2 = jnp.stack(
        [(R[0, 2] - R[2, 0]) / s2, (R[0, 1] + R[1, 0]) / s2, 0.25 * s2, (R[1, 2] + R[2, 1]) / s2]
    )
    s3 = 2.0 * _safe_sqrt(1.0 - d0 - d1 + d2, floor)  # = 4 z
    q3 = jnp.stack(
        [(R[1, 0] - R[0, 1]) / s3, (R[0, 2] + R[2, 0]) / s3, (R[1, 2] + R[2, 1]) / s3, 0.25 * s3]
    )
    k = jnp.argmax(jnp.stack([tr, d0, d1, d2]))
    q = jnp.stack([q0, q1, q2, q3])[k]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def quat_to_matrix(q):
    """Rotation matrix of a quaternion (w, x, y, z) (normalised first), shape ``(3, 3)``.

    R = I + 2w[v] + 2[v]²,  v = (x, y, z)
    """
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def quat_multiply(a, b):
    """Hamilton product a ⊗ b of quaternions (w, x, y, z), shape ``(4,)``; R(a⊗b) = R(a) R(b)."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    w1, v1 = a[0], a[1:]
    w2, v2 = b[0], b[1:]
    return jnp.concatenate([(w1 * w2 - v1 @ v2)[None], w1 * v2 + w2 * v1 + jnp.cross(v1, v2)])


def quat_conjugate(q):
    """Conjugate (w, −x, −y, −z), the inverse rotation of a unit quaternion, ``(4,)``."""
    q = jnp.asarray(q)
    return q * jnp.asarray([1, -1, -1, -1], q.dtype)


def quat_canonical(q):
    """The representative of ±q with w ≥ 0 (normalised), shape ``(4,)``."""
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def quat_distance(a, b):
    """Rotation angle between two quaternions, in [0, π] [rad], independent of their signs.

        d = 4 atan2(‖a − s b‖, ‖a + s b‖),  s = sign(a·b)

    (Equals 2 arccos|a·b| but keeps full precision for nearby rotations.) At a = ±b
    the angle has a cone point; its derivative there is returned as 0.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b, a.dtype)
    a = a / jnp.linalg.norm(a)
    b = b / jnp.linalg.norm(b)
    s = jnp.where(a @ b < 0, -1.0, 1.0).astype(a.dtype)
    # ‖a + s b‖ ≥ √2 never vanishes; ‖a − s b‖ = 0 at a = ±b, where the safe norm gives the
    # derivative 0 (a subgradient of the angle's cone point) instead of NaN
    return 4.0 * jnp.arctan2(_safe_norm(a - s * b), jnp.linalg.norm(a + s * b))


def quat_allclose(a, b, *, atol=1e-12):
    """Whether two quaternions are the same rotation up to sign: min(‖a − b‖, ‖a + b‖) ≤ atol."""
    a = jnp.asarray(a)
    b = jnp.asarray(b, a.dtype)
    return jnp.minimum(jnp.linalg.norm(a - b), jnp.linalg.norm(a + b)) <= atol


def rpy_to_matrix(rpy):
    """R = Rz(yaw) Ry(pitch) Rx(roll) of rpy = (roll, pitch, yaw) [rad], shape ``(3, 3)``."""
    rpy = jnp.asarray(rpy)
    cr, cp, cy = jnp.cos(rpy)
    sr, sp, sy = jnp.sin(rpy)
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]),
            jnp.stack([-sp, cp * sr, cp * cr]),
        ]
    )


def _safe_atan2(y, x):
    zero = (x == 0) & (y == 0)
    return jnp.where(zero, jnp.zeros_like(x), jnp.arctan2(y, jnp.where(zero, 1.0, x)))


def matrix_to_rpy(R, *, gimbal_tol=None):
    """Roll-pitch-yaw (φ, θ, ψ) [rad] of R = Rz(ψ) Ry(θ) Rx(φ), shape ``(3,)``.

        θ = atan2(−R₂₀, √(R₀₀² + R₁₀²)),  ψ = atan2(R₁₀, R₀₀),
        φ = atan2(s_ψ R₀₂ − c_ψ R₁₂, c_ψ R₁₁ − s_ψ R₀₁)

    φ is read from Rz(ψ)ᵀR = Ry(θ)Rx(φ), which uses the well-conditioned
    entries, so R is reproduced to rounding error even next to gimbal lock.
    (Pitch from atan2 rather than asin(−R₂₀) needs no clipping and keeps full
    precision at θ ≈ ±π/2.) At gimbal lock, |cos θ| ≤ ``gimbal_tol``
    (default 100 ε of the dtype), ψ is set to 0 and φ carries the rotation.
    """
    R = jnp.asarray(R)
    if gimbal_tol is None:
        gimbal_tol = 100 * jnp.finfo(R.dtype).eps
    cp = _safe_norm(jnp.stack([R[0, 0], R[1, 0]]))  # finite derivative at exact gimbal lock
    pitch = jnp.arctan2(-R[2, 0], cp)
    locked = cp <= gimbal_tol
    yaw = jnp.where(locked, jnp.zeros_like(cp), _safe_atan2(R[1, 0], R[0, 0]))
    cy, sy = jnp.cos(yaw), jnp.sin(yaw)
    roll = _safe_atan2(sy * R[0, 2] - cy * R[1, 2], cy * R[1, 1] - sy * R[0, 1])
    return jnp.stack([roll, pitch, yaw])


def is_gimbal_locked(rpy, *, tol=1e-9):
    """Whether |cos pitch| ≤ tol (pitch = ±π/2: roll and yaw rotate about the same axis)."""
    return jnp.abs(jnp.cos(jnp.asarray(rpy)[1])) <= tol


def rpy_to_quat(rpy):
    """Quaternion (w, x, y, z), w ≥ 0, of rpy = (roll, pitch, yaw) [rad] (R = Rz Ry Rx)."""
    rpy = jnp.asarray(rpy)
    cr, cp, cy = jnp.cos(0.5 * rpy)
    sr, sp, sy = jnp.sin(0.5 * rpy)
    q = jnp.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    return quat_canonical(q)


def quat_to_rpy(q):
    """Roll-pitch-yaw [rad] of a quaternion (w, x, y, z), via :func:`matrix_to_rpy`."""
    return matrix_to_rpy(quat_to_matrix(q))


def axis_angle_to_matrix(axis, angle):
    """R = I + sin α [â] + (1 − cos α)[â]² for a unit axis â (normalised here), ``(3, 3)``."""
    axis = jnp.asarray(axis)
    a = axis / jnp.linalg.norm(axis)
    x, y, z = a[0], a[1], a[2]
    zero = jnp.zeros_like(x)
    K = jnp.stack([jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])])
    angle = jnp.asarray(angle, a.dtype)
    return jnp.eye(3, dtype=a.dtype) + jnp.sin(angle) * K + (1 - jnp.cos(angle)) * (K @ K)


def axis_angle_to_quat(axis, angle):
    """Quaternion (cos α/2, sin α/2 â), canonicalised to w ≥ 0, shape ``(4,)``."""
    axis = jnp.asarray(axis)
    a = axis / jnp.linalg.norm(axis)
    angle = jnp.asarray(angle, a.dtype)
    return quat_canonical(jnp.concatenate([jnp.cos(0.5 * angle)[None], jnp.sin(0.5 * angle) * a]))


def quat_to_axis_angle(q):
    """(axis ``(3,)``, angle ∈ [0, π]) of a quaternion; axis = (1, 0, 0) for the identity.

    Values and derivatives are finite everywhere; at the identity the axis is
    not defined (its derivative is returned as 0) and the angle 2‖q_v‖ has a
    cone point (derivative 0).
    """
    q = quat_canonical(q)
    v = q[1:]
    n = _safe_norm(v)  # derivative 0, not NaN, at the identity (the angle's cone point)
    tiny = n <= jnp.finfo(q.dtype).tiny ** 0.5
    angle = 2.0 * jnp.arctan2(n, q[0])
    axis = jnp.where(tiny, jnp.asarray([1.0, 0.0, 0.0], q.dtype), v / jnp.where(tiny, 1.0, n))
    return axis, angle


def matrix_to_axis_angle(R):
    """(axis ``(3,)``, angle ∈ [0, π]) of a rotation matrix (via the quaternion)."""
    return quat_to_axis_angle(matrix_to_quat(R))
