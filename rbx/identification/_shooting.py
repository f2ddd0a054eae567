"""Simulation of shooting windows and their prediction errors.

In each window the model is simulated from the measured (or estimated)
state (q, q̇)(t_s) under the measured torque: held constant between samples
(zero-order hold; the sample intervals t_{k+1} − t_k may differ), or, for a
model with a transport delay, interpolated linearly and shifted,
τ_m(t − d) (see :mod:`rbx.identification._effects`). Each sample interval is
integrated by ``substeps`` steps of the chosen integrator. Within a step
the (delayed) input is linear between the step's ends, and a first-order
torque lag follows its exact solution for that input (an exponential
integrator: stable for any lag time constant and step).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..core import PyTree
from ..core.internal import State, System, forward_dynamics
from ..sim import INTEGRATORS
from ._data import DataError
from ._effects import Effects, friction_torque, input_torque, split_params
from ._windows import Windows, complete_windows


def _interp(x, xp, fp):
    """Piecewise-linear f(x) through (xp, fp), xp non-decreasing (repeats allowed), clamped."""
    L = xp.shape[0]
    i = jnp.clip(jnp.searchsorted(xp, x, side="right") - 1, 0, max(L - 2, 0))
    j = jnp.minimum(i + 1, L - 1)
    dx = xp[j] - xp[i]
    ok = dx > 0
    frac = jnp.clip(jnp.where(ok, (x - xp[i]) / jnp.where(ok, dx, 1.0), 0.0), 0.0, 1.0)
    return fp[i] + frac * (fp[j] - fp[i])


def _measured_torque(e: Effects, ts, us):
    """τ_m(t) as a function of time: linear interpolation, shifted by the delay, per joint."""
    d = jnp.zeros(us.shape[1], us.dtype) if e.delay is None else e.delay

    def tau_at(t):
        return jax.vmap(lambda dj, uj: _interp(t - dj, ts, uj), in_axes=(0, 1))(d, us)

    return tau_at


def _lagged(e: Effects, a, b, uf0, s):
    """Exact first-order lag of a linear input a + b s over a step: u_f at offset s.

        T u̇_f = a + b s − u_f   ⇒   u_f(s) = a + b (s − T) + (u_f0 − a + b T) e^{−s/T}

    (stable for any T > 0 and step, unlike an explicit integration of the stiff lag).
    """
    T = e.lag
    return a + b * (s - T) + (uf0 - a + b * T) * jnp.exp(-s / T)


def _lag_through_history(e: Effects, u_in, ts, us, interpolate):
    """The lag's state at the window start: its exact response to the history's torque."""
    hs = jnp.diff(ts)

    def one(uf, inp):
        t0, h, u = inp
        a = u_in(t0, u)
        b = (u_in(t0 + h, u) - a) / jnp.where(h > 0, h, 1.0) if interpolate else 0.0 * a
        return _lagged(e, a, b, uf, h), None

    uf, _ = jax.lax.scan(one, u_in(ts[0], us[0]), (ts[:-1], hs, us[:-1]))
    return uf


def simulate_window(
    system: System,
    params,
    q0,
    qd0,
    t,
    tau,
    *,
    history_t=None,
    history_tau=None,
    recording=0,
    substeps: int = 1,
    method: str = "rk4",
):
    """Simulate one window from (q0, q̇0) at t[0] under the measured torque.

    Args:
        params: the system's params, or :class:`~rbx.identification.ModelParams`
            with actuator/sensor effects.
        q0, qd0: initial state, shape ``(n,)``.
        t: sample times, shape ``(K + 1,)`` [s] (repeated times: zero-length
            padding intervals).
        tau: torques, shape ``(K + 1, n)``.
        history_t, history_tau: torque samples before t[0], ``(H,)`` and ``(H, n)``.
        recording: index of the window's recording (per-recording offsets).
        substeps: integrator steps per sample interval.
        method: one of :data:`rbx.sim.INTEGRATORS`.

    Returns:
        ``(q, qd)`` at the sample times, each ``(K + 1, n)`` (initial state first).
    """
    sp, e = split_params(params)
    t = jnp.asarray(t)
    tau = jnp.asarray(tau)
    interpolate = e.delay is not None
    if interpolate or e.lag is not None:
        ts, us = t, tau
        if history_t is not None and np.shape(history_t)[0] > 0:
            ts = jnp.concatenate([jnp.asarray(history_t, t.dtype), t])
            us = jnp.concatenate([jnp.asarray(history_tau, tau.dtype), tau])
        tau_at = _measured_torque(e, ts, us)
    dts = jnp.diff(t) / substeps

    step = INTEGRATORS[method]

    def u_in(tt, u_zoh):
        return input_torque(e, tau_at(tt) if interpolate else u_zoh, recording)

    def interval(carry, inp):
        h, ta, u = inp

        def sub(c, _):
            state, uf0, tt = c
            a = u_in(tt, u)
            b = (u_in(tt + h, u) - a) / jnp.where(h > 0, h, 1.0) if interpolate else 0.0 * a

            def accel(q, qd, t_stage):
                uf = (
                    a + b * (t_stage - tt) if e.lag is None else _lagged(e, a, b, uf0, t_stage - tt)
                )
                return forward_dynamics(system, sp, q, qd, uf - friction_torque(e, qd))

            uf1 = uf0 if e.lag is None else _lagged(e, a, b, uf0, h)
            return (step(accel, state, tt, h), uf1, tt + h), None

        state, uf, _ = carry  # restart the clock at the sample time (no accumulated drift)
        carry, _ = jax.lax.scan(sub, (state, uf, ta), None, length=substeps)
        return carry, carry[0]

    uf_start = u_in(t[0], tau[0])
    if e.lag is not None and history_t is not None and np.shape(history_t)[0] > 0:
        H1 = np.shape(history_t)[0] + 1  # the history's samples and the window's first
        uf_start = _lag_through_history(e, u_in, ts[:H1], us[:H1], interpolate)
    _, (q, qd) = jax.lax.scan(interval, (State(q0, qd0), uf_start, t[0]), (dts, t[:-1], tau[:-1]))
    return jnp.concatenate([q0[None], q], 0), jnp.concatenate([qd0[None], qd], 0)


def simulate_zoh(
    system: System, params: PyTree, q0, qd0, t, tau, *, substeps: int = 1, method: str = "rk4"
):
    """Simulate from (q0, q̇0) at t[0] under τ held constant on each [t_k, t_{k+1}).

    Each interval (possibly of different length) is integrated by
    ``substeps`` steps of the chosen integrator.

    Args:
        q0, qd0: initial state, shape ``(n,)``.
        t: sample times, shape ``(K + 1,)`` [s].
        tau: torques, shape ``(K + 1, n)`` (the last row is unused).

    Returns:
        ``(q, qd)`` at the sample times, each ``(K + 1, n)`` (initial state first).
    """
    sp, _ = split_params(params)
    return simulate_window(system, sp, q0, qd0, t, tau, substeps=substeps, method=method)


@functools.partial(jax.jit, static_argnames=("system", "substeps", "method"))
def _predictions(system, params, windows: Windows, x0, substeps, method):
    q0, qd0 = (windows.q[:, 0], windows.qd[:, 0]) if x0 is None else x0

    def one(q0_, qd0_, t, tau, ht, hu, rec):
        return simulate_window(
            system,
            params,
            q0_,
            qd0_,
            t,
            tau,
            history_t=ht,
            history_tau=hu,
            recording=rec,
            substeps=substeps,
            method=method,
        )

    w = windows
    return jax.vmap(one)(q0, qd0, w.t, w.tau, w.history_t, w.history_tau, w.recording)


def shooting_predictions(
    system: System, params, windows: Windows, *, x0=None, substeps: int = 1, method="rk4"
):
    """Simulate every window from its measured (or given) initial state.

    Args:
        params: system params or :class:`~rbx.identification.ModelParams`.
        x0: optional initial states ``(q0, qd0)``, each ``(W, n)``.

    Returns:
        ``(q, qd)`` predictions, each of shape ``(W, K + 1, n)``.
    """
    if method not in INTEGRATORS:
        raise ValueError(f"unknown integrator {method!r}; allowed: {sorted(INTEGRATORS)}")
    return _predictions(system, params, complete_windows(windows), x0, substeps, method)


def window_rmse(system, params, windows: Windows, *, substeps: int = 1, method="rk4"):
    """Position RMSE of each window's prediction from its measured state, shape ``(W,)`` [rad].

        e_w = √( Σ_{k≥1} m_wk |q_meas − q_sim|² / (n Σ_{k≥1} m_wk) )   (m the sample mask)

    A window whose prediction diverges gives ``inf`` or ``nan``.
    """
    w = complete_windows(windows)
    q, _ = shooting_predictions(system, params, w, substeps=substeps, method=method)
    m = jnp.asarray(w.mask)[:, 1:]
    se = jnp.sum((q[:, 1:] - w.q[:, 1:]) ** 2, axis=2)
    return jnp.sqrt(jnp.sum(m * se, 1) / (q.shape[2] * jnp.maximum(jnp.sum(m, 1), 1)))


def shooting_rmse(system, params, windows: Windows, *, substeps: int = 1, method="rk4"):
    """Position RMSE over all windows' predicted samples [rad].

        RMSE = √( Σ_w ω_w Σ_{k≥1} m_wk |q_meas − q_sim|² / (n Σ_w ω_w Σ_{k≥1} m_wk) )

    (ω the window weights, m the sample mask; windows of equal length count equally).
    """
    w = complete_windows(windows)
    e2 = window_rmse(system, params, w, substeps=substeps, method=method) ** 2
    cnt = jnp.sum(jnp.asarray(w.mask)[:, 1:], 1)
    om = jnp.asarray(w.weight, e2.dtype) * cnt
    return jnp.sqrt(jnp.sum(jnp.where(om > 0, om * e2, 0.0)) / jnp.sum(om))


def trim_windows(
    system: System, params, windows: Windows, *, factor: float, substeps=1, method="rk4"
):
    """Zero the weight of windows whose prediction RMSE exceeds ``factor`` × the median.

    A robust (trimmed) multiple-shooting step: a window whose prediction
    diverges (e.g. a fall from the upright decided by an unmeasured
    disturbance) says little about θ but dominates a least-squares fit. A
    window whose prediction is not finite (overflow, NaN) is always dropped;
    the median is taken over the finite ones.

    Returns:
        ``(windows, dropped)`` with the new weights and a boolean ``(W,)`` mask
        of the windows dropped now.

    Raises:
        DataError: no active window has a finite prediction.
    """
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor}")
    windows = complete_windows(windows)
    e = np.asarray(window_rmse(system, params, windows, substeps=substeps, method=method))
    w = np.asarray(windows.weight)
    active = w > 0
    finite = np.isfinite(e)
    if not np.any(active & finite):
        raise DataError(
            f"trim_windows: no active window has a finite prediction ({int(active.sum())} active)"
        )
    med = np.median(e[active & finite])
    dropped = active & (~finite | (e > factor * med))
    new_w = np.where(dropped, 0.0, w).astype(np.asarray(windows.q).dtype)
    return windows._replace(weight=jnp.asarray(new_w)), dropped
