"""Units: m ↔ in (0.0254 exact), rad ↔ deg (180/π), J ↔ ft·lbf (1.3558179483), pose conventions.

Pose conventions: (metres, quaternion (w, x, y, z)) ↔ (inches, roll-pitch-yaw
in degrees, R = Rz(yaw) Ry(pitch) Rx(roll)); the round trip is exact to ~1e-15.
"""

from ._units import DEG_PER_RAD as DEG_PER_RAD
from ._units import INCH_PER_METRE as INCH_PER_METRE
from ._units import JOULE_PER_FOOT_POUND_FORCE as JOULE_PER_FOOT_POUND_FORCE
from ._units import METRE_PER_INCH as METRE_PER_INCH
from ._units import degrees_to_radians as degrees_to_radians
from ._units import foot_pounds_to_joules as foot_pounds_to_joules
from ._units import inches_to_metres as inches_to_metres
from ._units import joules_to_foot_pounds as joules_to_foot_pounds
from ._units import metres_to_inches as metres_to_inches
from ._units import pose_from_inches_rpy_degrees as pose_from_inches_rpy_degrees
from ._units import pose_to_inches_rpy_degrees as pose_to_inches_rpy_degrees
from ._units import radians_to_degrees as radians_to_degrees
