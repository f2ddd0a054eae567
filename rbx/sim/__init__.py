"""Simulation: fixed-step integrators, rollouts in ``lax.scan`` and batched,
chunked, sharded sweeps.

``rbx.simulate`` and ``rbx.sweep`` live at the top level.
"""

from ._checkpoint import CheckpointMismatch as CheckpointMismatch
from ._checkpoint import CorruptChunkWarning as CorruptChunkWarning
from ._checkpoint import SweepInterrupted as SweepInterrupted
from ._checkpoint import SweepStore as SweepStore
from ._checkpoint import UnfingerprintableInput as UnfingerprintableInput
from ._integrators import INTEGRATORS as INTEGRATORS
from ._integrators import Integrator as Integrator
from ._integrators import euler_step as euler_step
from ._integrators import integrator as integrator
from ._integrators import rk4_step as rk4_step
from ._integrators import semi_implicit_euler_step as semi_implicit_euler_step
from ._integrators import verlet_step as verlet_step
from ._progress import Progress as Progress
from ._rollout import FinalState as FinalState
from ._rollout import Trajectory as Trajectory
from ._rollout import make_accel as make_accel
from ._rollout import simulate_final as simulate_final
from ._sweep import SweepResult as SweepResult
from ._sweep import grid_states as grid_states
from ._sweep import random_states as random_states
