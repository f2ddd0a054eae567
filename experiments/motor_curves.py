"""Torque-speed envelopes of candidate actuators vs a pendulum swing-up's demand.

Each actuator is judged against its own demand: the swing-up is simulated
with that actuator's reflected rotor inertia I_m N² but without its envelope,
and the fraction of the commanded (θ̇, τ) points inside its envelope is its
feasibility. The closed loop with the envelope then gives the swing-up time.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import ConfigError, option
from rbx.systems import pendulum

from ._control_common import MotorConfig, require_kind, stack_motors, swing_up_rollout, unlimited
from ._plotting import plt
from ._systems import SystemConfig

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
    dwell: float = option(1.0, ge=0, doc="success: in the upright box for the final dwell [s]")

    def __post_init__(self):
        require_kind(self.system, "pendulum", "motor_curves")
        if self.dwell >= self.duration:
            raise ConfigError(
                f"dwell = {self.dwell}: must be shorter than duration = {self.duration}"
            )

    @property
    def actuators(self) -> tuple[MotorConfig, ...]:
        return (self.direct_drive, self.geared_dc)


SYSTEM = rbx.actuation.with_rotor_inertia(pendulum.system)
IDEAL = "ideal actuator (demand)"


class MotorCurvesResult(NamedTuple):
    """What :func:`compute` returns (A actuators, the ideal one first; S samples).

    Attributes:
        names (A,), motors: the actuators; ak_start: index of the first AK80-6;
        gear_ratios: the AK80-6 ratios; J [kg·m²], mgl [N·m], base params.
        demand_q, demand_qd, demand_tau: (A, S) each actuator's own demand
            (its reflected inertia, no envelope); lower, upper: (A, S) its envelope
            at those speeds; feasible: (A,) fraction of demand points inside.
        tau, qd: (A, S) the closed loop with the envelope; t_up, success: (A,).
    """

    names: list
    motors: list
    ak_start: int
    gear_ratios: np.ndarray
    J: float
    mgl: float
    base: pendulum.Params
    torque_limit: float
    dt: float
    demand_q: np.ndarray
    demand_qd: np.ndarray
    demand_tau: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    feasible: np.ndarray
    tau: np.ndarray
    qd: np.ndarray
    t_up: np.ndarray
    success: np.ndarray


def inside_envelope(tau, lower, upper, *, tol=1e-9):
    """Whether each demand point lies in [lower − tol, upper + tol] (signed envelope)."""
    return (tau >= lower - tol) & (tau <= upper + tol)


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> MotorCurvesResult:
    """Each actuator's own demand, its envelope there, and its closed-loop swing-up."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log = ctx.dtype, ctx.log
    base = cfg.system.build_params()
    names = [IDEAL] + [a.name for a in cfg.actuators]
    motors = [rbx.actuation.DCMotor(stall_torque=math.inf, no_load_speed=math.inf)]
    motors += [a.build() for a in cfg.actuators]
    names += [f"AK80-6, N = {n:g}" for n in cfg.ak80_6_gear_ratios]
    motors += [rbx.actuation.ak80_6(gear_ratio=n) for n in cfg.ak80_6_gear_ratios]
    limited = jax.tree.map(lambda x: x.astype(dtype), stack_motors(motors))
    free = jax.tree.map(lambda x: x.astype(dtype), stack_motors([unlimited(m) for m in motors]))

    def one(rotor, envelope):
        return swing_up_rollout(
            SYSTEM,
            rbx.actuation.WithRotor(base, rotor),
            envelope,
            torque_limit=jnp.asarray(cfg.torque_limit, dtype),
            gain=cfg.gain,
            Q=jnp.asarray(cfg.lqr_q, dtype),
            R=jnp.asarray([cfg.lqr_r], dtype),
            dt=cfg.dt,
            steps=max(1, int(round(cfg.duration / cfg.dt))),
            tol_angle=cfg.tol_angle,
            tol_velocity=cfg.tol_velocity,
            dwell=cfg.dwell,
        )

    if log:
        log(f"simulating the swing-up with {len(motors)} actuators, with and without envelopes")
    sim = jax.jit(jax.vmap(one))
    closed = {k: np.asarray(v) for k, v in sim(limited, limited).items()}
    demand = {k: np.asarray(v) for k, v in sim(limited, free).items()}
    lo, hi = jax.vmap(rbx.actuation.torque_limits)(limited, jnp.asarray(demand["qd"]))
    lo, hi = np.asarray(lo), np.asarray(hi)
    return MotorCurvesResult(
        names=names,
        motors=motors,
        ak_start=1 + len(cfg.actuators),
        gear_ratios=np.asarray(cfg.ak80_6_gear_ratios, float),
        J=float(pendulum.inertia(base)),
        mgl=base.mass * base.gravity * base.length,
        base=base,
        torque_limit=cfg.torque_limit,
        dt=cfg.dt,
        demand_q=demand["q"],
        demand_qd=demand["qd"],
        demand_tau=demand["tau"],
        lower=lo,
        upper=hi,
        feasible=inside_envelope(demand["tau"], lo, hi).mean(axis=1),
        tau=closed["tau"],
        qd=closed["qd"],
        t_up=closed["t_up"],
        success=closed["success"],
    )


def _finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summarize(r: MotorCurvesResult) -> dict:
    """Per actuator: envelope figures, its own peak demand, feasibility, swing-up outcome."""
    per = {}
    for i, (name, m) in enumerate(zip(r.names, r.motors, strict=True)):
        peak = min(rbx.actuation.output_torque_limit(m), rbx.actuation.output_stall_torque(m))
        per[name] = {
            "output_peak_torque": _finite_or_none(peak),
            "output_no_load_speed": _finite_or_none(rbx.actuation.output_no_load_speed(m)),
            "reflected_inertia_fraction": float(rbx.actuation.reflected_inertia(m)) / r.J,
            "demand_peak_torque": float(np.abs(r.demand_tau[i]).max()),
            "demand_peak_speed": float(np.abs(r.demand_qd[i]).max()),
            "demand_feasible_fraction": float(r.feasible[i]),
            "swing_up_success": bool(r.success[i]),
            "swing_up_time_s": float(r.t_up[i]) if bool(r.success[i]) else None,
        }
    tau_d, qd_d = r.demand_tau[0], r.demand_qd[0]
    return {
        "mgl": r.mgl,
        "demand_peak_torque": float(np.abs(tau_d).max()),
        "demand_peak_speed": float(np.abs(qd_d).max()),
        "demand_peak_power_W": float(np.abs(tau_d * qd_d).max()),
        "actuators": per,
    }


# ------------------------------------------------------------------ figures


def _envelopes_figure(r: MotorCurvesResult):
    """Driving-quadrant envelopes with the ideal demand and each actuator's own demand."""
    tau_d, qd_d = r.demand_tau[0], r.demand_qd[0]
    drive = tau_d * qd_d >= 0
    v = np.linspace(0.0, 50.0, 400)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    colors = plt.cm.tab10(np.arange(len(r.motors)) % 10)
    for ax, zoom in zip(axes, (False, True), strict=True):
        for i, m in enumerate(r.motors[1:], start=1):
            _, h = rbx.actuation.torque_limits(m, jnp.asarray(v))
            ax.plot(v, np.asarray(h), color=colors[i], lw=1.8, label=r.names[i])
            own = r.demand_tau[i] * r.demand_qd[i] >= 0
            ax.scatter(
                np.abs(r.demand_qd[i][own]),
                np.abs(r.demand_tau[i][own]),
                s=1,
                color=colors[i],
                alpha=0.35,
            )
        pts = dict(s=5, label="swing-up demand, ideal actuator, driving (τθ̇ ≥ 0)")
        ax.scatter(np.abs(qd_d[drive]), np.abs(tau_d[drive]), color="k", **pts)
        pts["label"] = "ideal actuator, braking (τθ̇ < 0)"
        ax.scatter(np.abs(qd_d[~drive]), np.abs(tau_d[~drive]), color="0.6", **pts)
        ax.axhline(r.mgl, color="tab:purple", ls=":", lw=1, label="m g l (static hold at 90°)")
        ax.set_xlabel("joint speed |θ̇| [rad/s]")
        ax.set_ylabel("joint torque |τ| [N·m]")
        if zoom:
            ax.set_xlim(0, 1.25 * np.abs(r.demand_qd).max())
            ax.set_ylim(0, max(1.3 * np.abs(r.demand_tau).max(), 1.1 * r.mgl))
            ax.set_title("zoom on the demand (small dots: each actuator's own demand)")
        else:
            ax.set_xlim(0, 50.0)
            ax.set_ylim(0, 35)
            ax.set_title("output torque-speed envelopes (driving quadrant)")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(
        f"Which actuator? Pendulum m = {r.base.mass:g} kg, l = {r.base.length:g} m, "
        f"swing-up with |τ| ≤ {r.torque_limit:g} N·m (points every {r.dt * 1e3:g} ms)"
    )
    return fig


def _gear_ratio_figure(r: MotorCurvesResult):
    """The AK80-6 against gear ratio: limits, reflected inertia, feasibility, swing-up time."""
    k0, Ns = r.ak_start, r.gear_ratios
    ak = r.motors[k0:]
    peak = np.array([float(rbx.actuation.output_torque_limit(m)) for m in ak])
    w0 = np.array([float(rbx.actuation.output_no_load_speed(m)) for m in ak])
    refl = np.array([float(rbx.actuation.reflected_inertia(m)) for m in ak])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    axes[0].semilogy(Ns, peak, "o-", label="peak output torque N η τ_lim")
    axes[0].semilogy(Ns, w0, "s-", label="output no-load speed ω₀/N [rad/s]")
    own_tau = np.abs(r.demand_tau[k0:]).max(axis=1)
    own_qd = np.abs(r.demand_qd[k0:]).max(axis=1)
    axes[0].semilogy(Ns, own_tau, "k--", lw=1, label="its own peak demand |τ| [N·m]")
    axes[0].semilogy(Ns, own_qd, "k:", lw=1, label="its own peak demand |θ̇| [rad/s]")
    axes[0].set_xlabel("gear ratio N")
    axes[0].set_ylabel("N·m  or  rad/s (at the joint)")
    axes[0].set_title("AK80-6: torque up N·η, speed down 1/N")
    axes[0].legend(fontsize=7)
    axes[1].plot(Ns, 100 * refl / r.J, "o-", color="tab:red")
    axes[1].set_xlabel("gear ratio N")
    axes[1].set_ylabel("reflected rotor inertia I_m N² / J [%]")
    axes[1].set_title("reflected inertia grows as N²")
    t_up = np.where(r.success[k0:], r.t_up[k0:], np.nan)
    axes[2].plot(Ns, t_up, "o-", color="tab:green")
    ax2 = axes[2].twinx()
    ax2.plot(Ns, 100 * r.feasible[k0:], "s--", color="tab:blue")
    ax2.set_ylabel("own demand points inside envelope [%]", color="tab:blue")
    axes[2].set_xlabel("gear ratio N")
    axes[2].set_ylabel("swing-up time with this actuator [s]", color="tab:green")
    axes[2].set_title("closed loop with envelope + reflected inertia")
    return fig


def figures(r: MotorCurvesResult, run: rbx.run.Run):
    """torque_speed_envelopes.png and ak80_6_gear_ratio.png."""
    run.save_figure(_envelopes_figure(r), "torque_speed_envelopes.png")
    run.save_figure(_gear_ratio_figure(r), "ak80_6_gear_ratio.png")
    fields = ("demand_q", "demand_qd", "demand_tau", "tau", "qd", "t_up", "success", "feasible")
    run.save_fields(
        "motor_curves.npz",
        r,
        *fields,
        "gear_ratios",
        names=np.asarray(r.names),
        envelope_lower=r.lower,
        envelope_upper=r.upper,
    )
