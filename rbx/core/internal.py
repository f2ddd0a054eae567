"""The core names that rbx's own packages use and users do not need to import from here.

The engine (``System``, ``mass_matrix``, …) is public at the top level, ``rbx.<name>``;
the modules below ``rbx`` cannot import the top level (it imports them), so they take
the engine from here. The rest are building blocks of the robot recursions and the
run folders: fences, scalar factorisations, atomic writes.
"""

from ._configuration import difference as difference
from ._configuration import integrate as integrate
from ._configuration import require_flat as require_flat
from ._dynamics import bias_force as bias_force
from ._dynamics import coriolis_matrix as coriolis_matrix
from ._dynamics import forward_dynamics as forward_dynamics
from ._dynamics import generalized_force as generalized_force
from ._dynamics import gravity_vector as gravity_vector
from ._dynamics import inverse_dynamics as inverse_dynamics
from ._dynamics import mass_matrix as mass_matrix
from ._dynamics import potential_energy as potential_energy
from ._dynamics import total_energy as total_energy
from ._fence import fence as fence
from ._fence import runtime_one as runtime_one
from ._files import write_atomic as write_atomic
from ._least_squares import LM_DAMPING_INITIAL as LM_DAMPING_INITIAL
from ._linalg import lapack_cholesky_solve as lapack_cholesky_solve
from ._linalg import ldl_solve_scalars as ldl_solve_scalars
from ._system import System as System
from ._system import params_dataclass as params_dataclass
from ._types import State as State
