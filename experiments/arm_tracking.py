"""2R arm tracking: computed torque vs PD + gravity compensation, with and without motor limits."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import option, step_count

from ._control_common import MotorConfig, require_kind, stack_motors, unlimited
from ._plotting import plt
from ._systems import SystemConfig

_MOTOR = MotorConfig(
    kind="electrical",
    gear_ratio=50.0,
    efficiency=0.8,
    torque_constant=0.05,
    resistance=0.5,
    voltage=24.0,
    current_limit=16.0,
    rotor_inertia=1e-5,
)


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(kind="planar_2r"), doc="the arm (planar_2r)")
    motor: MotorConfig = option(_MOTOR, doc="the motor of each joint (same for both)")
    offset: tuple[float, float] = option((0.0, 1.0), doc="reference centre q₀ [rad]")
    amplitude: tuple[float, float] = option((0.8, 0.6), doc="reference amplitude [rad]")
    frequency: tuple[float, float] = option((0.5, 0.7), gt=0, doc="reference frequency [Hz]")
    initial_error: tuple[float, float] = option((0.2, -0.2), doc="q(0) − q_r(0) [rad]")
    ct_kp: float = option(100.0, gt=0, doc="computed torque K_p [1/s²]")
    ct_kd: float = option(20.0, gt=0, doc="computed torque K_d [1/s]")
    pd_kp: tuple[float, float] = option((400.0, 200.0), gt=0, doc="PD+G K_p [N·m/rad]")
    pd_kd: tuple[float, float] = option((40.0, 20.0), gt=0, doc="PD+G K_d [N·m·s/rad]")
    dt: float = option(0.002, gt=0, doc="RK4 step [s]")
    duration: float = option(4.0, gt=0, doc="simulated time [s]")
    save_every: int = option(5, ge=1, doc="keep every k-th step")

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        require_kind(self.system, "planar_2r", "arm_tracking")

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt, save_every=self.save_every)


CASES = ("no limits", "torque-speed limits")
STYLES = {"no limits": "-", "torque-speed limits": "--"}
COLORS = {"computed torque": "tab:blue", "PD + gravity": "tab:red"}


class TrackingResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        t: sample times (S,); q_ref, qd_ref: the reference (S, 2).
        trajectories: (controller, case) → Trajectory (numpy), case in ``CASES``.
        motor: one joint's DCMotor; motors: both joints' (fields of shape (2,)).
        motor_name: its label.
    """

    t: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    trajectories: dict
    motor: rbx.actuation.DCMotor
    motors: rbx.actuation.DCMotor
    motor_name: str


def _system():
    from rbx.systems import planar_2r

    return rbx.actuation.with_rotor_inertia(planar_2r.system)


def _controllers(cfg: Config, system, ref, dtype) -> dict:
    return {
        "computed torque": rbx.control.computed_torque_controller(
            system, ref, kp=cfg.ct_kp, kd=cfg.ct_kd
        ),
        "PD + gravity": rbx.control.pd_gravity_controller(
            system,
            kp=jnp.asarray(cfg.pd_kp, dtype),
            kd=jnp.asarray(cfg.pd_kd, dtype),
            reference=ref,
        ),
    }


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> TrackingResult:
    """Both controllers, with ideal actuators and with the motors' envelopes (vmapped)."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, progress = ctx.dtype, ctx.progress
    system, base, one = _system(), cfg.system.build_params(), cfg.motor.build()
    motor = jax.tree.map(lambda x: jnp.full((2,), x, dtype), one)
    params = rbx.actuation.WithRotor(base, motor)  # the rotor inertia is the same in both cases
    ref = rbx.control.sinusoidal_reference(
        offset=jnp.asarray(cfg.offset, dtype),
        amplitude=jnp.asarray(cfg.amplitude, dtype),
        frequency=jnp.asarray(cfg.frequency, dtype),
    )
    q0 = jnp.asarray(np.asarray(ref(0.0)[0]) + np.asarray(cfg.initial_error), dtype)
    qd0 = jnp.asarray(ref(0.0)[1], dtype)
    limits = jax.tree.map(lambda x: x.astype(dtype), stack_motors([unlimited(motor), motor]))
    results = {}
    bar = progress(4, desc="arm tracking", unit="rollouts") if progress else None
    for name, ctrl in _controllers(cfg, system, ref, dtype).items():

        def sim(m, ctrl=ctrl):
            return rbx.simulate(
                system,
                params,
                q0,
                qd0,
                dt=cfg.dt,
                steps=cfg.steps,
                controller=rbx.control.motor_limited(ctrl, m),
                save_every=cfg.save_every,
            )

        tr = jax.jit(jax.vmap(sim))(limits)
        for k, case in enumerate(CASES):
            results[(name, case)] = jax.tree.map(lambda x, k=k: np.asarray(x[k]), tr)
        if bar:
            bar.update(2)
    if bar:
        bar.close()
    t = results[next(iter(results))].t
    q_ref, qd_ref, _ = (np.asarray(x) for x in jax.vmap(ref)(jnp.asarray(t)))
    return TrackingResult(t, q_ref, qd_ref, results, one, motor, cfg.motor.name)


def summarize(r: TrackingResult) -> dict:
    """RMS and max tracking error after the transient, peak torques, time at the limit."""
    metrics = {}
    settle = r.t >= min(1.0, r.t[-1] / 2)
    for (name, case), tr in r.trajectories.items():
        e = r.q_ref - tr.q
        lo, hi = (np.asarray(x) for x in rbx.actuation.torque_limits(r.motors, jnp.asarray(tr.qd)))
        at_limit = (np.abs(tr.tau - lo) < 1e-9) | (np.abs(tr.tau - hi) < 1e-9)
        metrics[f"{name} / {case}"] = {
            "rms_error_rad": float(np.sqrt(np.mean(e[settle] ** 2))),
            "max_error_after_1s_rad": float(np.abs(e[settle]).max()),
            "peak_torque": [float(x) for x in np.abs(tr.tau).max(axis=0)],
            "fraction_at_limit": float(at_limit.any(axis=1).mean()) if case != "no limits" else 0.0,
        }
    return metrics


def _tracking_figure(r: TrackingResult):
    t = r.t
    lim = float(rbx.actuation.output_torque_limit(r.motor))
    fig, ax = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for j in range(2):
        ax[0, j].plot(t, r.q_ref[:, j], "k", lw=2.5, alpha=0.35, label="reference")
        for (name, case), tr in r.trajectories.items():
            e = r.q_ref[:, j] - tr.q[:, j]
            kw = dict(color=COLORS[name], ls=STYLES[case], lw=1.2, label=f"{name}, {case}")
            ax[0, j].plot(t, tr.q[:, j], **kw)
            ax[1, j].semilogy(t, np.maximum(np.abs(e), 1e-12), **kw)
            ax[2, j].plot(t, tr.tau[:, j], **kw)
        ax[0, j].set_ylabel(f"q{j + 1} [rad]")
        ax[1, j].set_ylabel(f"|e{j + 1}| [rad]")
        ax[2, j].set_ylabel(f"τ{j + 1} [N·m]")
        for s in (1, -1):
            ax[2, j].axhline(s * lim, color="k", ls=":", lw=1)
        ax[2, j].set_xlabel("t [s]")
        ax[0, j].set_title(f"joint {j + 1}")
    ax[0, 0].legend(fontsize=7, loc="lower left")
    w0 = float(rbx.actuation.output_no_load_speed(r.motor))
    fig.suptitle(
        f"2R arm tracking a sinusoid; motors: {r.motor_name} "
        f"(peak {lim:.1f} N·m, no-load {w0:.1f} rad/s)"
    )
    return fig


def _torque_speed_figure(r: TrackingResult):
    """Torque-speed operating points against the envelope (four quadrants)."""
    w0 = float(rbx.actuation.output_no_load_speed(r.motor))
    v = np.linspace(-1.2 * w0, 1.2 * w0, 400)
    lo, hi = (np.asarray(x) for x in rbx.actuation.torque_limits(r.motor, jnp.asarray(v)))
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for j in range(2):
        ax[j].fill_between(v, lo, hi, color="0.9", label="motor envelope")
        ax[j].plot(v, hi, "k", lw=1)
        ax[j].plot(v, lo, "k", lw=1)
        for (name, case), tr in r.trajectories.items():
            kw = dict(color=COLORS[name], ls=STYLES[case], lw=1, label=f"{name}, {case}")
            ax[j].plot(tr.qd[:, j], tr.tau[:, j], **kw)
        ax[j].set_xlabel(f"q̇{j + 1} [rad/s]")
        ax[j].set_ylabel(f"τ{j + 1} [N·m]")
        ax[j].set_title(f"joint {j + 1}: operating points (four quadrants)")
    ax[0].legend(fontsize=7)
    return fig


def figures(r: TrackingResult, run: rbx.run.Run):
    """tracking.png and torque_speed.png."""
    run.save_figure(_tracking_figure(r), "tracking.png")
    run.save_figure(_torque_speed_figure(r), "torque_speed.png")
    runs = {
        f"{n}|{case}|{k}".replace(" ", "_"): getattr(tr, k)
        for (n, case), tr in r.trajectories.items()
        for k in ("q", "qd", "tau")
    }
    run.save_fields("tracking.npz", r, "t", "q_ref", "qd_ref", **runs)
