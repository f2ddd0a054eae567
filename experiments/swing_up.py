"""Torque-limited pendulum swing-up (energy shaping + LQR) and its success map."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import ConfigError, option
from rbx.systems import pendulum

from ._control_common import MotorConfig, require_kind, swing_up_rollout
from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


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
    tol_angle: float = option(0.05, gt=0, doc="success: |θ − π| below this [rad] ...")
    tol_velocity: float = option(0.2, gt=0, doc="... and |θ̇| below this [rad/s], to the end")
    torque_limits: tuple[float, float] = option((0.2, 2.6), gt=0, doc="sweep range of u_max")
    n_torque: int = option(13, ge=1, doc="u_max values in the sweep")
    dampings: tuple[float, float] = option((0.0, 0.3), ge=0, doc="sweep range of damping b")
    n_damping: int = option(11, ge=1, doc="damping values in the sweep")

    def __post_init__(self):
        require_kind(self.system, "pendulum", "swing_up")
        if self.torque_limits[1] < self.torque_limits[0]:
            raise ConfigError(f"torque_limits = {list(self.torque_limits)}: need lo <= hi")
        if self.dampings[1] < self.dampings[0]:
            raise ConfigError(f"dampings = {list(self.dampings)}: need lo <= hi")

    @property
    def steps(self) -> int:
        return max(1, int(round(self.duration / self.dt)))


SYSTEM = rbx.actuation.with_rotor_inertia(pendulum.system)


def simulate_grid(cfg: Config, base: pendulum.Params, motor, umax, damping):
    """Vmapped swing-ups over flat arrays of torque limit and damping."""

    def one(u, b):
        out = swing_up_rollout(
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
        )
        return out["t_up"], jnp.max(jnp.abs(out["tau"])), jnp.max(jnp.abs(out["qd"]))

    return jax.jit(jax.vmap(one))(umax, damping)


def run(cfg: Config, run: rbx.run.Run) -> dict:
    dtype = run.dtype
    base = cfg.system.build_params()
    motor = cfg.motor.build()
    mgl = base.mass * base.gravity * base.length
    J = float(pendulum.inertia(base))
    I_refl = float(rbx.actuation.reflected_inertia(motor))
    run.log(f"m g l = {mgl:.3f} N·m, J = {J:.4f} kg·m², reflected rotor inertia {I_refl:.2e}")

    # ---- nominal swing-up
    nominal = jax.jit(
        lambda u: swing_up_rollout(
            SYSTEM,
            rbx.actuation.WithRotor(base, motor),
            motor,
            torque_limit=u,
            gain=cfg.gain,
            Q=jnp.asarray(cfg.lqr_q),
            R=jnp.asarray([cfg.lqr_r]),
            dt=cfg.dt,
            steps=cfg.steps,
            tol_angle=cfg.tol_angle,
            tol_velocity=cfg.tol_velocity,
        )
    )(jnp.asarray(cfg.torque_limit, dtype))
    nom = {k: np.asarray(v) for k, v in nominal.items()}
    e_top = 2 * mgl

    # ---- success map over torque limit × damping
    us = np.linspace(*cfg.torque_limits, cfg.n_torque)
    bs = np.linspace(*cfg.dampings, cfg.n_damping)
    U, B = np.meshgrid(us, bs, indexing="ij")
    bar = run.progress(U.size, desc="swing-up sweep", unit="rollouts")
    t_up, tau_peak, qd_peak = (
        np.asarray(x).reshape(U.shape)
        for x in simulate_grid(
            cfg, base, motor, jnp.asarray(U.ravel(), dtype), jnp.asarray(B.ravel(), dtype)
        )
    )
    bar.update(U.size)
    bar.close()
    success = np.isfinite(t_up)
    run.save_arrays(
        "swing_up.npz",
        torque_limit=us,
        damping=bs,
        t_up=t_up,
        tau_peak=tau_peak,
        qd_peak=qd_peak,
        **{f"nominal_{k}": v for k, v in nom.items()},
    )

    # ---- figure 1: nominal trajectory
    t = nom["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    shade = nom["lqr"]
    for a in ax:
        a.fill_between(
            t,
            0,
            1,
            where=shade,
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
    for s in (1, -1):
        ax[2].axhline(
            s * cfg.torque_limit, color="k", ls="--", lw=1, label="u_max" if s > 0 else None
        )
    ax[2].axhline(mgl, color="tab:purple", ls=":", lw=1, label="m g l")
    ax[2].set_ylabel("τ [N·m]")
    ax[2].legend(loc="upper right", fontsize=8, ncol=3)
    ax[3].plot(t, nom["energy"], color="tab:brown", label="E (incl. rotor)")
    ax[3].axhline(e_top, color="k", ls="--", lw=1, label="E* = 2 m g l")
    ax[3].set_ylabel("E [J]")
    ax[3].set_xlabel("t [s]")
    ax[3].legend(loc="lower right", fontsize=8)
    tu = float(nom["t_up"])
    ax[0].set_title(
        f"Swing-up: u_max = {cfg.torque_limit:g} N·m ({cfg.torque_limit / mgl:.2f} m g l), "
        f"b = {base.damping:g} N·m·s/rad, {cfg.motor.name}; "
        + (f"upright from t = {tu:.2f} s" if np.isfinite(tu) else "failed")
    )
    run.save_figure(fig, "swing_up_trajectory.png")

    # ---- figure 2: phase plane with the LQR region
    fig, ax = plt.subplots(figsize=(7, 5))
    th = np.linspace(-1.25 * np.pi, 1.25 * np.pi, 600)
    Jt = J + I_refl
    sep = np.sqrt(np.maximum(0, 2 * mgl * (1 + np.cos(th)) / Jt))
    ax.plot(th, sep, "k--", lw=1, label="homoclinic orbit (E = E*)")
    ax.plot(th, -sep, "k--", lw=1)
    ax.plot(nom["q"], nom["qd"], color="tab:blue", lw=1, label="swing-up")
    P, level = nom["P"], float(nom["level"])
    w, V = np.linalg.eigh(P)
    ang = np.linspace(0, 2 * np.pi, 200)
    ell = V @ (np.sqrt(level / w)[:, None] * np.stack([np.cos(ang), np.sin(ang)]))
    for k, top in enumerate((-np.pi, np.pi)):
        lab = "LQR region x̃ᵀPx̃ < ρ" if k else None
        ax.fill(top + ell[0], ell[1], color="tab:green", alpha=0.4, label=lab)
    ax.set_xlabel("θ [rad]")
    ax.set_ylabel("θ̇ [rad/s]")
    ax.set_title("Phase plane of the nominal swing-up")
    ax.legend(fontsize=8, loc="lower left")
    run.save_figure(fig, "swing_up_phase.png")

    # ---- figure 3: success map
    fig, ax = plt.subplots(figsize=(7.5, 5))
    du = us[1] - us[0] if us.size > 1 else 0.1
    db = bs[1] - bs[0] if bs.size > 1 else 0.01
    extent = [us[0] - du / 2, us[-1] + du / 2, bs[0] - db / 2, bs[-1] + db / 2]
    shown = np.where(success, t_up, np.nan).T
    im = ax.imshow(
        shown,
        origin="lower",
        aspect="auto",
        extent=extent,
        cmap="viridis",
        vmin=0,
        vmax=cfg.duration,
    )
    fail = np.where(success, np.nan, 1.0).T
    ax.imshow(fail, origin="lower", aspect="auto", extent=extent, cmap="Greys", vmin=0, vmax=2)
    ax.axvline(mgl, color="w", ls="--", lw=1.2, label="m g l")
    ax.axvline(2 * mgl / np.pi, color="w", ls=":", lw=1.2, label="2 m g l / π (no pumping above)")
    ax.set_xlabel("torque limit u_max [N·m]")
    ax.set_ylabel("damping b [N·m·s/rad]")
    ax.set_title(f"Swing-up time within {cfg.duration:g} s (grey: failed), {cfg.motor.name}")
    fig.colorbar(im, ax=ax, label="swing-up time [s]")
    ax.legend(loc="upper left", fontsize=8, facecolor="0.5")
    run.save_figure(fig, "success_map.png")

    min_u = {}
    for j, b in enumerate(bs):
        ok = np.nonzero(success[:, j])[0]
        min_u[f"b={b:.3g}"] = float(us[ok[0]]) if ok.size else None
    return {
        "mgl": mgl,
        "inertia": J,
        "reflected_inertia": I_refl,
        "nominal_success": bool(nom["success"]),
        "nominal_swing_up_time_s": float(nom["t_up"]) if np.isfinite(nom["t_up"]) else None,
        "nominal_peak_torque": float(np.max(np.abs(nom["tau"]))),
        "nominal_peak_speed": float(np.max(np.abs(nom["qd"]))),
        "success_fraction": float(success.mean()),
        "min_successful_torque_limit": min_u,
        "median_swing_up_time_s": float(np.median(t_up[success])) if success.any() else None,
    }
