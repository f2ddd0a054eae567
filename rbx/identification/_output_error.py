"""Output-error identification with multiple shooting.

The recordings are cut into windows (:func:`rbx.identification.make_windows`,
joined across recordings by :func:`rbx.identification.concat_windows`); in
each the model is simulated from the measured state under the measured
torque (:func:`rbx.identification.shooting_predictions`) and

    r = √ω_w m_wk (q_meas(t_k) − q_sim(t_k; θ))   (optionally also w (q̇_meas − q̇_sim))

is minimised by gradients through the integrator (ω the window weights, m
the sample mask of padded windows). Restarting each window at a measured
state keeps an unstable stretch (near the upright) from blowing up the fit.
Optionally the windows' initial states are estimated too
(``estimate_initial_states``), which removes the bias of noisy initial
states. The parameters θ may include actuator and sensor effects
(:func:`rbx.identification.with_effects`): gain, offsets (also one per
recording), delay, lag, Stribeck and asymmetric Coulomb friction.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core import least_squares, value_and_jacfwd
from ..core.internal import System
from ..sim import INTEGRATORS
from ._data import DataError
from ._optimize import jitted_solver
from ._parameterization import Parameterization
from ._shooting import shooting_predictions
from ._uncertainty import Estimate, gauss_newton_uncertainty
from ._windows import Windows, complete_windows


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
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; allowed: {sorted(INTEGRATORS)}")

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

        def res_z(z):
            return res(param.from_unconstrained(z[:p]), z[p:])

        z0 = jnp.concatenate([param.to_unconstrained(theta0), jnp.zeros(n_extra, theta0.dtype)])
        z, _ = least_squares(res_z, z0, method=method, steps=steps, learning_rate=learning_rate)
        theta = param.from_unconstrained(z[:p])
        full = jnp.concatenate([theta, z[p:]])
        f = lambda v: res(v[:p], v[p:])
        n_res = jnp.sum(keep) * n * (2 if velocity_weight > 0 else 1)
        active = jnp.sum(windows.weight > 0) * 2 * n if estimate_initial_states else 0
        r, J = value_and_jacfwd(f, full)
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
) -> Estimate:
    """Multiple-shooting output-error fit (see :func:`output_error_solver`).

    Args:
        windows: from :func:`rbx.identification.make_windows`, several
            recordings joined with :func:`rbx.identification.concat_windows`.
        theta0: start (default ``param.initial``), e.g. the equation-error fit.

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
    )
    return solve(windows, th0)
