"""Screw theory for any serial chain: so(3)/se(3), exp/log, adjoint, PoE kinematics, Jacobians.

Twists and screw axes are 6-vectors ordered ``(ω, v)`` and a chain is an
``(n, 6)`` array of screw axes plus the home pose ``M_home`` (4×4), as in
Lynch & Park, *Modern Robotics*, and the ``modern_robotics`` package::

    from rbx import screw
    T = screw.fk_space(S, M, q)          # exp([S1]q1)···exp([Sn]qn) M
    Js = screw.jacobian_space(S, q)      # (6, n)

All functions are single-example, jit/vmap/grad-safe (finite, exact
derivatives at the identity and at rotation angle π) and keep the dtype.
"""

from ._ik import IKResult as IKResult
from ._ik import IKStatus as IKStatus
from ._ik import ik_dls as ik_dls
from ._ik import ik_dls_batch as ik_dls_batch
from ._ik import ik_optax as ik_optax
from ._ik import position_posture_cost as position_posture_cost
from ._lie import ad as ad
from ._lie import adjoint as adjoint
from ._lie import analytic_jacobian as analytic_jacobian
from ._lie import body_screws as body_screws
from ._lie import exp_se3 as exp_se3
from ._lie import exp_so3 as exp_so3
from ._lie import fk_body as fk_body
from ._lie import fk_space as fk_space
from ._lie import geometric_jacobian as geometric_jacobian
from ._lie import hat as hat
from ._lie import helical_screw as helical_screw
from ._lie import inverse_transform as inverse_transform
from ._lie import jacobian_body as jacobian_body
from ._lie import jacobian_space as jacobian_space
from ._lie import log_se3 as log_se3
from ._lie import log_so3 as log_so3
from ._lie import make_transform as make_transform
from ._lie import point_position as point_position
from ._lie import prismatic_screw as prismatic_screw
from ._lie import revolute_screw as revolute_screw
from ._lie import screw_axis as screw_axis
from ._lie import vee as vee
