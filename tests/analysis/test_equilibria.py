"""stable_equilibrium and energy_barrier against closed forms."""

import math

import numpy as np
import pytest

import rbx
from rbx.systems import pendulum, planar_2r


def test_pendulum_equilibrium_and_barrier_closed_form():
    p = pendulum.Params(mass=2.0, length=0.5, gravity=9.0)
    q = rbx.analysis.stable_equilibrium(pendulum.system, p)
    assert abs(float(rbx.core.wrap_angle(q[0]))) < 1e-12
    # upright: V(π) = m g l (1 − cos π) = 2 m g l
    assert rbx.analysis.energy_barrier(pendulum.system, p, q) == pytest.approx(2 * 2.0 * 9.0 * 0.5)


def test_planar_2r_equilibrium_and_barrier_closed_form():
    a = planar_2r.Params(mx1=0.7, mx2=0.3, m2=1.5, l1=0.8)
    q = rbx.analysis.stable_equilibrium(planar_2r.system, a)
    np.testing.assert_allclose(np.asarray(rbx.core.wrap_angle(q)), [-math.pi / 2, 0.0], atol=1e-10)
    # V = g[(mx1 + m2 l1) sin q1 + mx2 sin(q1 + q2)]: the lowest saddle is link 2 up,
    # 2 g mx2 above the minimum; the others are 2 g (mx1 + m2 l1) and 2 g (mx1 + m2 l1 + mx2)... up.
    V_min = -9.81 * (0.7 + 1.5 * 0.8 + 0.3)
    barrier = rbx.analysis.energy_barrier(planar_2r.system, a, q)
    assert barrier - V_min == pytest.approx(2 * 9.81 * 0.3, rel=1e-12)


def test_planar_2r_barrier_when_link_1_is_the_lower_saddle():
    # mx2 > mx1 + m2 l1: lifting link 1 alone (q1 up, q2 = π folds link 2 down) is cheaper.
    a = planar_2r.Params(mx1=0.1, mx2=2.0, m2=0.5, l1=1.0, zz1=1.0, zz2=3.0)
    q = rbx.analysis.stable_equilibrium(planar_2r.system, a)
    V_min = -9.81 * (0.1 + 0.5 + 2.0)
    barrier = rbx.analysis.energy_barrier(planar_2r.system, a, q)
    assert barrier - V_min == pytest.approx(2 * 9.81 * (0.1 + 0.5), rel=1e-12)
