"""Equation-error fits of a robot's inertial parameters and joint terms.

**Fits.** :func:`fit_inertial_parameters` solves the equation-error least
squares of β and reports Gauss–Newton intervals
(:func:`rbx.identification.gauss_newton_uncertainty`), then refines a
physically consistent θ in the log-Cholesky coordinates (Levenberg–Marquardt)
whose base parameters K θ fit the same torques.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, least_squares
from ..identification import (
    Estimate,
    confidence_interval,
    gauss_newton_uncertainty,
)
from ._inertial import (
    inertial_from_log_cholesky,
    inertial_from_pseudo,
    inertial_parameters,
    log_cholesky_from_inertial,
    pseudo_inertia,
)
from ._lagrangian import joint_spring_torque
from ._model import Robot, RobotParams, require_fixed_base
from ._regressor import BaseParameters, stacked_regressor

# ---------------------------------------------------------------------------
# fits


class RobotFit(NamedTuple):
    """Equation-error fit of a robot's parameters.

    Attributes:
        estimate: least-squares base parameters β̂ with Gauss–Newton uncertainty
            (:class:`rbx.identification.Estimate`, shape ``(r,)``).
        lower, upper: 95 % (or ``level``) interval of β, each ``(r,)``.
        theta_consistent: a physically consistent θ ``(P,)`` (log-Cholesky bodies,
            non-negative joint terms) fitted to the same torques.
        base_consistent: K θ_consistent ``(r,)``.
        rms_ls, rms_consistent: torque RMS residual of each [N·m].
    """

    estimate: Estimate
    lower: Array
    upper: Array
    theta_consistent: Array
    base_consistent: Array
    rms_ls: Array
    rms_consistent: Array


def base_least_squares(Wb, tau, *, level: float = 0.95):
    """β̂ = argmin ‖τ − W_b β‖² with Gauss–Newton uncertainty (jit/vmap-able).

    Args:
        Wb: stacked base regressor ``(N, r)``; tau: stacked torques ``(N,)``.

    Returns:
        ``(Estimate, lower, upper)``: :func:`rbx.identification.gauss_newton_uncertainty`
        (σ̂² = ‖r‖²/(N − r), Cov = σ̂² (W_bᵀ W_b)⁻¹) and the ``level`` interval.
    """
    beta = jnp.linalg.lstsq(Wb, tau)[0]
    est = gauss_newton_uncertainty(tau - Wb @ beta, -Wb, beta)
    lo, hi = confidence_interval(est, level)
    return est, lo, hi


_SOFTPLUS_FLOOR = 0.5


def consistent_start(robot: Robot, params: RobotParams, *, eps: float = 1e-6):
    """Unconstrained start of the consistent fit from (possibly degenerate) params.

    Returns ``(z, w, s)``: log-Cholesky bodies z ``(B − 1, 10)`` (each pseudo-inertia
    shifted by eps·max(1, tr J)·𝟙 to be positive definite), and joint terms
    x = s softplus(w) ``(3 n_m,)`` with scales s = max(x₀, 0.01) and w at least
    softplus⁻¹(0.5) (so that a zero prior does not start on softplus's flat tail).
    """
    J = pseudo_inertia(inertial_parameters(robot, params))
    tr = jnp.maximum(jnp.trace(J, axis1=-2, axis2=-1), 1.0)
    J = J + eps * tr[:, None, None] * jnp.eye(4, dtype=J.dtype)
    z = log_cholesky_from_inertial(inertial_from_pseudo(J))
    x0 = jnp.concatenate([params.damping, params.friction, params.armature])
    s = jnp.maximum(x0, 0.01)
    u = jnp.maximum(x0 / s, _SOFTPLUS_FLOOR)
    return z, u + jnp.log(-jnp.expm1(-u)), s


def consistent_vector(z, w, s) -> Array:
    """θ from log-Cholesky bodies z ``(B − 1, 10)`` and joint terms s softplus(w)."""
    return jnp.concatenate([inertial_from_log_cholesky(z).reshape(-1), s * jax.nn.softplus(w)])


@functools.partial(jax.jit, static_argnames=("steps",))
def _consistent_fit(Rb, beta, K, z0, w0, s, prior, sigma, n_rows, *, steps):
    """LM on ‖R_b (K θ(x) − β̂)‖²/σ̂² + λ N ‖x − x₀‖² (= the torque cost up to a constant)."""
    nz = z0.size
    x0 = jnp.concatenate([z0.reshape(-1), w0])
    sq = jnp.sqrt(prior * n_rows)

    def residual(x):
        th = consistent_vector(x[:nz].reshape(z0.shape), x[nz:], s)
        return jnp.concatenate([Rb @ (K @ th - beta) / sigma, sq * (x - x0)])

    x, _ = least_squares(residual, x0, method="gauss_newton", steps=steps, learning_rate=0.0)
    return consistent_vector(x[:nz].reshape(z0.shape), x[nz:], s)


_base_least_squares = jax.jit(base_least_squares, static_argnames=("level",))


def fit_inertial_parameters(
    robot: Robot,
    basis: BaseParameters,
    q,
    qd,
    qdd,
    tau,
    *,
    prior: RobotParams | None = None,
    prior_weight: float = 1e-6,
    steps: int = 300,
    level: float = 0.95,
) -> RobotFit:
    """Equation-error fit of the base parameters and a physically consistent θ.

    1. Least squares β̂ = argmin ‖τ − Y_base β‖² over the stacked samples, with
       Gauss–Newton covariance σ̂² (Y_baseᵀ Y_base)⁻¹ and ``level`` intervals
       (:func:`base_least_squares`; calibrated for independent, equal-variance
       torque noise and exact states).
    2. Levenberg–Marquardt (``steps`` iterations) over log-Cholesky bodies and
       softplus joint terms x (:func:`consistent_start`) of
       ‖(τ − Y θ(x))/σ̂‖² + λ N ‖x − x₀‖², x₀ from ``prior`` (default
       ``robot.params``), λ = ``prior_weight``: a weak pull that fixes the
       directions the data leave free, so θ is physical and K θ fits the torques.
       Since ‖τ − Y θ‖² = ‖τ − Y_b β̂‖² + ‖R_b (K θ − β̂)‖² (Y_b = Q_b R_b), the
       iterations run on the r-dimensional second term.

    The joint springs (``prior.stiffness``, ``prior.spring_reference``) are
    known: their torque is subtracted from ``tau`` before the fit.

    Args:
        q, qd, qdd, tau: samples, each ``(T, n)`` [rad, rad/s, rad/s², N·m].
        basis: from :func:`base_parameters`.
    """
    require_fixed_base(robot, "rbx.robots.fit_inertial_parameters")
    q, qd, qdd, tau = (jnp.asarray(x) for x in (q, qd, qdd, tau))
    for name, x in (("qd", qd), ("qdd", qdd), ("tau", tau)):
        if x.shape != q.shape:
            raise ValueError(f"{name} has shape {x.shape}, q has {q.shape}")
    if q.ndim != 2 or q.shape[1] != robot.n_q:
        raise ValueError(f"q must have shape (T, {robot.n_q}), got {q.shape}")
    if q.shape[0] * robot.n_q <= basis.rank:
        raise ValueError(f"{q.shape[0]} samples are too few for {basis.rank} base parameters")
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd), ("tau", tau)):
        if not np.all(np.isfinite(np.asarray(x))):
            raise ValueError(f"{name} has non-finite entries")
    prior = robot.params if prior is None else prior
    W = stacked_regressor(robot, prior, q, qd, qdd)
    springs = jax.vmap(lambda x: joint_spring_torque(robot, prior, x))(q.astype(W.dtype))
    t = (tau - springs).reshape(-1)  # the springs are known: Y θ = τ − τ_s
    est, lo, hi = _base_least_squares(basis.base_regressor(W), t, level=level)
    z0, w0, s = consistent_start(robot, prior)
    dt = W.dtype
    sigma = jnp.sqrt(jnp.maximum(est.sigma2, jnp.finfo(dt).tiny))
    Rb = jnp.linalg.qr(basis.base_regressor(W), mode="r")
    th = _consistent_fit(
        Rb,
        est.theta,
        jnp.asarray(basis.K, dt),
        z0.astype(dt),
        w0.astype(dt),
        s.astype(dt),
        jnp.asarray(prior_weight, dt),
        sigma,
        t.shape[0],
        steps=steps,
    )
    rms = lambda e: jnp.sqrt(jnp.mean(e**2))
    return RobotFit(
        estimate=est,
        lower=lo,
        upper=hi,
        theta_consistent=th,
        base_consistent=basis.base(th),
        rms_ls=rms(t - basis.base_regressor(W) @ est.theta),
        rms_consistent=rms(t - W @ th),
    )
