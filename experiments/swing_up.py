"""Torque-limited pendulum swing-up (energy shaping + LQR) and its success map.

A swing-up succeeds when the state stays in the upright box
|wrap(θ − π)| < tol_angle, |θ̇| < tol_velocity at every sample of the final
``dwell`` seconds of the horizon (merely passing through the box at the end
does not count).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import ConfigError, option, step_count
from rbx.systems import pendulum

from ._control_common import MotorConfig, require_kind, swing_up_rollout
from ._plotting import plt
from ._systems import SystemConfig


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="the pendulum (kind = pendulum)")
    motor: MotorConfig = option(MotorConfig(), doc="actuator: envelope and reflected inertia")
    torque_limit: float = option(1.0, gt=0, doc="nominal controller torque limit u_max [N·m]")
    gain: float = option(1.0, gt=0, doc="energy-shaping gain k [N·m/(J·rad/s)]")
    lqr_q: tuple[float, float] = option((10.0, 1.0), gt=0, doc="LQR state weights (θ, θ̇)")
    lqr_r: float = option(1.0, gt=0, doc="LQR input weight")
    dt: float = option(0.005, gt=0, doc="RK4 step [s]")
    duration: float = option(10.0, gt=0, doc="simulated time [s]")
    tol_angle: float = option(0.05, gt=0, doc="upright box: |θ − π| below this [rad] ...")
    tol_velocity: float = option(0.2, gt=0, doc="... and |θ̇| below this [rad/s]")
    dwell: float = option(1.0, ge=0, doc="success: in the box for the final dwell seconds [s]")
    torque_limits: tuple[float, float] = option((0.2, 2.6), gt=0, doc="sweep range of u_max")
    n_torque: int = option(13, ge=1, doc="u_max values in the sweep")
    dampings: tuple[float, float] = option((0.0, 0.3), ge=0, doc="sweep range of damping b")
    n_damping: int = option(11, ge=1, doc="damping values in the sweep")

    def __post_init__(self):
        step_count(self.duration, self.dt)
        require_kind(self.system, "pendulum", "swing_up")
        if self.torque_limits[1] < self.torque_limits[0]:
            raise ConfigError(f"torque_limits = {list(self.torque_limits)}: need lo <= hi")
        if self.dampings[1] < self.dampings[0]:
            raise ConfigError(f"dampings = {list(self.dampings)}: need lo <= hi")
        if self.dwell >= self.duration:
            raise ConfigError(
                f"dwell = {self.dwell}: must be shorter than duration = {self.duration}"
            )

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt)


SYSTEM = rbx.actuation.with_rotor_inertia(pendulum.system)


class SwingUpResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        mgl [N·m], J [kg·m²], reflected_inertia [kg·m²], dwell [s], duration [s].
        nominal: the nominal swing-up (dict of arrays, see ``swing_up_rollout``).
        torque_limits (nu,), dampings (nb,): the sweep axes.
        t: sample times (S,); q, qd, inside: (nu, nb, S) grid trajectories and
            whether each sample is in the upright box.
        t_up, success, tau_peak, qd_peak: (nu, nb) per grid rollout.
    """

    mgl: float
    J: float
    reflected_inertia: float
    dwell: float
    duration: float
    torque_limit: float
    damping: float
    motor_name: str
    nominal: dict
    torque_limits: np.ndarray
    dampings: np.ndarray
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    inside: np.ndarray
    t_up: np.ndarray
    success: np.ndarray
    tau_peak: np.ndarray
    qd_peak: np.ndarray


def _rollout(cfg: Config, base, motor, u, b):
    return swing_up_rollout(
        SYSTEM,
        rbx.actuation.WithRotor(base.replace(damping=b), motor),
        motor,
        torque_limit=u,
        gain=cfg.gain,
        Q=jnp.asarray(cfg.lqr_q),
        R=jnp.asarray([cfg.lqr_r]),
        dt=cfg.dt,
        steps=cfg.steps,
        tol_angle=cfg.tol_angle,
        tol_velocity=cfg.tol_velocity,
        dwell=cfg.dwell,
    )


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> SwingUpResult:
    """The nominal swing-up and the success map over torque limit × damping."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log, progress = ctx.dtype, ctx.log, ctx.progress
    base, motor = cfg.system.build_params(), cfg.motor.build()
    mgl = base.mass * base.gravity * base.length
    J = float(pendulum.inertia(base))
    I_refl = float(rbx.actuation.reflected_inertia(motor))
    if log:
        log(f"m g l = {mgl:.3f} N·m, J = {J:.4f} kg·m², reflected rotor inertia {I_refl:.2e}")
    one = jax.jit(lambda u, b: _rollout(cfg, base, motor, u, b))
    nominal = one(jnp.asarray(cfg.torque_limit, dtype), jnp.asarray(base.damping, dtype))
    nom = {k: np.asarray(v) for k, v in nominal.items()}
    us = np.linspace(*cfg.torque_limits, cfg.n_torque)
    bs = np.linspace(*cfg.dampings, cfg.n_damping)
    U, B = np.meshgrid(us, bs, indexing="ij")
    bar = progress(U.size, desc="swing-up sweep", unit="rollouts") if progress else None
    grid = jax.jit(jax.vmap(lambda u, b: _rollout(cfg, base, motor, u, b)))(
        jnp.asarray(U.ravel(), dtype), jnp.asarray(B.ravel(), dtype)
    )
    if bar:
        bar.update(U.size)
        bar.close()

    def shaped(x):
        x = np.asarray(x)
        return x.reshape(*U.shape, *x.shape[1:])

    return SwingUpResult(
        mgl=mgl,
        J=J,
        reflected_inertia=I_refl,
        dwell=cfg.dwell,
        duration=cfg.duration,
        torque_limit=cfg.torque_limit,
        damping=float(base.damping),
        motor_name=cfg.motor.name,
        nominal=nom,
        torque_limits=us,
        dampings=bs,
        t=nom["t"],
        q=shaped(grid["q"]),
        qd=shaped(grid["qd"]),
        inside=shaped(grid["inside"]),
        t_up=shaped(grid["t_up"]),
        success=shaped(grid["success"]),
        tau_peak=shaped(jnp.max(jnp.abs(grid["tau"]), axis=-1)),
        qd_peak=shaped(jnp.max(jnp.abs(grid["qd"]), axis=-1)),
    )


def summarize(r: SwingUpResult) -> dict:
    """Nominal outcome, success fraction and the least successful torque limit per damping."""
    nom = r.nominal
    min_u = {}
    for j, b in enumerate(r.dampings):
        ok = np.nonzero(r.success[:, j])[0]
        min_u[f"b={b:.3g}"] = float(r.torque_limits[ok[0]]) if ok.size else None
    ok_t = r.t_up[r.success]
    return {
        "mgl": r.mgl,
        "inertia": r.J,
        "reflected_inertia": r.reflected_inertia,
        "dwell_s": r.dwell,
        "nominal_success": bool(nom["success"]),
        "nominal_swing_up_time_s": float(nom["t_up"]) if bool(nom["success"]) else None,
        "nominal_peak_torque": float(np.max(np.abs(nom["tau"]))),
        "nominal_peak_speed": float(np.max(np.abs(nom["qd"]))),
        "success_fraction": float(r.success.mean()),
        "min_successful_torque_limit": min_u,
        "median_swing_up_time_s": float(np.median(ok_t)) if ok_t.size else None,
    }


# ------------------------------------------------------------------ figures


def _trajectory_figure(r: SwingUpResult):
    nom, t = r.nominal, r.nominal["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for a in ax:
        a.fill_between(
            t,
            0,
            1,
            where=nom["lqr"],
            color="tab:green",
            alpha=0.12,
            transform=a.get_xaxis_transform(),
            label="LQR active",
        )
    ax[0].plot(t, nom["q"], color="tab:blue")
    for top in (math.pi, -math.pi):
        ax[0].axhline(top, color="k", ls=":", lw=1)
    ax[0].set_ylabel("θ [rad]")
    ax[1].plot(t, nom["qd"], color="tab:orange")
    ax[1].set_ylabel("θ̇ [rad/s]")
    ax[2].plot(t, nom["tau"], color="tab:red", label="applied τ")
    ax[2].axhline(r.torque_limit, color="k", ls="--", lw=1, label="u_max")
    ax[2].axhline(-r.torque_limit, color="k", ls="--", lw=1)
    ax[2].axhline(r.mgl, color="tab:purple", ls=":", lw=1, label="m g l")
    ax[2].set_ylabel("τ [N·m]")
    ax[2].legend(loc="upper right", fontsize=8, ncol=3)
    ax[3].plot(t, nom["energy"], color="tab:brown", label="E (incl. rotor)")
    ax[3].axhline(2 * r.mgl, color="k", ls="--", lw=1, label="E* = 2 m g l")
    ax[3].set_ylabel("E [J]")
    ax[3].set_xlabel("t [s]")
    ax[3].legend(loc="lower right", fontsize=8)
    outcome = f"upright from t = {float(nom['t_up']):.2f} s" if bool(nom["success"]) else "failed"
    ax[0].set_title(
        f"Swing-up: u_max = {r.torque_limit:g} N·m ({r.torque_limit / r.mgl:.2f} m g l), "
        f"b = {r.damping:g} N·m·s/rad, {r.motor_name}; {outcome} (dwell {r.dwell:g} s)"
    )
    return fig


def _phase_figure(r: SwingUpResult):
    nom = r.nominal
    fig, ax = plt.subplots(figsize=(7, 5))
    th = np.linspace(-1.25 * np.pi, 1.25 * np.pi, 600)
    sep = np.sqrt(np.maximum(0, 2 * r.mgl * (1 + np.cos(th)) / (r.J + r.reflected_inertia)))
    ax.plot(th, sep, "k--", lw=1, label="homoclinic orbit (E = E*)")
    ax.plot(th, -sep, "k--", lw=1)
    ax.plot(nom["q"], nom["qd"], color="tab:blue", lw=1, label="swing-up")
    w, V = np.linalg.eigh(nom["P"])
    ang = np.linspace(0, 2 * np.pi, 200)
    level = float(nom["level"])
    ell = V @ (np.sqrt(level / w)[:, None] * np.stack([np.cos(ang), np.sin(ang)]))
    for k, top in enumerate((-np.pi, np.pi)):
        lab = "LQR region x̃ᵀPx̃ < ρ" if k else None
        ax.fill(top + ell[0], ell[1], color="tab:green", alpha=0.4, label=lab)
    ax.set_xlabel("θ [rad]")
    ax.set_ylabel("θ̇ [rad/s]")
    ax.set_title("Phase plane of the nominal swing-up")
    ax.legend(fontsize=8, loc="lower left")
    return fig


def _success_figure(r: SwingUpResult):
    us, bs = r.torque_limits, r.dampings
    fig, ax = plt.subplots(figsize=(7.5, 5))
    du = us[1] - us[0] if us.size > 1 else 0.1
    db = bs[1] - bs[0] if bs.size > 1 else 0.01
    extent = [us[0] - du / 2, us[-1] + du / 2, bs[0] - db / 2, bs[-1] + db / 2]
    kw = dict(origin="lower", aspect="auto", extent=extent)
    shown = np.where(r.success, r.t_up, np.nan).T
    im = ax.imshow(shown, cmap="viridis", vmin=0, vmax=r.duration, **kw)
    ax.imshow(np.where(r.success, np.nan, 1.0).T, cmap="Greys", vmin=0, vmax=2, **kw)
    ax.axvline(r.mgl, color="w", ls="--", lw=1.2, label="m g l")
    ax.axvline(2 * r.mgl / np.pi, color="w", ls=":", lw=1.2, label="2 m g l / π (no pumping above)")
    ax.set_xlabel("torque limit u_max [N·m]")
    ax.set_ylabel("damping b [N·m·s/rad]")
    ax.set_title(
        f"Swing-up time within {r.duration:g} s, dwell {r.dwell:g} s (grey: failed), "
        f"{r.motor_name}",
        fontsize=10,
    )
    fig.colorbar(im, ax=ax, label="swing-up time [s]")
    ax.legend(loc="upper left", fontsize=8, facecolor="0.5")
    return fig


def figures(r: SwingUpResult, run: rbx.run.Run):
    """swing_up_trajectory.png, swing_up_phase.png and success_map.png."""
    run.save_figure(_trajectory_figure(r), "swing_up_trajectory.png")
    run.save_figure(_phase_figure(r), "swing_up_phase.png")
    run.save_figure(_success_figure(r), "success_map.png")
    nominal = {f"nominal_{k}": v for k, v in r.nominal.items()}
    run.save_fields(
        "swing_up.npz",
        r,
        "t_up",
        "success",
        "tau_peak",
        "qd_peak",
        torque_limit=r.torque_limits,
        damping=r.dampings,
        **nominal,
    )
