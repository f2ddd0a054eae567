"""Robots from model files: URDF/MJCF loading, link kinematics, recursive dynamics, pose IK.

A :class:`Robot` is a static tree plus ``robot.params`` (every inertial
number) and ``robot.system``, an ``rbx.System`` whose energies are written
from the link twists, so the whole engine (``rbx.mass_matrix``,
``rbx.forward_dynamics``, ``rbx.simulate``, ...) works on it unchanged.
"""

from ._ik import RobotIKResult as RobotIKResult
from ._ik import default_starts as default_starts
from ._ik import solve_ik as solve_ik
from ._ik import workspace_length as workspace_length
from ._inertial import inertial_from_log_cholesky as inertial_from_log_cholesky
from ._inertial import inertial_parameters as inertial_parameters
from ._inertial import is_physically_consistent as is_physically_consistent
from ._inertial import joint_parameters as joint_parameters
from ._inertial import log_cholesky_from_inertial as log_cholesky_from_inertial
from ._inertial import parameter_names as parameter_names
from ._inertial import parameter_vector as parameter_vector
from ._inertial import params_from_vector as params_from_vector
from ._inertial import pseudo_inertia as pseudo_inertia
from ._inertial import with_inertial_parameters as with_inertial_parameters
from ._inertial_fit import RobotFit as RobotFit
from ._inertial_fit import base_least_squares as base_least_squares
from ._inertial_fit import fit_inertial_parameters as fit_inertial_parameters
from ._kinematics import link_jacobian as link_jacobian
from ._kinematics import link_jacobians as link_jacobians
from ._kinematics import link_pose as link_pose
from ._kinematics import link_poses as link_poses
from ._looped import EAGER_LOOPED_MIN_BODIES as EAGER_LOOPED_MIN_BODIES
from ._looped import UNROLLED_MAX_BODIES as UNROLLED_MAX_BODIES
from ._mjcf import load_mjcf as load_mjcf
from ._mjcf import mjcf_visuals as mjcf_visuals
from ._model import JointLimits as JointLimits
from ._model import Robot as Robot
from ._model import RobotParams as RobotParams
from ._random import random_configuration as random_configuration
from ._recursive import crba as crba
from ._recursive import recursive_forward_dynamics as recursive_forward_dynamics
from ._recursive import rnea as rnea
from ._regressor import BaseParameters as BaseParameters
from ._regressor import base_parameters as base_parameters
from ._regressor import base_parameters_from_regressor as base_parameters_from_regressor
from ._regressor import motor_torque as motor_torque
from ._regressor import stacked_regressor as stacked_regressor
from ._regressor import torque_regressor as torque_regressor
from ._robot_excitation import RobotExcitation as RobotExcitation
from ._robot_excitation import design_robot_excitation as design_robot_excitation
from ._robot_excitation import excitation_score as excitation_score
from ._tree import InertiaWarning as InertiaWarning
from ._tree import ModelError as ModelError
from ._urdf import Visual as Visual
from ._urdf import load_urdf as load_urdf
from ._urdf import urdf_collision_spheres as urdf_collision_spheres
from ._urdf import urdf_visuals as urdf_visuals
from ._whole_body import center_of_mass as center_of_mass
from ._whole_body import center_of_mass_jacobian as center_of_mass_jacobian
from ._whole_body import centroidal_momentum as centroidal_momentum
from ._whole_body import centroidal_momentum_matrix as centroidal_momentum_matrix
from ._whole_body import total_mass as total_mass
