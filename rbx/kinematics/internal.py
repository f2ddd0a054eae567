"""The kinematics names that rbx's own packages use: the checks of rigid-transform targets,
and the permutation between Pinocchio's (ν, ω) order and rbx's twists (ω, ν)."""

from ._free_flyer import from_twist as from_twist
from ._free_flyer import to_twist as to_twist
from ._reach import check_rigid_targets as check_rigid_targets
from ._reach import is_rigid_transform as is_rigid_transform
