"""Robots from model files: URDF/MJCF loading, link kinematics, recursive dynamics, pose IK.

A :class:`Robot` is a static tree plus ``robot.params`` (every inertial
number) and ``robot.system``, an ``rbx.System`` whose energies are written
from the link twists, so the whole engine (``rbx.mass_matrix``,
``rbx.forward_dynamics``, ``rbx.simulate``, ...) works on it unchanged.
"""

from ._ik import RobotIKResult as RobotIKResult
from ._ik import default_starts as default_starts
from ._ik import solve_ik as solve_ik
from ._kinematics import link_jacobian as link_jacobian
from ._kinematics import link_jacobians as link_jacobians
from ._kinematics import link_pose as link_pose
from ._kinematics import link_poses as link_poses
from ._mjcf import load_mjcf as load_mjcf
from ._model import JointLimits as JointLimits
from ._model import Robot as Robot
from ._model import RobotParams as RobotParams
from ._recursive import crba as crba
from ._recursive import recursive_forward_dynamics as recursive_forward_dynamics
from ._recursive import rnea as rnea
from ._tree import ModelError as ModelError
from ._urdf import load_urdf as load_urdf
