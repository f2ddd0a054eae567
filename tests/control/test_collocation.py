"""Direct collocation against a closed-form minimum-time solution and against iLQR's optimum."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _optimized import DEFAULT_CODE_GENERATION
from jax.tree_util import Partial

from rbx.control import (
    collocate,
    effort_cost,
    ilqr,
    quadratic_cost,
    rk4_dynamics,
    state_derivative,
    terminal_quadratic_cost,
)
from rbx.systems import pendulum


def _double_integrator(x, u):
    return jnp.array([x[1], u[0]])


def _zero_terminal(x):
    return 0.0 * x[0]


@pytest.mark.parametrize(("method", "tol"), [("trapezoidal", 2e-3), ("hermite_simpson", 2e-5)])
def test_minimum_time_double_integrator(method, tol):
    """ẍ = u, |u| ≤ 1, rest to rest over distance d: bang-bang, T* = 2 √d (closed form)."""
    N, d = 40, 1.0
    x0, xf = jnp.zeros(2), jnp.array([d, 0.0])
    s = collocate(
        Partial(_double_integrator),
        effort_cost(R=jnp.array([0.0])),
        Partial(_zero_terminal),
        x0,
        jnp.linspace(x0, xf, N + 1),
        jnp.zeros((N + 1, 1)),
        T=3.0,
        T_bounds=(0.5, 5.0),
        x_final=xf,
        time_weight=1.0,
        u_bounds=(-1.0, 1.0),
        method=method,
    )
    assert bool(s.converged) and float(s.stationarity) <= 1e-8  # 1 % of the tolerance
    assert float(s.defect) < 1e-6 and float(s.bound_violation) < 1e-6
    assert abs(float(s.T) - 2.0 * np.sqrt(d)) < tol
    assert float(s.U[0, 0]) == pytest.approx(1.0, abs=1e-4)
    assert float(s.U[-1, 0]) == pytest.approx(-1.0, abs=1e-4)


SWING_UP = dict(
    p=pendulum.Params(mass=0.766, length=0.5, inertia=0.19, damping=0.006),
    h=0.02,
    N=150,
    umax=1.5,
    xr=jnp.array([np.pi, 0.0]),
    Qr=jnp.array([1.0, 0.1]),
    Rr=jnp.array([0.1]),
    Qf=jnp.array([100.0, 10.0]),
)


def _run_time_bound(solve):
    """``solve()`` compiled with XLA's default code generation: these solves run for
    seconds (thousands of L-BFGS iterations), where the suite's quick code generation is
    three times slower (tests/_optimized.py)."""
    return jax.jit(solve).lower().compile(compiler_options=DEFAULT_CODE_GENERATION)()


@functools.cache
def _ilqr_swing_up():
    c = SWING_UP
    F = rk4_dynamics(pendulum.system, c["p"], dt=c["h"])
    return _run_time_bound(
        lambda: ilqr(
            F,
            quadratic_cost(Q=c["Qr"] * c["h"], R=c["Rr"] * c["h"], x_ref=c["xr"]),
            terminal_quadratic_cost(Q=c["Qf"], x_ref=c["xr"]),
            jnp.zeros(2),
            jnp.zeros((c["N"], 1)),
            lower=-c["umax"],
            upper=c["umax"],
            max_iterations=300,
        )
    )


@pytest.mark.slow
@pytest.mark.parametrize(("method", "rel"), [("trapezoidal", 0.03), ("hermite_simpson", 0.03)])
def test_pendulum_swing_up_agrees_with_ilqr(method, rel):
    c = SWING_UP
    p, h, N, umax, xr = c["p"], c["h"], c["N"], c["umax"], c["xr"]
    ref = _ilqr_swing_up()
    assert bool(ref.converged)
    # from a straight-line guess, not from the iLQR solution
    s = _run_time_bound(
        lambda: collocate(
            state_derivative(pendulum.system, p),
            quadratic_cost(Q=c["Qr"], R=c["Rr"], x_ref=xr),
            terminal_quadratic_cost(Q=c["Qf"], x_ref=xr),
            jnp.zeros(2),
            jnp.linspace(jnp.zeros(2), xr, N + 1),
            jnp.zeros((N + 1, 1)),
            T=h * N,
            u_bounds=(-umax, umax),
            method=method,
        )
    )
    # not converged (stationarity 0.16 after the 30 outer iterations, measured): the cost
    # below is that of a feasible iterate, which moves with rounding by ~2 % (Hermite–Simpson:
    # 0.6 % above iLQR's with XLA's default code generation, 1.9 % under another; see
    # docs/trajectory_optimisation.md); constraint violation reported, and small against
    # the state's scale (π rad)
    assert float(s.defect) < 1e-4 and float(s.bound_violation) < 1e-5
    # same optimum: the costs of the two transcriptions differ by their O(h²)
    # discretisations (zero-order-hold RK4 vs piecewise-linear/quadratic inputs);
    # measured at h = 0.02 s: see docs/trajectory_optimisation.md
    assert abs(float(s.cost) - float(ref.cost)) < rel * float(ref.cost)
    assert float(jnp.max(jnp.abs(s.U))) <= umax + 1e-5
    np.testing.assert_allclose(s.X[-1], xr, atol=0.05)


def test_bad_method_is_named():
    with pytest.raises(ValueError, match="method"):
        collocate(
            Partial(_double_integrator),
            effort_cost(R=1.0),
            Partial(_zero_terminal),
            jnp.zeros(2),
            jnp.zeros((3, 2)),
            jnp.zeros((3, 1)),
            T=1.0,
            method="euler",
        )


def test_feasible_guess_without_inner_iterations_is_not_converged():
    # ẍ = u rest to rest over distance 1 in T = 1 s, min ∫ ½u² (trapezoidal, N = 10), from
    # a guess that satisfies every defect (sin-shaped velocity, inputs from the defects) but
    # is far from the optimum: with no L-BFGS iterations the violation is 0 at the start,
    # which alone used to be reported as converged
    N, h = 10, 0.1
    v = np.sin(np.pi * np.arange(N + 1) / N)
    p = np.concatenate([[0.0], np.cumsum(0.5 * h * (v[:-1] + v[1:]))])
    v, p = v / p[-1], p / p[-1]
    u = np.zeros(N + 1)
    for i in range(N):
        u[i + 1] = 2 * (v[i + 1] - v[i]) / h - u[i]
    args = (
        Partial(_double_integrator),
        effort_cost(R=jnp.array([1.0])),
        Partial(_zero_terminal),
        jnp.zeros(2),
        jnp.asarray(np.stack([p, v], 1)),
        jnp.asarray(u[:, None]),
    )
    kw = dict(T=1.0, x_final=jnp.array([1.0, 0.0]), method="trapezoidal")
    stuck = collocate(*args, inner_iterations=0, **kw)
    assert float(stuck.defect) < 1e-12  # feasible ...
    assert not bool(stuck.converged)  # ... but not a minimiser, and flagged
    assert float(stuck.stationarity) > 0.1
    s = collocate(*args, **kw)
    assert bool(s.converged) and float(s.stationarity) <= 1e-8
    assert float(s.cost) < 0.5 * float(stuck.cost)  # measured 6.23 against 18.9
