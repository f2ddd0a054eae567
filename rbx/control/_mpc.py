"""Receding-horizon MPC by warm-started iLQR, as a zero-order-hold loop.

Every control period h (the step of the model's discrete dynamics F) the
controller solves the H-step problem from the measured state,

    min_{u_0…u_{H−1}} Σ_{j<H} ℓ(x_j, u_j) + ℓ_f(x_H),  x_{j+1} = F(x_j, u_j),  lo ≤ u ≤ hi,

with :func:`rbx.control.ilqr` for a fixed number of iterations, warm-started
from the previous solution shifted by one step (its last input repeated),
applies u_0 held constant over the period to the plant, and repeats.

Why a loop of its own and not a ``Controller`` inside ``rbx.simulate``:
simulate's controller is a memoryless function evaluated at every RK4 stage
(four times per step), so an MPC there would re-solve from a cold start four
times per step and could not hold its input over a period. Here the plant is
stepped by ``plant(x, u)`` (e.g. :func:`rbx.control.rk4_dynamics` of the true
params, with substeps), one solve per period.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Array
from ._boxqp import check_bounds
from ._ilqr import ilqr


class MPCResult(NamedTuple):
    """Closed loop of :func:`simulate_mpc`.

    Attributes:
        X: states, shape ``(steps+1, 2n)``; U: applied inputs ``(steps, m)``.
        predicted_cost: J of each solve, ``(steps,)``.
        converged: each solve's :attr:`Solution.converged <rbx.control.Solution>`,
            ``(steps,)`` (False: that period's input came from an unconverged solve).
        iterations: iLQR iterations each solve used, ``(steps,)``.
    """

    X: Array
    U: Array
    predicted_cost: Array
    converged: Array
    iterations: Array


@functools.partial(jax.jit, static_argnames=("steps", "iterations", "tolerance", "step_tolerance"))
def _mpc(
    plant,
    model,
    running,
    terminal,
    x0,
    U_guess,
    lower,
    upper,
    *,
    steps,
    iterations,
    tolerance,
    step_tolerance,
):
    def period(carry, _):
        x, U = carry
        sol = ilqr(
            model,
            running,
            terminal,
            x,
            U,
            lower=lower,
            upper=upper,
            max_iterations=iterations,
            tolerance=tolerance,
            step_tolerance=step_tolerance,
        )
        u = sol.U[0]
        x_next = plant(x, u)
        U_next = jnp.concatenate([sol.U[1:], sol.U[-1:]], axis=0)
        return (x_next, U_next), (x_next, u, sol.cost, sol.converged, sol.iterations)

    _, (X, U, J, conv, its) = jax.lax.scan(period, (x0, U_guess), None, length=steps)
    return MPCResult(jnp.concatenate([x0[None], X], axis=0), U, J, conv, its)


def simulate_mpc(
    plant,
    model,
    running_cost,
    terminal_cost,
    x0: Array,
    U_guess: Array,
    *,
    steps: int,
    iterations: int = 5,
    lower=-jnp.inf,
    upper=jnp.inf,
    tolerance: float = 1e-10,
    step_tolerance: float = 1e-9,
) -> MPCResult:
    """Run receding-horizon MPC for ``steps`` control periods (see the module docstring).

    Every period applies u_0 of the solve's returned inputs whether or not the
    solve converged: :func:`ilqr` accepts only steps that lower the predicted
    cost, so an unconverged solve's inputs are the best iterate it reached from
    the warm start (inside the bounds); ``MPCResult.converged`` marks those
    periods. A real-time loop has no later input to wait for, so the choice of
    what to do with a flagged period (hold, fall back, stop) is the caller's.

    Args:
        plant: ``x⁺ = plant(x, u)`` over one period (the simulated truth).
        model: the controller's ``F(x, u)`` (same period; may differ from the plant).
        running_cost, terminal_cost: as for :func:`ilqr`.
        x0: initial state ``(2n,)``; U_guess: first warm start ``(H, m)`` (H = horizon).
        steps: control periods simulated; iterations: iLQR iterations per solve
            (its ``max_iterations``).
        lower, upper: input bounds (lower ≤ upper; see :func:`ilqr`).
        tolerance, step_tolerance: each solve's convergence tests (see :func:`ilqr`).
    """
    x0 = jnp.asarray(x0)
    U_guess = jnp.asarray(U_guess, x0.dtype)
    if U_guess.ndim != 2:
        raise ValueError(f"U_guess must have shape (H, m), got {U_guess.shape}")
    check_bounds(lower, upper)
    return _mpc(
        plant,
        model,
        running_cost,
        terminal_cost,
        x0,
        U_guess,
        jnp.asarray(lower, x0.dtype),
        jnp.asarray(upper, x0.dtype),
        steps=int(steps),
        iterations=int(iterations),
        tolerance=float(tolerance),
        step_tolerance=float(step_tolerance),
    )
