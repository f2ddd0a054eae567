"""Control: feedback laws, references, swing-up, LQR design."""

from ._feedback import computed_torque_controller as computed_torque_controller
from ._feedback import constant_reference as constant_reference
from ._feedback import energy_shaping_controller as energy_shaping_controller
from ._feedback import lqr_controller as lqr_controller
from ._feedback import lqr_region_level as lqr_region_level
from ._feedback import motor_limited as motor_limited
from ._feedback import pd_controller as pd_controller
from ._feedback import pd_gravity_controller as pd_gravity_controller
from ._feedback import region_value as region_value
from ._feedback import sinusoidal_reference as sinusoidal_reference
from ._feedback import swing_up_controller as swing_up_controller
from ._feedback import switching_controller as switching_controller
from ._feedback import torque_clipped as torque_clipped
from ._feedback import trajectory_reference as trajectory_reference
from ._lqr import LQR as LQR
from ._lqr import linearize as linearize
from ._lqr import lqr_design as lqr_design
from ._lqr import lqr_gain as lqr_gain
from ._lqr import solve_continuous_are as solve_continuous_are
