"""The integrator registry: step, order and symplecticity; one step of each in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rbx
from rbx.sim import INTEGRATORS, Integrator, integrator


def _oscillator(q, qd, t):  # q̈ = −q
    return -q


def test_registry_entries():
    assert set(INTEGRATORS) == {"euler", "semi_implicit_euler", "verlet", "rk4"}
    expected = {
        "euler": (rbx.sim.euler_step, 1, False),
        "semi_implicit_euler": (rbx.sim.semi_implicit_euler_step, 1, True),
        "verlet": (rbx.sim.verlet_step, 2, True),
        "rk4": (rbx.sim.rk4_step, 4, False),
    }
    for name, (step, order, symplectic) in expected.items():
        entry = integrator(name)
        assert isinstance(entry, Integrator)
        assert entry.step is step and entry.order == order and entry.symplectic is symplectic
    with pytest.raises(ValueError, match=r"unknown integrator method='midpoint'; allowed"):
        integrator("midpoint")


@pytest.mark.parametrize("name", sorted(INTEGRATORS))
def test_one_step_of_the_harmonic_oscillator(name):
    """One step from (q, q̇) = (1, 0.5) with h = 0.1, against the hand-expanded formulas."""
    q, v, h = 1.0, 0.5, 0.1
    if name == "euler":
        ref = (q + h * v, v - h * q)
    elif name == "semi_implicit_euler":
        v1 = v - h * q
        ref = (q + h * v1, v1)
    elif name == "verlet":  # a(q) only: exact in one pass
        vh = v - 0.5 * h * q
        q1 = q + h * vh
        ref = (q1, vh - 0.5 * h * q1)
    else:  # RK4 on the linear system is its 4th-order Taylor polynomial of exp(hA)
        A = np.array([[0.0, 1.0], [-1.0, 0.0]])
        P = sum(np.linalg.matrix_power(h * A, k) / math.factorial(k) for k in range(5))
        ref = tuple(P @ np.array([q, v]))
    out = INTEGRATORS[name](_oscillator, rbx.State(np.array([q]), np.array([v])), 0.0, h)
    np.testing.assert_allclose([float(out.q[0]), float(out.qd[0])], ref, rtol=1e-14)
