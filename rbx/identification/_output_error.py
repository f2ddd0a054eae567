"""Output-error identification with multiple shooting.

The recordings are cut into windows (:func:`rbx.identification.make_windows`,
joined across recordings by :func:`rbx.identification.concat_windows`); in
each the model is simulated from the measured state under the measured
torque (:func:`rbx.identification.shooting_predictions`) and

    r = √ω_w m_wk (q_meas(t_k) − q_sim(t_k; θ))   (optionally also w (q̇_meas − q̇_sim))

is minimised by gradients through the integrator (ω the window weights, m
the sample mask of padded windows), in least squares or under a robust loss
Σ ρ(r) (Huber or Cauchy, :func:`rbx.core.robust_residual`) that bounds the pull
of a window an unmeasured force has thrown off. Restarting each window at a measured
state keeps an unstable stretch (near the upright) from blowing up the fit.
Optionally the windows' initial states are estimated too
(``estimate_initial_states``), which removes the bias of noisy initial
states. The parameters θ may include actuator and sensor effects
(:func:`rbx.identification.with_effects`): gain, offsets (also one per
recording), delay, lag, Stribeck and asymmetric Coulomb friction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core import (
    MAD_TO_SIGMA,
    ROBUST_EFFICIENCY_SCALE,
    ROBUST_LOSSES,
    least_squares,
    robust_residual,
    value_and_jacfwd,
)
from ..core.internal import System
from ..sim import INTEGRATORS
from ._data import DataError
from ._optimize import jitted_solver
from ._parameterization import Parameterization
from ._shooting import shooting_predictions
from ._uncertainty import Estimate, gauss_newton_uncertainty
from ._windows import Windows, complete_windows

Z_FLOOR = -30.0
"""Lower bound of a positive parameter's unconstrained z (θ ≥ s·softplus(−30) ≈ 1e-13 s)."""


def output_error_solver(
    system: System,
    param: Parameterization,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    velocity_weight: float = 0.0,
    estimate_initial_states: bool = False,
    method: str = "lbfgs",
    steps: int = 100,
    learning_rate: float = 0.0,
    loss: str = "squared",
    loss_scale: float | None = None,
):
    """A pure, jit/vmap-able ``solve(windows, theta0) -> Estimate`` for the output error.

    Residuals: q_meas − q_sim at every real sample after each window's start
    (and, with ``estimate_initial_states``, at the start too, unless that sample
    is the end of another active window of the same recording, as with
    contiguous windows: every measurement counts once), plus
    w (q̇_meas − q̇_sim) when ``velocity_weight`` w > 0 [rad, rad/s].
    ``windows`` must be complete (:func:`rbx.identification.complete_windows`).

    Args:
        substeps: integrator steps per sample interval.
        integrator: one of :data:`rbx.sim.INTEGRATORS`.
        velocity_weight: w [s] (0: positions only).
        estimate_initial_states: also estimate each window's (q0, q̇0),
            initialised at the measured values (nuisance parameters,
            marginalised in the covariance).
        method, steps, learning_rate: see
            :func:`rbx.identification.equation_error_solver`.
        loss: ``"squared"``, ``"huber"`` or ``"cauchy"``: minimise Σ ρ(r)
            (:func:`rbx.core.robust_residual`); the intervals are then the
            Gauss–Newton ones of that objective (an approximation).
        loss_scale: δ [rad] (``None``: c · 1.4826 · median |r| of the least-squares
            fit, which then starts the robust one: the robust standard deviation of
            its residuals times c = 1.345 (Huber) or 2.385 (Cauchy), the
            95 %-efficiency constants).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; allowed: {sorted(INTEGRATORS)}")
    if loss not in ROBUST_LOSSES:
        raise ValueError(f"unknown loss {loss!r}; allowed: {ROBUST_LOSSES}")
    if loss_scale is not None and not loss_scale > 0:
        raise ValueError(f"loss_scale must be > 0 [rad], got {loss_scale}")

    def solve(windows: Windows, theta0):
        W, K1, n = windows.q.shape
        p = theta0.shape[0]
        first = 0 if estimate_initial_states else 1
        vscale = jnp.maximum(jnp.std(windows.qd), 1e-12)
        qscale = jnp.maximum(jnp.std(windows.q[:, 1:] - windows.q[:, :1]), 1e-12)
        keep = (windows.weight > 0)[:, None] & (windows.mask[:, first:] > 0)
        if estimate_initial_states:
            keep = keep.at[:, 0].set(keep[:, 0] & ~_shared_start(windows))
        sw = jnp.sqrt(jnp.where(keep, windows.weight[:, None], 0.0))[..., None]

        def masked(e):  # zero-weight rows are exactly 0, even where a prediction diverged
            return jnp.where(keep[..., None], sw * e, 0.0).reshape(-1)

        def res(theta, dx):
            x0 = None
            if estimate_initial_states:
                dq, dqd = dx[: W * n].reshape(W, n), dx[W * n :].reshape(W, n)
                x0 = (windows.q[:, 0] + qscale * dq, windows.qd[:, 0] + vscale * dqd)
            q, qd = shooting_predictions(
                system, param.to_params(theta), windows, x0=x0, substeps=substeps, method=integrator
            )
            r = masked(windows.q[:, first:] - q[:, first:])
            if velocity_weight > 0:
                rv = masked(velocity_weight * (windows.qd[:, first:] - qd[:, first:]))
                r = jnp.concatenate([r, rv])
            return r

        n_extra = 2 * W * n if estimate_initial_states else 0
        z0 = jnp.concatenate([param.to_unconstrained(theta0), jnp.zeros(n_extra, theta0.dtype)])
        # a positive θ stays above s·softplus(−30) ≈ 1e-13 s: at its bound dθ/dz stays
        # representable, so the solver's ∂r/∂z gives ∂r/∂θ (no second trace of the model)
        lower = jnp.concatenate(
            [
                jnp.where(jnp.asarray(param.positive), Z_FLOOR, -jnp.inf).astype(theta0.dtype),
                jnp.full(n_extra, -jnp.inf, theta0.dtype),
            ]
        )
        kw = dict(method=method, steps=steps, learning_rate=learning_rate)
        if method == "gauss_newton":
            kw["lower"] = lower
        delta = 1.0
        if loss != "squared":
            if loss_scale is None:  # σ of the least-squares fit's residuals, then the loss
                z_ls, _, r_ls, _ = least_squares(
                    lambda z: res(param.from_unconstrained(z[:p]), z[p:]),
                    z0,
                    return_jacobian=True,
                    **kw,
                )
                rows = jnp.broadcast_to(keep[..., None], (W, K1 - first, n)).reshape(-1)
                rows = jnp.tile(rows, 2 if velocity_weight > 0 else 1)
                sigma = MAD_TO_SIGMA * jnp.nanmedian(jnp.where(rows, jnp.abs(r_ls), jnp.nan))
                delta = ROBUST_EFFICIENCY_SCALE[loss] * jnp.maximum(sigma, 1e-12)
                z0 = z_ls
            else:
                delta = loss_scale

        def rho(r):
            return robust_residual(r, loss, delta)

        def res_z(z):
            return rho(res(param.from_unconstrained(z[:p]), z[p:]))

        if method == "gauss_newton":
            z, _, r, J_z = least_squares(res_z, z0, return_jacobian=True, **kw)
            theta = param.from_unconstrained(z[:p])
            # ∂r/∂θ = ∂r/∂z / (dθ/dz): θ is elementwise in z (softplus or scale), and
            # the bound keeps dθ/dz > 0
            zp = z[:p]
            dtheta = jax.jvp(param.from_unconstrained, (zp,), (jnp.ones_like(zp),))[1]
            J = J_z.at[:, :p].divide(dtheta[None, :])
        else:  # unbounded z: ∂r/∂θ directly
            z, _ = least_squares(res_z, z0, **kw)
            theta = param.from_unconstrained(z[:p])
            full = jnp.concatenate([theta, z[p:]])
            r, J = value_and_jacfwd(lambda v: rho(res(v[:p], v[p:])), full)
        n_res = jnp.sum(keep) * n * (2 if velocity_weight > 0 else 1)
        active = jnp.sum(windows.weight > 0) * 2 * n if estimate_initial_states else 0
        return gauss_newton_uncertainty(r, J, theta, n_residuals=n_res, n_extra=active)

    return solve


def _shared_start(windows: Windows):
    """Windows whose first sample is the last sample of another active window of the same
    recording (contiguous windows share it), shape ``(W,)`` bool.

    That sample is one measurement: its residual is counted once, at the end of the
    earlier window, not again at the start of this one (counted twice, its noise
    would enter as two independent errors and the intervals would be too narrow).
    Padding repeats a window's last sample, so ``t[:, -1]`` is its last real time.
    """
    W = windows.q.shape[0]
    same = (
        (windows.recording[:, None] == windows.recording[None, :])
        & (windows.t[:, :1] == windows.t[None, :, -1])
        & (windows.weight[None, :] > 0)
        & ~jnp.eye(W, dtype=bool)
    )
    return jnp.any(same, axis=1)


def fit_output_error(
    system: System,
    param: Parameterization,
    windows: Windows,
    *,
    theta0=None,
    substeps: int = 1,
    integrator: str = "rk4",
    velocity_weight: float = 0.0,
    estimate_initial_states: bool = False,
    method: str = "lbfgs",
    steps: int = 100,
    learning_rate: float = 0.0,
    loss: str = "squared",
    loss_scale: float | None = None,
) -> Estimate:
    """Multiple-shooting output-error fit (see :func:`output_error_solver`).

    Args:
        windows: from :func:`rbx.identification.make_windows`, several
            recordings joined with :func:`rbx.identification.concat_windows`.
        theta0: start (default ``param.initial``), e.g. the equation-error fit.
        loss, loss_scale: see :func:`output_error_solver`.

    Raises:
        DataError: the windows do not match the system, or too few samples.
    """
    w = complete_windows(windows)
    windows = Windows(*(jnp.asarray(x) for x in w))
    W, K1, n = windows.q.shape
    if n != system.n_q:
        raise DataError(f"windows have {n} coordinates, {system.name} has {system.n_q}")
    n_samples = int(jnp.sum((windows.weight > 0)[:, None] * windows.mask[:, 1:]))
    if n_samples * n <= param.size:
        raise DataError(
            f"{W} window(s) with {n_samples} active samples are too few for {param.size} parameters"
        )
    th0 = param.theta0(windows.q.dtype) if theta0 is None else jnp.asarray(theta0, windows.q.dtype)
    solve = jitted_solver(
        output_error_solver,
        system,
        param,
        substeps=substeps,
        integrator=integrator,
        velocity_weight=velocity_weight,
        estimate_initial_states=estimate_initial_states,
        method=method,
        steps=steps,
        learning_rate=learning_rate,
        loss=loss,
        loss_scale=loss_scale,
    )
    return solve(windows, th0)
