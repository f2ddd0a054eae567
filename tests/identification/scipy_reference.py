"""Independent reference data for identification tests: hand-written equations of motion
integrated by scipy's solve_ivp at rtol = atol = 1e-12 (no rbx code involved)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81
VS = 0.05
PENDULUM = dict(J=0.14, ml=0.25, b=0.05, Fc=0.15, tau0=-0.05)
ARM = dict(l1=0.5, m2=1.0, mx1=0.4, mx2=0.25, zz1=0.15, zz2=0.08, b=(0.1, 0.05), Fc=(0.2, 0.1))


def pendulum_friction(qd, p):
    """b q̇ + F_c tanh(q̇/v_s) + τ0, plus optional Stribeck F_s e^{−(q̇/v_st)²} tanh(q̇/v_s)
    and asymmetry ΔF_c tanh²(q̇/v_s)."""
    s = np.tanh(qd / VS)
    f = p["b"] * qd + p["Fc"] * s + p.get("tau0", 0.0)
    f += p.get("Fs", 0.0) * np.exp(-((qd / p.get("v_st", 1.0)) ** 2)) * s
    return f + p.get("dFc", 0.0) * s**2


def pendulum_accel(q, qd, u, p):
    """J q̈ = u − ml g sin q − friction."""
    return (u - p["ml"] * G * np.sin(q) - pendulum_friction(qd, p)) / p["J"]


def sum_of_sines(t, *, amplitude=1.2, seed=0):
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * np.pi, 3)
    return amplitude * (
        np.sin(2 * np.pi * 0.5 * t + ph[0])
        + 0.5 * np.sin(2 * np.pi * 1.3 * t + ph[1])
        + 0.3 * np.sin(2 * np.pi * 2.9 * t + ph[2])
    )


def sample_times(T, dt, *, jitter=0.1, seed=0):
    rng = np.random.default_rng(seed + 100)
    return np.cumsum(np.r_[0.0, dt * (1 + jitter * rng.uniform(-1, 1, T - 1))])


def push_torque(tt, pushes):
    """Σ A sin(π (t − t₀)/D) over the pushes (t₀, D, A) with t₀ ≤ t ≤ t₀ + D [N·m]."""
    return sum(a * np.sin(np.pi * (tt - t0) / d) for t0, d, a in pushes if t0 <= tt <= t0 + d)


def pendulum_recording(
    p=PENDULUM,
    *,
    T=400,
    dt=0.01,
    seed=0,
    q0=0.0,
    gain=1.0,
    delay=0.0,
    lag=0.0,
    amplitude=1.2,
    pushes=(),
    rtol=1e-12,
):
    """(t, q, q̇, τ_meas) of the pendulum under a measured torque τ_meas.

    Without a delay the applied torque holds τ_meas between samples (zero-order
    hold); with a delay d it is the linear interpolation of the samples at t − d
    (the first sample before the start). A lag T adds T u̇_f = g τ − u_f.
    ``pushes``: (t₀, D, A) half-sine external torques that τ_meas does not contain.
    """
    t = sample_times(T, dt, seed=seed)
    tau = sum_of_sines(t, amplitude=amplitude, seed=seed)
    edges = [e for t0, d, _ in pushes for e in (t0, t0 + d)]

    def u_of(tt, k):
        if delay == 0.0:
            return gain * tau[k] + push_torque(tt, pushes)
        return gain * np.interp(tt - delay, t, tau) + push_torque(tt, pushes)

    def rhs(tt, y, k):
        if lag > 0:
            q, qd, uf = y
            return [qd, pendulum_accel(q, qd, uf, p), (u_of(tt, k) - uf) / lag]
        return [y[1], pendulum_accel(y[0], y[1], u_of(tt, k), p)]

    y = [q0, 0.0] + ([gain * tau[0]] if lag > 0 else [])
    out = np.zeros((T, len(y)))
    out[0] = y
    for k in range(T - 1):
        # integrate piecewise between the kinks of the delayed, interpolated torque
        # and at the pushes' start and end
        kinks = [s + delay for s in t if delay and t[k] < s + delay < t[k + 1]]
        kinks += [e for e in edges if t[k] < e < t[k + 1]]
        cuts = [t[k], *sorted(kinks), t[k + 1]]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            y = solve_ivp(rhs, (a, b), y, args=(k,), rtol=rtol, atol=rtol, method="DOP853").y[:, -1]
        out[k + 1] = y
    return t, out[:, 0], out[:, 1], tau


def pendulum_regressor(q, qd, qdd):
    """Hand-written Y with τ = Y (J, ml, b, Fc, τ0)."""
    return np.stack([qdd, G * np.sin(q), qd, np.tanh(qd / VS), np.ones_like(q)], axis=-1)


def arm_dynamics(q, qd, p=ARM):
    """(M, c + G + friction) of the planar 2R arm (q1 from horizontal, link frames along x)."""
    l1, m2, mx1, mx2, zz1, zz2 = (p[k] for k in ("l1", "m2", "mx1", "mx2", "zz1", "zz2"))
    c1, c2, c12, s2 = np.cos(q[0]), np.cos(q[1]), np.cos(q[0] + q[1]), np.sin(q[1])
    M = np.array(
        [
            [zz1 + zz2 + m2 * l1**2 + 2 * mx2 * l1 * c2, zz2 + mx2 * l1 * c2],
            [zz2 + mx2 * l1 * c2, zz2],
        ]
    )
    h = mx2 * l1 * s2
    cor = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
    grav = G * np.array([(mx1 + m2 * l1) * c1 + mx2 * c12, mx2 * c12])
    fr = np.asarray(p["b"]) * qd + np.asarray(p["Fc"]) * np.tanh(qd / VS)
    return M, cor + grav + fr


def arm_recording(p=ARM, *, T=300, dt=0.01, seed=3):
    t = sample_times(T, dt, seed=seed)
    tau = np.stack(
        [
            4 * np.sin(2 * np.pi * 0.7 * t) + 2 * np.sin(2 * np.pi * 1.9 * t),
            1.5 * np.sin(2 * np.pi * 1.1 * t + 1),
        ],
        1,
    )

    def rhs(_t, y, u):
        M, h = arm_dynamics(y[:2], y[2:], p)
        return np.r_[y[2:], np.linalg.solve(M, u - h)]

    x = np.zeros((T, 4))
    x[0] = [-np.pi / 2, 0.0, 0.0, 0.0]
    for k in range(T - 1):
        x[k + 1] = solve_ivp(
            rhs, (t[k], t[k + 1]), x[k], args=(tau[k],), rtol=1e-12, atol=1e-12, method="DOP853"
        ).y[:, -1]
    return t, x[:, :2], x[:, 2:], tau


def arm_base_parameters(p=ARM):
    l1, m2 = p["l1"], p["m2"]
    return np.array(
        [p["zz1"] + m2 * l1**2, p["zz2"], p["mx1"] + m2 * l1, p["mx2"], *p["b"], *p["Fc"]]
    )
