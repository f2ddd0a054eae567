"""rbx: differentiable robotics in JAX.

A system is its kinetic and potential energy plus non-conservative forces;
M(q), C(q, q̇), G(q), forward and inverse dynamics follow by autodiff. The
public API is exactly what this file re-exports.
"""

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
from ._progress import Progress as Progress
from ._rundir import Run as Run
from ._system import State as State
from ._system import System as System
from ._system import params_dataclass as params_dataclass

# --- sweeps, phase portraits, Lyapunov (issue 3) ----------------------------

# --- kinematics (issue 4): rbx.screw, rbx.rotations, rbx.units --------------

# --- actuators, friction, control (issue 5) ---------------------------------

# --- identification (issue 6) -----------------------------------------------
