"""Unit conversions (exact where the definition is exact) and a pose-convention converter.

    1 in = 0.0254 m (exact),  1 rad = 180/π deg,
    1 ft·lbf = 0.3048 m × 0.45359237 kg × 9.80665 m/s² = 1.3558179483314004 J (exact)

The pose converter maps between the (metres, unit quaternion (w, x, y, z))
convention and the (inches, roll-pitch-yaw in degrees) convention, with RPY as
in :mod:`rbx.kinematics` (R = Rz(yaw) Ry(pitch) Rx(roll)). Values keep their dtype.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from ._rotations import matrix_to_rpy, quat_to_matrix, rpy_to_quat

METRE_PER_INCH = 0.0254
"""1 inch in metres (exact, by definition of the international inch)."""
INCH_PER_METRE = 1.0 / METRE_PER_INCH
"""39.37007874… inches per metre."""
DEG_PER_RAD = 180.0 / math.pi
"""57.29577951… degrees per radian."""
JOULE_PER_FOOT_POUND_FORCE = 1.3558179483314004
"""1 ft·lbf in joules: 0.3048 m × (0.45359237 kg × 9.80665 m/s²) = 1.3558179483314004 J exactly
(the international foot and pound and standard gravity are exact by definition); as a float64
this is the nearest double to the exact product."""


def _float(x):
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def metres_to_inches(x):
    """x [m] → x / 0.0254 [in]."""
    x = _float(x)
    return x / jnp.asarray(METRE_PER_INCH, x.dtype)


def inches_to_metres(x):
    """x [in] → 0.0254 x [m]."""
    x = _float(x)
    return x * jnp.asarray(METRE_PER_INCH, x.dtype)


def radians_to_degrees(x):
    """x [rad] → x · 180/π [deg]."""
    x = _float(x)
    return x * jnp.asarray(DEG_PER_RAD, x.dtype)


def degrees_to_radians(x):
    """x [deg] → x · π/180 [rad]."""
    x = _float(x)
    return x / jnp.asarray(DEG_PER_RAD, x.dtype)


def joules_to_foot_pounds(x):
    """E [J] → E / 1.3558179483314004 [ft·lbf]."""
    x = _float(x)
    return x / jnp.asarray(JOULE_PER_FOOT_POUND_FORCE, x.dtype)


def foot_pounds_to_joules(x):
    """E [ft·lbf] → 1.3558179483314004 E [J]."""
    x = _float(x)
    return x * jnp.asarray(JOULE_PER_FOOT_POUND_FORCE, x.dtype)


def pose_to_inches_rpy_degrees(position_m, quat_wxyz):
    """(position [m] ``(3,)``, quaternion (w, x, y, z) ``(4,)``) → (position [in], RPY [deg]).

    RPY = (roll, pitch, yaw) with R = Rz(yaw) Ry(pitch) Rx(roll), from the
    rotation matrix (well conditioned also next to gimbal lock).
    """
    p = metres_to_inches(position_m)
    rpy = matrix_to_rpy(quat_to_matrix(jnp.asarray(quat_wxyz, p.dtype)))
    return p, radians_to_degrees(rpy)


def pose_from_inches_rpy_degrees(position_in, rpy_deg):
    """(position [in] ``(3,)``, RPY [deg] ``(3,)``) → (position [m], quaternion (w, x, y, z)).

    The quaternion is the representative with w ≥ 0.
    """
    p = inches_to_metres(position_in)
    q = rpy_to_quat(degrees_to_radians(jnp.asarray(rpy_deg, p.dtype)))
    return p, q
