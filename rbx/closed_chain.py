"""Closed kinematic chains from a constraint function φ(q) = 0 (Jacobian by autodiff).

Newton projection onto the constraint, the velocity map of the dependent
coordinates and the virtual-work force map; ``rbx.systems.slider_crank`` is
one instance. See ``rbx/_closed_chain.py``.
"""

from ._closed_chain import ProjectionResult as ProjectionResult
from ._closed_chain import constraint_jacobian as constraint_jacobian
from ._closed_chain import constraint_singularity as constraint_singularity
from ._closed_chain import dependent_velocity as dependent_velocity
from ._closed_chain import independent_force as independent_force
from ._closed_chain import project as project
