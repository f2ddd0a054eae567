"""Torque-speed envelopes of candidate actuators vs a pendulum swing-up's demand."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import pendulum

from ._control_common import MotorConfig, require_kind, stack_motors, swing_up_rollout
from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

_DIRECT = MotorConfig(
    kind="line",
    label="direct drive (1.2 N·m, 20 rad/s)",
    gear_ratio=1.0,
    stall_torque=1.2,
    no_load_speed=20.0,
    rotor_inertia=1e-4,
)
_GEARED = MotorConfig(
    kind="electrical",
    label="geared DC motor, N = 33",
    gear_ratio=33.0,
    efficiency=0.75,
    torque_constant=0.0302,
    resistance=0.6,
    voltage=24.0,
    current_limit=4.0,
    rotor_inertia=1.4e-5,
)


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="the pendulum (kind = pendulum)")
    direct_drive: MotorConfig = option(_DIRECT, doc="a direct-drive candidate")
    geared_dc: MotorConfig = option(_GEARED, doc="a geared DC motor candidate")
    ak80_6_gear_ratios: tuple[float, ...] = option(
        (1.0, 3.0, 6.0, 9.0, 16.0, 32.0), gt=0, doc="AK80-6 behind these gears"
    )
    torque_limit: float = option(2.4, gt=0, doc="swing-up command limit u_max [N·m]")
    gain: float = option(1.0, gt=0, doc="energy-shaping gain")
    lqr_q: tuple[float, float] = option((10.0, 1.0), gt=0, doc="LQR state weights")
    lqr_r: float = option(1.0, gt=0, doc="LQR input weight")
    dt: float = option(0.005, gt=0, doc="RK4 step [s]")
    duration: float = option(10.0, gt=0, doc="simulated time [s]")
    tol_angle: float = option(0.05, gt=0, doc="upright tolerance [rad]")
    tol_velocity: float = option(0.2, gt=0, doc="upright velocity tolerance [rad/s]")

    def __post_init__(self):
        require_kind(self.system, "pendulum", "motor_curves")

    @property
    def actuators(self) -> tuple[MotorConfig, ...]:
        return (self.direct_drive, self.geared_dc)


SYSTEM = rbx.actuation.with_rotor_inertia(pendulum.system)


def run(cfg: Config, run: rbx.run.Run) -> dict:
    dtype = run.dtype
    base = cfg.system.build_params()
    J = float(pendulum.inertia(base))
    mgl = base.mass * base.gravity * base.length
    names = ["ideal actuator (demand)"] + [a.name for a in cfg.actuators]
    motors = [rbx.actuation.DCMotor(stall_torque=math.inf, no_load_speed=math.inf)]
    motors += [a.build() for a in cfg.actuators]
    names += [f"AK80-6, N = {n:g}" for n in cfg.ak80_6_gear_ratios]
    motors += [rbx.actuation.ak80_6(gear_ratio=n) for n in cfg.ak80_6_gear_ratios]
    stacked = jax.tree.map(lambda x: x.astype(dtype), stack_motors(motors))
    steps = max(1, int(round(cfg.duration / cfg.dt)))

    def one(motor):
        return swing_up_rollout(
            SYSTEM,
            rbx.actuation.WithRotor(base, motor),
            motor,
            torque_limit=jnp.asarray(cfg.torque_limit, dtype),
            gain=cfg.gain,
            Q=jnp.asarray(cfg.lqr_q, dtype),
            R=jnp.asarray([cfg.lqr_r], dtype),
            dt=cfg.dt,
            steps=steps,
            tol_angle=cfg.tol_angle,
            tol_velocity=cfg.tol_velocity,
        )

    run.log(f"simulating the swing-up with {len(motors)} actuators (vmapped)")
    out = {k: np.asarray(v) for k, v in jax.jit(jax.vmap(one))(stacked).items()}
    tau_d, qd_d = out["tau"][0], out["qd"][0]  # demand of the ideal actuator

    # which demand points can each actuator deliver (signed envelope check)?
    lo, hi = jax.vmap(lambda m: rbx.actuation.torque_limits(m, jnp.asarray(qd_d, dtype)))(stacked)
    lo, hi = np.asarray(lo), np.asarray(hi)
    feasible = ((tau_d >= lo - 1e-9) & (tau_d <= hi + 1e-9)).mean(axis=1)
    drive = tau_d * qd_d >= 0

    # ---- figure 1: envelopes with the demand overlaid
    vmax_plot = 50.0
    v = np.linspace(0.0, vmax_plot, 400)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    colors = plt.cm.tab10(np.arange(len(motors)) % 10)
    for ax, zoom in zip(axes, (False, True), strict=True):
        for i, m in enumerate(motors[1:], start=1):
            _, h = rbx.actuation.torque_limits(m, jnp.asarray(v, dtype))
            ax.plot(v, np.asarray(h), color=colors[i], lw=1.8, label=names[i])
        ax.scatter(
            np.abs(qd_d[drive]),
            np.abs(tau_d[drive]),
            s=5,
            color="k",
            label="swing-up demand, driving (τθ̇ ≥ 0)",
        )
        ax.scatter(
            np.abs(qd_d[~drive]),
            np.abs(tau_d[~drive]),
            s=5,
            color="0.6",
            label="swing-up demand, braking (τθ̇ < 0)",
        )
        ax.axhline(mgl, color="tab:purple", ls=":", lw=1, label="m g l (static hold at 90°)")
        ax.set_xlabel("joint speed |θ̇| [rad/s]")
        ax.set_ylabel("joint torque |τ| [N·m]")
        if zoom:
            ax.set_xlim(0, 1.25 * np.abs(qd_d).max())
            ax.set_ylim(0, max(1.3 * np.abs(tau_d).max(), 1.1 * mgl))
            ax.set_title("zoom on the demand (driving envelope τ_max(|θ̇|))")
        else:
            ax.set_xlim(0, vmax_plot)
            ax.set_ylim(0, 35)
            ax.set_title("output torque-speed envelopes (driving quadrant)")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(
        f"Which actuator? Pendulum m = {base.mass:g} kg, l = {base.length:g} m, "
        f"swing-up with |τ| ≤ {cfg.torque_limit:g} N·m (points every {cfg.dt * 1e3:g} ms)"
    )
    run.save_figure(fig, "torque_speed_envelopes.png")

    # ---- figure 2: the AK80-6 against gear ratio
    k0 = 1 + len(cfg.actuators)
    Ns = np.asarray(cfg.ak80_6_gear_ratios)
    ak = motors[k0:]
    peak = np.array([float(rbx.actuation.output_torque_limit(m)) for m in ak])
    w0 = np.array([float(rbx.actuation.output_no_load_speed(m)) for m in ak])
    refl = np.array([float(rbx.actuation.reflected_inertia(m)) for m in ak])
    t_up = out["t_up"][k0:]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    axes[0].semilogy(Ns, peak, "o-", label="peak output torque N η τ_lim")
    axes[0].semilogy(Ns, w0, "s-", label="output no-load speed ω₀/N [rad/s]")
    axes[0].axhline(np.abs(tau_d).max(), color="k", ls="--", lw=1, label="peak demand |τ| [N·m]")
    axes[0].axhline(np.abs(qd_d).max(), color="k", ls=":", lw=1, label="peak demand |θ̇| [rad/s]")
    axes[0].set_xlabel("gear ratio N")
    axes[0].set_ylabel("N·m  or  rad/s (at the joint)")
    axes[0].set_title("AK80-6: torque up N·η, speed down 1/N")
    axes[0].legend(fontsize=7)
    axes[1].plot(Ns, 100 * refl / J, "o-", color="tab:red")
    axes[1].set_xlabel("gear ratio N")
    axes[1].set_ylabel("reflected rotor inertia I_m N² / J [%]")
    axes[1].set_title("reflected inertia grows as N²")
    axes[2].plot(Ns, np.where(np.isfinite(t_up), t_up, np.nan), "o-", color="tab:green")
    ax2 = axes[2].twinx()
    ax2.plot(Ns, 100 * feasible[k0:], "s--", color="tab:blue")
    ax2.set_ylabel("demand points inside envelope [%]", color="tab:blue")
    axes[2].set_xlabel("gear ratio N")
    axes[2].set_ylabel("swing-up time with this actuator [s]", color="tab:green")
    axes[2].set_title("closed loop with envelope + reflected inertia")
    run.save_figure(fig, "ak80_6_gear_ratio.png")

    run.save_arrays(
        "motor_curves.npz",
        demand_tau=tau_d,
        demand_qd=qd_d,
        t_up=out["t_up"],
        feasible=feasible,
        gear_ratios=Ns,
    )
    per = {}
    for i, (name, m) in enumerate(zip(names, motors, strict=True)):
        tu = float(out["t_up"][i])
        fin = lambda x: float(x) if np.isfinite(float(x)) else None
        per[name] = {
            "output_peak_torque": fin(
                min(rbx.actuation.output_torque_limit(m), rbx.actuation.output_stall_torque(m))
            ),
            "output_no_load_speed": fin(rbx.actuation.output_no_load_speed(m)),
            "reflected_inertia_fraction": float(rbx.actuation.reflected_inertia(m)) / J,
            "demand_feasible_fraction": float(feasible[i]),
            "swing_up_success": bool(out["success"][i]),
            "swing_up_time_s": tu if np.isfinite(tu) else None,
        }
    return {
        "mgl": mgl,
        "demand_peak_torque": float(np.abs(tau_d).max()),
        "demand_peak_speed": float(np.abs(qd_d).max()),
        "demand_peak_power_W": float(np.abs(tau_d * qd_d).max()),
        "actuators": per,
    }
