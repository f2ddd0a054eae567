"""Building blocks under the engine: the shared type aliases and callable
contracts, small linear algebra and vectorisable trigonometry.

The engine itself (``System``, ``mass_matrix``, ``forward_dynamics``, …) is
re-exported at the top level, ``rbx.<name>``.
"""

from ._linalg import cholesky_solve as cholesky_solve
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
