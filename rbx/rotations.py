"""Rotation matrix ↔ quaternion ↔ roll-pitch-yaw ↔ axis-angle.

Quaternions are **(w, x, y, z)**, scalar first (Hamilton). Roll-pitch-yaw is
``(roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (intrinsic
Z-Y′-X″, i.e. extrinsic X-Y-Z; SciPy ``from_euler("xyz", ...)``). Compare
quaternions with :func:`quat_distance` or :func:`quat_allclose`, which ignore
the q ≡ −q sign ambiguity. See ``rbx/_rotations.py`` for the details.
"""

from ._rotations import axis_angle_to_matrix as axis_angle_to_matrix
from ._rotations import axis_angle_to_quat as axis_angle_to_quat
from ._rotations import is_gimbal_locked as is_gimbal_locked
from ._rotations import matrix_to_axis_angle as matrix_to_axis_angle
from ._rotations import matrix_to_quat as matrix_to_quat
from ._rotations import matrix_to_rpy as matrix_to_rpy
from ._rotations import quat_allclose as quat_allclose
from ._rotations import quat_canonical as quat_canonical
from ._rotations import quat_conjugate as quat_conjugate
from ._rotations import quat_distance as quat_distance
from ._rotations import quat_multiply as quat_multiply
from ._rotations import quat_to_axis_angle as quat_to_axis_angle
from ._rotations import quat_to_matrix as quat_to_matrix
from ._rotations import quat_to_rpy as quat_to_rpy
from ._rotations import rpy_to_matrix as rpy_to_matrix
from ._rotations import rpy_to_quat as rpy_to_quat
