"""Actuation: DC motors and gearboxes, torque–speed envelopes, rotor inertia and
joint friction laws.
"""

from ._friction import FrictionParams as FrictionParams
from ._friction import WithFriction as WithFriction
from ._friction import atan_friction as atan_friction
from ._friction import coulomb_friction as coulomb_friction
from ._friction import joint_friction as joint_friction
from ._friction import smooth_sign as smooth_sign
from ._friction import stribeck_friction as stribeck_friction
from ._friction import viscous_friction as viscous_friction
from ._friction import with_friction as with_friction
from ._motors import DCMotor as DCMotor
from ._motors import OperatingPoint as OperatingPoint
from ._motors import WithRotor as WithRotor
from ._motors import ak80_6 as ak80_6
from ._motors import clip_to_motor_envelope as clip_to_motor_envelope
from ._motors import dc_motor_from_electrical as dc_motor_from_electrical
from ._motors import motor_torque as motor_torque
from ._motors import operating_point as operating_point
from ._motors import output_no_load_speed as output_no_load_speed
from ._motors import output_speed_limit as output_speed_limit
from ._motors import output_stall_torque as output_stall_torque
from ._motors import output_torque as output_torque
from ._motors import output_torque_limit as output_torque_limit
from ._motors import reflected_inertia as reflected_inertia
from ._motors import rotor_kinetic_energy as rotor_kinetic_energy
from ._motors import torque_limits as torque_limits
from ._motors import torque_speed_line as torque_speed_line
from ._motors import with_rotor_inertia as with_rotor_inertia
