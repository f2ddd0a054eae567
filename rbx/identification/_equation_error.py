"""Equation-error (inverse-dynamics) identification.

With q, q̇, q̈ from a differentiating filter (:func:`rbx.identification.differentiate`),

    r_k = τ_k − τ̂(q_k, q̇_k, q̈_k; θ),   τ̂ = M(q) q̈ + C(q, q̇) q̇ + G(q) − Q_nc(q, q̇)

is minimised over θ. When τ̂ is linear in θ, τ̂ = Y(q, q̇, q̈) θ + τ̂₀ with the
regressor Y = ∂τ̂/∂θ (``jax.jacfwd``), and :func:`linear_least_squares`
gives the closed-form cross-check.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Array, least_squares, value_and_jacfwd
from ..core.internal import System, inverse_dynamics
from ._data import DataError
from ._optimize import jitted_solver
from ._parameterization import Parameterization
from ._uncertainty import Estimate, gauss_newton_uncertainty


class DerivativeData(NamedTuple):
    """q, q̇, q̈ and τ at the same instants, each of shape ``(T, n)``."""

    q: Array
    qd: Array
    qdd: Array
    tau: Array


def predicted_torque(system: System, param: Parameterization, theta, q, qd, qdd) -> Array:
    """τ̂_k = ID(q_k, q̇_k, q̈_k; θ) for every sample, shape ``(T, n)`` [N·m]."""
    params = param.to_params(theta)
    return jax.vmap(lambda a, b, c: inverse_dynamics(system, params, a, b, c))(q, qd, qdd)


def regressor(system: System, param: Parameterization, theta, q, qd, qdd) -> Array:
    """Y = ∂τ̂/∂θ by forward-mode autodiff, shape ``(T, n, p)``.

    For a model linear in θ, τ̂ = Y θ + τ̂(θ = 0) and Y does not depend on θ.
    """
    return jax.jacfwd(lambda th: predicted_torque(system, param, th, q, qd, qdd))(
        jnp.asarray(theta)
    )


def linear_least_squares(
    system: System, param: Parameterization, data: DerivativeData, *, theta=None
):
    """Closed-form least squares for a model linear in θ: θ = argmin ‖τ − Y θ − τ̂₀‖².

    Unconstrained (no positivity); solved by ``lstsq`` of the stacked
    regressor. Returns ``(theta, Y, nonlinearity)``, with ``nonlinearity`` the
    relative misfit ‖τ̂(2θ₀) − 2τ̂(θ₀) + τ̂(0)‖/‖τ̂(θ₀)‖ (≈ 0 when linear).
    """
    q, qd, qdd, tau = (jnp.asarray(getattr(data, k)) for k in DerivativeData._fields)
    th0 = param.theta0(q.dtype) if theta is None else jnp.asarray(theta, q.dtype)
    return _linear_least_squares(system, param, q, qd, qdd, tau, th0)


@functools.partial(jax.jit, static_argnames=("system", "param"))
def _linear_least_squares(system, param, q, qd, qdd, tau, th0):
    Y = regressor(system, param, th0, q, qd, qdd)
    t0 = predicted_torque(system, param, jnp.zeros_like(th0), q, qd, qdd)
    t1 = predicted_torque(system, param, th0, q, qd, qdd)
    t2 = predicted_torque(system, param, 2 * th0, q, qd, qdd)
    nonlin = jnp.linalg.norm(t2 - 2 * t1 + t0) / jnp.maximum(jnp.linalg.norm(t1), 1e-30)
    A = Y.reshape(-1, th0.shape[0])
    sol = jnp.linalg.lstsq(A, (tau - t0).reshape(-1))[0]
    return sol, Y, nonlin


def equation_error_solver(
    system: System,
    param: Parameterization,
    *,
    method: str = "lbfgs",
    steps: int = 200,
    learning_rate: float = 0.0,
):
    """A pure, jit/vmap-able ``solve(data, theta0) -> Estimate`` for the equation error.

    Args:
        system, param: the model.
        method: "lbfgs" (optax), "adam" (optax) or "gauss_newton"
            (Levenberg–Marquardt).
        steps: iterations (Gauss–Newton: the most, it stops once converged; see
            :func:`rbx.core.least_squares`).
        learning_rate: Adam's step, or L-BFGS's (0: its line search).
    """

    def solve(data: DerivativeData, theta0):
        def res_theta(theta):
            return (data.tau - predicted_torque(system, param, theta, *data[:3])).reshape(-1)

        z0 = param.to_unconstrained(theta0)
        z, _ = least_squares(
            lambda z: res_theta(param.from_unconstrained(z)),
            z0,
            method=method,
            steps=steps,
            learning_rate=learning_rate,
        )
        theta = param.from_unconstrained(z)
        return gauss_newton_uncertainty(*value_and_jacfwd(res_theta, theta), theta)

    return solve


def fit_equation_error(
    system: System,
    param: Parameterization,
    data: DerivativeData,
    *,
    theta0=None,
    method: str = "lbfgs",
    steps: int = 200,
    learning_rate: float = 0.0,
) -> Estimate:
    """Minimise the inverse-dynamics residual τ − τ̂(q, q̇, q̈; θ) (see module docstring).

    Args:
        data: :class:`DerivativeData` (e.g. from :func:`rbx.identification.differentiate`).
        theta0: start (default ``param.initial``).
        method, steps, learning_rate: see :func:`equation_error_solver`.
    """
    data = DerivativeData(*(jnp.asarray(getattr(data, k)) for k in DerivativeData._fields))
    if data.q.ndim != 2 or data.q.shape[1] != system.n_q:
        raise DataError(f"data.q must have shape (T, {system.n_q}), got {data.q.shape}")
    if data.q.shape[0] * system.n_q <= param.size:
        raise DataError(
            f"{data.q.shape[0]} samples are too few to fit {param.size} parameters "
            "by equation error"
        )
    th0 = param.theta0(data.q.dtype) if theta0 is None else jnp.asarray(theta0, data.q.dtype)
    solve = jitted_solver(
        equation_error_solver,
        system,
        param,
        method=method,
        steps=steps,
        learning_rate=learning_rate,
    )
    return solve(data, th0)
