"""The kinematics names that rbx's own packages use: the checks of rigid-transform targets."""

from ._reach import check_rigid_targets as check_rigid_targets
from ._reach import is_rigid_transform as is_rigid_transform
