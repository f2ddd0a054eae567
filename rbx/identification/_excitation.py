"""Optimal excitation: finite Fourier-series trajectories that maximise information.

Trajectory (Swevers et al. 1997), per joint i, base angular frequency ω_f:

    q_i(t) = q0_i + Σ_{k=1..K} [ a_ik/(k ω_f) sin(k ω_f t) − b_ik/(k ω_f) cos(k ω_f t) ]

(periodic, so q̇ and q̈ follow analytically). Along N samples the regressor
Y = ∂τ̂/∂θ (:func:`rbx.identification.regressor`) gives the Fisher information of θ under
i.i.d. torque noise σ_τ,  F = YᵀY / σ_τ².  The design maximises
log det(D F D) (D = diag|θ_nom|, relative units; equivalently D-optimality)
or minimises the condition number of Y D, subject to joint, speed and torque
limits handled by quadratic penalties μ Σ relu(|x| − x_max)² (the torque is
τ = ID(q, q̇, q̈; θ_nom)). Optimised with optax Adam by gradients.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Array, descend
from ..core.internal import System
from ._equation_error import predicted_torque, regressor
from ._parameterization import Parameterization


class FourierCoefficients(NamedTuple):
    """Fourier trajectory coefficients: ``q0`` (n,), ``a`` and ``b`` (n, K) [rad/s]."""

    q0: Array
    a: Array
    b: Array


def fourier_trajectory(coeffs: FourierCoefficients, t, *, base_frequency: float):
    """(q, q̇, q̈) of the Fourier series at times ``t`` (T,), each ``(T, n)``.

    Args:
        base_frequency: f [Hz] (ω_f = 2π f); the period is 1/f.
    """
    w = 2 * jnp.pi * base_frequency
    K = coeffs.a.shape[1]
    k = jnp.arange(1, K + 1, dtype=coeffs.a.dtype)
    ph = w * k[None, :] * t[:, None]  # (T, K)
    s, c = jnp.sin(ph), jnp.cos(ph)
    q = coeffs.q0[None, :] + (s @ (coeffs.a / (k * w)).T) - (c @ (coeffs.b / (k * w)).T)
    qd = c @ coeffs.a.T + s @ coeffs.b.T
    qdd = -(s * (k * w)) @ coeffs.a.T + (c * (k * w)) @ coeffs.b.T
    return q, qd, qdd


def information_matrix(system: System, param: Parameterization, theta, q, qd, qdd, *, sigma=1.0):
    """Fisher information F = YᵀY / σ² of θ along (q, q̇, q̈), shape ``(p, p)``."""
    Y = regressor(system, param, theta, q, qd, qdd)
    A = Y.reshape(-1, Y.shape[-1])
    return A.T @ A / sigma**2


class ExcitationMetrics(NamedTuple):
    """Information criteria and limit violations of a trajectory."""

    logdet: Array  # log det(D F D), σ = 1
    condition_number: Array  # cond(Y D)
    max_violation: Array  # largest relative violation of the limits (0: feasible)


def excitation_metrics(
    system, param, theta, q, qd, qdd, *, q_limits, qd_max, tau_max
) -> ExcitationMetrics:
    """Evaluate a trajectory: log det(D F D), cond(Y D), worst relative limit violation."""
    Y = regressor(system, param, theta, q, qd, qdd)
    D = jnp.where(theta != 0, jnp.abs(theta), 1.0)
    A = Y.reshape(-1, Y.shape[-1]) * D[None, :]
    sv = jnp.linalg.svd(A, compute_uv=False)
    logdet = 2 * jnp.sum(jnp.log(sv))
    tau = predicted_torque(system, param, theta, q, qd, qdd)
    lo, hi = jnp.asarray(q_limits)[:, 0], jnp.asarray(q_limits)[:, 1]
    half = 0.5 * (hi - lo)
    viol = jnp.concatenate(
        [
            (jnp.maximum(q - hi, lo - q) / half).ravel(),
            (jnp.abs(qd) / qd_max - 1).ravel(),
            (jnp.abs(tau) / tau_max - 1).ravel(),
        ]
    )
    return ExcitationMetrics(logdet, sv[0] / sv[-1], jnp.maximum(jnp.max(viol), 0.0))


def design_excitation(
    system: System,
    param: Parameterization,
    theta,
    init: FourierCoefficients,
    *,
    base_frequency: float,
    n_samples: int,
    q_limits,
    qd_max,
    tau_max,
    criterion: str = "logdet",
    penalty: float = 1e3,
    steps: int = 300,
    learning_rate: float = 0.02,
):
    """Optimise Fourier coefficients for information within limits (optax Adam).

    Loss = −log det(D F D)/p (or log cond(Y D)) + μ Σ relu(violation)² / N,
    violations relative to the limits: (q outside q_limits)/half-range,
    |q̇|/qd_max − 1, |τ|/tau_max − 1. One period 1/base_frequency is sampled at
    ``n_samples`` points.

    Args:
        theta: nominal θ at which Y and τ are evaluated (a prior guess).
        init: starting coefficients.
        q_limits: ``(n, 2)`` lower/upper [rad]; qd_max, tau_max: ``(n,)``.
        criterion: "logdet" or "cond".

    Returns:
        ``(coefficients, loss_history)``.
    """
    if criterion not in ("logdet", "cond"):
        raise ValueError(f"criterion must be 'logdet' or 'cond', got {criterion!r}")
    theta = jnp.asarray(theta)
    dtype = theta.dtype
    t = jnp.arange(n_samples, dtype=dtype) / (n_samples * base_frequency)
    q_limits = jnp.asarray(q_limits, dtype)
    qd_max = jnp.asarray(qd_max, dtype)
    tau_max = jnp.asarray(tau_max, dtype)
    p = theta.shape[0]
    D = jnp.where(theta != 0, jnp.abs(theta), 1.0)

    def loss(c):
        q, qd, qdd = fourier_trajectory(c, t, base_frequency=base_frequency)
        Y = regressor(system, param, theta, q, qd, qdd)
        A = Y.reshape(-1, p) * D[None, :] / jnp.sqrt(n_samples)
        sv = jnp.linalg.svd(A, compute_uv=False)
        info = -2 * jnp.mean(jnp.log(sv)) if criterion == "logdet" else jnp.log(sv[0] / sv[-1])
        tau = predicted_torque(system, param, theta, q, qd, qdd)
        lo, hi = q_limits[:, 0], q_limits[:, 1]
        half = 0.5 * (hi - lo)
        v = (
            jnp.sum(jax.nn.relu(jnp.maximum(q - hi, lo - q) / half) ** 2)
            + jnp.sum(jax.nn.relu(jnp.abs(qd) / qd_max - 1) ** 2)
            + jnp.sum(jax.nn.relu(jnp.abs(tau) / tau_max - 1) ** 2)
        )
        return info + penalty * v / n_samples

    init = FourierCoefficients(*(jnp.asarray(x, dtype) for x in init))
    import optax  # imported where used: `import rbx` stays light

    def run(c0):
        d = descend(loss, c0, optax.adam(learning_rate), steps=steps)
        return d.x, d.history

    return jax.jit(run)(init)
