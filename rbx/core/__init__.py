"""Building blocks under the engine: the shared type aliases and callable
contracts, callables as pytrees, extended-system params, angle wrapping,
small linear algebra, vectorisable trigonometry, eager calls that compile
once (:func:`eager_jit`), and the one driver of every gradient loop in rbx
(:func:`descend`, over optax) with the least-squares minimisers built on it.

The engine itself (``System``, ``mass_matrix``, ``forward_dynamics``, …) is
re-exported at the top level, ``rbx.<name>``; rbx's own packages take it from
``rbx.core.internal``.
"""

from ._angles import wrap_angle as wrap_angle
from ._compiled import eager_entry as eager_entry
from ._compiled import eager_jit as eager_jit
from ._configuration import ConfigurationSpace as ConfigurationSpace
from ._descent import Descent as Descent
from ._descent import descend as descend
from ._extend import base_params as base_params
from ._extend import on_base as on_base
from ._extend import with_generalized_force as with_generalized_force
from ._least_squares import MAD_TO_SIGMA as MAD_TO_SIGMA
from ._least_squares import ROBUST_EFFICIENCY_SCALE as ROBUST_EFFICIENCY_SCALE
from ._least_squares import ROBUST_LOSSES as ROBUST_LOSSES
from ._least_squares import damped_step as damped_step
from ._least_squares import held_at_bounds as held_at_bounds
from ._least_squares import least_squares as least_squares
from ._least_squares import lm_damping as lm_damping
from ._least_squares import robust_residual as robust_residual
from ._least_squares import value_and_jacfwd as value_and_jacfwd
from ._linalg import cholesky_solve as cholesky_solve
from ._partial import as_tree_partial as as_tree_partial
from ._partial import tree_partial as tree_partial
from ._system import param as param
from ._trig import cos as cos
from ._trig import sin as sin
from ._trig import sincos as sincos
from ._types import Accel as Accel
from ._types import Array as Array
from ._types import Controller as Controller
from ._types import FrictionLaw as FrictionLaw
from ._types import PyTree as PyTree
from ._types import Reduction as Reduction
from ._types import Reference as Reference
from ._types import Step as Step
