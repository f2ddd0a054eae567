"""rbx: differentiable robotics in JAX.

A system is its kinetic and potential energy plus non-conservative forces;
M(q), C(q, q̇), G(q), forward and inverse dynamics follow by autodiff. The
public API is exactly what this file re-exports, grouped by topic.
"""

# ruff: noqa: I001  (imports are grouped by topic below, sorted within each group)

__version__ = "0.1.0"

# --- engine (issue 2) -------------------------------------------------------
from ._config import ConfigError as ConfigError
from ._config import from_dict as from_dict
from ._config import option as option
from ._config import to_dict as to_dict
from ._dynamics import bias_force as bias_force
from ._dynamics import coriolis_matrix as coriolis_matrix
from ._dynamics import forward_dynamics as forward_dynamics
from ._dynamics import generalized_force as generalized_force
from ._dynamics import gravity_vector as gravity_vector
from ._dynamics import inverse_dynamics as inverse_dynamics
from ._dynamics import kinetic_energy as kinetic_energy
from ._dynamics import mass_matrix as mass_matrix
from ._dynamics import potential_energy as potential_energy
from ._dynamics import total_energy as total_energy
from ._friction import coulomb_friction as coulomb_friction
from ._friction import stribeck_friction as stribeck_friction
from ._friction import viscous_friction as viscous_friction
from ._integrators import INTEGRATORS as INTEGRATORS
from ._integrators import ORDERS as ORDERS
from ._integrators import Trajectory as Trajectory
from ._integrators import euler_step as euler_step
from ._integrators import make_accel as make_accel
from ._integrators import rk4_step as rk4_step
from ._integrators import semi_implicit_euler_step as semi_implicit_euler_step
from ._integrators import simulate as simulate
from ._integrators import verlet_step as verlet_step
from ._linalg import cholesky_solve as cholesky_solve
from ._math import cos as cos
from ._math import sin as sin
from ._math import sincos as sincos
from ._progress import Progress as Progress
from ._rundir import Run as Run
from ._system import State as State
from ._system import System as System
from ._system import params_dataclass as params_dataclass

# --- sweeps, phase portraits, Lyapunov (issue 3) ----------------------------
from ._integrators import FinalState as FinalState
from ._integrators import simulate_final as simulate_final
from ._lyapunov import Counterexamples as Counterexamples
from ._lyapunov import find_lyapunov_counterexamples as find_lyapunov_counterexamples
from ._lyapunov import lyapunov_rate as lyapunov_rate
from ._sweep import SweepResult as SweepResult
from ._sweep import grid_states as grid_states
from ._sweep import random_states as random_states
from ._sweep import sweep as sweep

# --- kinematics (issue 4): rbx.screw, rbx.rotations, rbx.units --------------
from . import rotations as rotations
from . import screw as screw
from . import units as units
from . import closed_chain as closed_chain
from ._ik import IKResult as IKResult
from ._ik import IKStatus as IKStatus
from ._ik import ik_dls as ik_dls
from ._ik import ik_dls_batch as ik_dls_batch
from ._ik import ik_optax as ik_optax
from ._ik import position_posture_cost as position_posture_cost

# --- actuators, friction, control (issue 5) ---------------------------------
from ._actuators import DCMotor as DCMotor
from ._actuators import OperatingPoint as OperatingPoint
from ._actuators import ak80_6 as ak80_6
from ._actuators import dc_motor_from_electrical as dc_motor_from_electrical
from ._actuators import operating_point as operating_point
from ._actuators import output_no_load_speed as output_no_load_speed
from ._actuators import output_speed_limit as output_speed_limit
from ._actuators import output_stall_torque as output_stall_torque
from ._actuators import output_torque_limit as output_torque_limit
from ._actuators import reflected_inertia as reflected_inertia
from ._actuators import rotor_kinetic_energy as rotor_kinetic_energy
from ._actuators import saturate as saturate
from ._actuators import torque_limits as torque_limits
from ._actuators import torque_speed_line as torque_speed_line
from ._actuators import with_rotor_inertia as with_rotor_inertia
from ._control import clipped as clipped
from ._control import computed_torque_controller as computed_torque_controller
from ._control import constant_reference as constant_reference
from ._control import energy_shaping_controller as energy_shaping_controller
from ._control import lqr_controller as lqr_controller
from ._control import lqr_region_level as lqr_region_level
from ._control import pd_controller as pd_controller
from ._control import pd_gravity_controller as pd_gravity_controller
from ._control import region_value as region_value
from ._control import saturated as saturated
from ._control import sinusoidal_reference as sinusoidal_reference
from ._control import swing_up_controller as swing_up_controller
from ._control import switching_controller as switching_controller
from ._control import trajectory_reference as trajectory_reference
from ._control import wrap_angle as wrap_angle
from ._friction import FrictionParams as FrictionParams
from ._friction import atan_friction as atan_friction
from ._friction import joint_friction as joint_friction
from ._friction import smooth_sign as smooth_sign
from ._friction import with_friction as with_friction
from ._lqr import LQR as LQR
from ._lqr import linearize as linearize
from ._lqr import lqr_design as lqr_design
from ._lqr import lqr_gain as lqr_gain
from ._lqr import solve_continuous_are as solve_continuous_are

# --- identification (issue 6) -----------------------------------------------
from ._data import DataError as DataError
from ._data import Recording as Recording
from ._data import load_recording as load_recording
from ._data import make_recording as make_recording
from ._filters import FilteredData as FilteredData
from ._filters import differentiate as differentiate
from ._filters import resample_uniform as resample_uniform
from ._filters import savgol_coefficients as savgol_coefficients
from ._filters import savgol_filter as savgol_filter
from ._identification import DerivativeData as DerivativeData
from ._identification import Estimate as Estimate
from ._identification import Parameterization as Parameterization
from ._identification import Windows as Windows
from ._identification import concat_windows as concat_windows
from ._identification import confidence_interval as confidence_interval
from ._identification import equation_error_solver as equation_error_solver
from ._identification import field_parameterization as field_parameterization
from ._identification import fit_equation_error as fit_equation_error
from ._identification import fit_output_error as fit_output_error
from ._identification import gauss_newton_uncertainty as gauss_newton_uncertainty
from ._identification import identifiable_combinations as identifiable_combinations
from ._identification import linear_least_squares as linear_least_squares
from ._identification import make_windows as make_windows
from ._identification import output_error_solver as output_error_solver
from ._identification import pad_windows as pad_windows
from ._identification import pendulum_parameterization as pendulum_parameterization
from ._identification import planar_2r_parameterization as planar_2r_parameterization
from ._identification import predicted_torque as predicted_torque
from ._identification import regressor as regressor
from ._identification import shooting_predictions as shooting_predictions
from ._identification import shooting_rmse as shooting_rmse
from ._identification import simulate_zoh as simulate_zoh
from ._identification import trim_windows as trim_windows
from ._identification import window_rmse as window_rmse
from ._excitation import ExcitationMetrics as ExcitationMetrics
from ._excitation import FourierCoefficients as FourierCoefficients
from ._excitation import design_excitation as design_excitation
from ._excitation import excitation_metrics as excitation_metrics
from ._excitation import fourier_trajectory as fourier_trajectory
from ._excitation import information_matrix as information_matrix
