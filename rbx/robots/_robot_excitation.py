"""Excitation trajectories for robot identification: Fourier joint motions that make the
base-parameter regressor well conditioned within the joint, speed and torque limits.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, descend
from ..identification import (
    FourierCoefficients,
    fourier_trajectory,
)
from ._inertial import parameter_vector
from ._lagrangian import joint_spring_torque
from ._model import Robot, RobotParams, require_fixed_base
from ._regressor import BaseParameters, torque_regressor

# ---------------------------------------------------------------------------
# excitation


class RobotExcitation(NamedTuple):
    """Score of an excitation: log det(Y_bᵀ Y_b / T) of the base parameters, and the
    worst relative limit violation (0: within every limit)."""

    logdet: Array
    max_violation: Array


def _limits(robot: Robot, q_limits, qd_max, tau_max, dtype):
    lo = robot.limits.lower if q_limits is None else np.asarray(q_limits, float)[:, 0]
    hi = robot.limits.upper if q_limits is None else np.asarray(q_limits, float)[:, 1]
    qd_max = robot.limits.velocity if qd_max is None else np.broadcast_to(qd_max, (robot.n_q,))
    tau_max = robot.limits.effort if tau_max is None else np.broadcast_to(tau_max, (robot.n_q,))
    for name, x in (("q_limits", np.stack([lo, hi])), ("qd_max", qd_max), ("tau_max", tau_max)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} must be finite for every joint, got {np.asarray(x).tolist()}")
    for name, x in (("qd_max", qd_max), ("tau_max", tau_max)):
        if not np.all(np.asarray(x) > 0):
            raise ValueError(f"{name} must be > 0 for every joint, got {np.asarray(x).tolist()}")
    if not np.all(hi > lo):
        raise ValueError("q_limits: every upper limit must exceed the lower one")
    return tuple(jnp.asarray(x, dtype) for x in (lo, hi, qd_max, tau_max))


def _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples):
    """log det(Y_bᵀ Y_b / T) and the relative violations (q, q̇, τ) of one period."""
    lo, hi, qd_max, tau_max = lims
    t = jnp.arange(n_samples, dtype=c.a.dtype) / (n_samples * base_frequency)
    q, qd, qdd = fourier_trajectory(c, t, base_frequency=base_frequency)
    Y = jax.vmap(lambda a, b, d: torque_regressor(robot, params, a, b, d))(q, qd, qdd)
    Yb = Y[..., np.asarray(idx)].reshape(-1, len(idx))
    sv = jnp.linalg.svd(Yb / jnp.sqrt(n_samples), compute_uv=False)
    logdet = 2 * jnp.sum(jnp.log(sv))
    tau = jnp.einsum("tnp,p->tn", Y, parameter_vector(robot, params))
    tau = tau + jax.vmap(lambda x: joint_spring_torque(robot, params, x))(q)
    half = 0.5 * (hi - lo)
    viol = (
        jnp.maximum(q - hi, lo - q) / half,
        jnp.abs(qd) / qd_max - 1,
        jnp.abs(tau) / tau_max - 1,
    )
    return logdet, viol


_STATIC = ("robot", "idx", "base_frequency", "n_samples")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _score(robot, params, idx, c, alpha, lims, base_frequency, n_samples):
    """(log det, worst violation) of c with its harmonics scaled by alpha."""
    c = c._replace(a=alpha * c.a, b=alpha * c.b)
    logdet, viol = _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples)
    return logdet, jnp.max(jnp.stack([jnp.max(v) for v in viol]))


@functools.partial(jax.jit, static_argnames=_STATIC + ("steps", "learning_rate", "penalty"))
def _adam(robot, params, idx, c0, lims, base_frequency, n_samples, steps, learning_rate, penalty):
    def loss(c):
        logdet, viol = _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples)
        pen = sum(jnp.sum(jax.nn.relu(v) ** 2) for v in viol)
        return -logdet / len(idx) + penalty * pen / n_samples

    import optax  # imported where used: `import rbx` stays light

    d = descend(loss, c0, optax.adam(learning_rate), steps=steps)
    return d.x, d.history


def _coefficients(c, dt=None):
    dt = dt or jnp.asarray(c.a).dtype
    return FourierCoefficients(*(jnp.asarray(x, dt) for x in c))


def excitation_score(
    robot: Robot,
    params: RobotParams,
    basis: BaseParameters,
    coeffs: FourierCoefficients,
    *,
    base_frequency: float,
    n_samples: int,
    q_limits=None,
    qd_max=None,
    tau_max=None,
) -> RobotExcitation:
    """log det of the base parameters' information and the limit violation of a Fourier
    excitation sampled at ``n_samples`` points over one period (limits as in
    :func:`design_robot_excitation`)."""
    c = _coefficients(coeffs)
    lims = _limits(robot, q_limits, qd_max, tau_max, c.a.dtype)
    idx = tuple(int(i) for i in basis.independent)
    logdet, worst = _score(
        robot,
        params,
        idx,
        c,
        jnp.asarray(1.0, c.a.dtype),
        lims,
        float(base_frequency),
        int(n_samples),
    )
    return RobotExcitation(logdet, jnp.maximum(worst, 0.0))


def design_robot_excitation(
    robot: Robot,
    params: RobotParams,
    basis: BaseParameters,
    init: FourierCoefficients,
    *,
    base_frequency: float,
    n_samples: int,
    q_limits=None,
    qd_max=None,
    tau_max=None,
    penalty: float = 1e3,
    steps: int = 200,
    learning_rate: float = 0.02,
):
    """Fourier excitation (:func:`rbx.identification.fourier_trajectory`) maximising
    D-optimality of the base parameters within limits (optax Adam).

    Loss = −log det(Y_bᵀ Y_b / T)/r + μ Σ relu(v)² / T over the T = ``n_samples``
    samples of one period 1/``base_frequency``, with the relative violations v of
    the position limits ((q − q_max)/half-range), |q̇|/q̇_max − 1 and |τ|/τ_max − 1
    (τ from ``params``). Limits default to ``robot.limits`` (must be finite).
    The penalty leaves a small excess; the optimised harmonics (a, b) are then
    scaled by the largest factor in [0, 1] (bisection) that meets every limit, so
    the result lies within the limits at its samples. ``steps = 0`` only scales
    ``init`` into the limits.

    Returns:
        ``(coefficients, loss_history)``.
    """
    require_fixed_base(robot, "rbx.robots.design_robot_excitation")
    c = _coefficients(init)
    dt = c.a.dtype
    lims = _limits(robot, q_limits, qd_max, tau_max, dt)
    idx = tuple(int(i) for i in basis.independent)
    f, T = float(base_frequency), int(n_samples)
    hist = jnp.zeros(0, dt)
    if steps > 0:
        c, hist = _adam(
            robot, params, idx, c, lims, f, T, int(steps), float(learning_rate), float(penalty)
        )

    def violation(alpha):
        return float(_score(robot, params, idx, c, jnp.asarray(alpha, dt), lims, f, T)[1])

    if violation(1.0) > 0:  # the penalty leaves a small excess: shrink to fit
        if violation(0.0) > 0:
            raise ValueError("the mean posture q0 of the design already violates the limits")
        lo_a, hi_a = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo_a + hi_a)
            lo_a, hi_a = (mid, hi_a) if violation(mid) <= 0 else (lo_a, mid)
        c = c._replace(a=lo_a * c.a, b=lo_a * c.b)
    return c, hist
