"""2R arm tracking: computed torque vs PD + gravity compensation, with and without motor limits."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option

from ._control_common import MotorConfig, require_kind, stack_motors
from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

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
        require_kind(self.system, "planar_2r", "arm_tracking")

    @property
    def steps(self) -> int:
        n = max(self.save_every, int(round(self.duration / self.dt)))
        return n - n % self.save_every


def _system():
    from rbx.systems import planar_2r

    return rbx.actuation.with_rotor_inertia(planar_2r.system)


def run(cfg: Config, run: rbx.run.Run) -> dict:
    dtype = run.dtype
    system = _system()
    base = cfg.system.build_params()
    one = cfg.motor.build()
    motor = jax.tree.map(lambda x: jnp.full((2,), x, dtype), one)
    unlimited = motor.replace(
        stall_torque=jnp.full((2,), jnp.inf, dtype),
        no_load_speed=jnp.full((2,), jnp.inf, dtype),
        torque_limit=jnp.full((2,), jnp.inf, dtype),
        speed_limit=jnp.full((2,), jnp.inf, dtype),
    )
    params = rbx.actuation.WithRotor(base, motor)  # the rotor inertia is the same in both cases
    ref = rbx.control.sinusoidal_reference(
        offset=jnp.asarray(cfg.offset, dtype),
        amplitude=jnp.asarray(cfg.amplitude, dtype),
        frequency=jnp.asarray(cfg.frequency, dtype),
    )
    controllers = {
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
    q_r0 = np.asarray(ref(0.0)[0])
    q0 = jnp.asarray(q_r0 + np.asarray(cfg.initial_error), dtype)
    qd0 = jnp.asarray(ref(0.0)[1], dtype)
    limits = stack_motors([unlimited, motor])
    limits = jax.tree.map(lambda x: x.astype(dtype), limits)
    results = {}
    bar = run.progress(4, desc="arm tracking", unit="rollouts")
    for name, ctrl in controllers.items():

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
        for k, label in enumerate(("no limits", "torque-speed limits")):
            results[(name, label)] = jax.tree.map(lambda x, k=k: np.asarray(x[k]), tr)
        bar.update(2)
    bar.close()

    t = results[next(iter(results))].t
    q_ref, qd_ref, _ = (np.asarray(x) for x in jax.vmap(ref)(jnp.asarray(t)))
    styles = {"no limits": "-", "torque-speed limits": "--"}
    colors = {"computed torque": "tab:blue", "PD + gravity": "tab:red"}

    # ---- figure 1: tracking and errors
    fig, ax = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for j in range(2):
        ax[0, j].plot(t, q_ref[:, j], "k", lw=2.5, alpha=0.35, label="reference")
        for (name, label), tr in results.items():
            e = q_ref[:, j] - tr.q[:, j]
            kw = dict(color=colors[name], ls=styles[label], lw=1.2, label=f"{name}, {label}")
            ax[0, j].plot(t, tr.q[:, j], **kw)
            ax[1, j].semilogy(t, np.maximum(np.abs(e), 1e-12), **kw)
            ax[2, j].plot(t, tr.tau[:, j], **kw)
        ax[0, j].set_ylabel(f"q{j + 1} [rad]")
        ax[1, j].set_ylabel(f"|e{j + 1}| [rad]")
        ax[2, j].set_ylabel(f"τ{j + 1} [N·m]")
        lim = float(rbx.actuation.output_torque_limit(one))
        for s in (1, -1):
            ax[2, j].axhline(s * lim, color="k", ls=":", lw=1)
        ax[2, j].set_xlabel("t [s]")
        ax[0, j].set_title(f"joint {j + 1}")
    ax[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle(
        f"2R arm tracking a sinusoid; motors: {cfg.motor.name} "
        f"(peak {lim:.1f} N·m, no-load {float(rbx.actuation.output_no_load_speed(one)):.1f} rad/s)"
    )
    run.save_figure(fig, "tracking.png")

    # ---- figure 2: torque-speed operating points vs the envelope
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    v = np.linspace(
        -1.2 * float(rbx.actuation.output_no_load_speed(one)),
        1.2 * float(rbx.actuation.output_no_load_speed(one)),
        400,
    )
    lo, hi = (np.asarray(x) for x in rbx.actuation.torque_limits(one, jnp.asarray(v, dtype)))
    for j in range(2):
        ax[j].fill_between(v, lo, hi, color="0.9", label="motor envelope")
        ax[j].plot(v, hi, "k", lw=1)
        ax[j].plot(v, lo, "k", lw=1)
        for (name, label), tr in results.items():
            ax[j].plot(
                tr.qd[:, j],
                tr.tau[:, j],
                color=colors[name],
                ls=styles[label],
                lw=1,
                label=f"{name}, {label}",
            )
        ax[j].set_xlabel(f"q̇{j + 1} [rad/s]")
        ax[j].set_ylabel(f"τ{j + 1} [N·m]")
        ax[j].set_title(f"joint {j + 1}: operating points (four quadrants)")
    ax[0].legend(fontsize=7)
    run.save_figure(fig, "torque_speed.png")

    metrics = {}
    settle = t >= min(1.0, t[-1] / 2)
    for (name, label), tr in results.items():
        e = q_ref - tr.q
        lo_t, hi_t = (np.asarray(x) for x in rbx.actuation.torque_limits(motor, jnp.asarray(tr.qd)))
        at_limit = (np.abs(tr.tau - lo_t) < 1e-9) | (np.abs(tr.tau - hi_t) < 1e-9)
        metrics[f"{name} / {label}"] = {
            "rms_error_rad": float(np.sqrt(np.mean(e[settle] ** 2))),
            "max_error_after_1s_rad": float(np.abs(e[settle]).max()),
            "peak_torque": [float(x) for x in np.abs(tr.tau).max(axis=0)],
            "fraction_at_limit": float(at_limit.any(axis=1).mean())
            if label != "no limits"
            else 0.0,
        }
    run.save_arrays(
        "tracking.npz",
        t=t,
        q_ref=q_ref,
        qd_ref=qd_ref,
        **{
            f"{n}|{lab}|{k}".replace(" ", "_"): getattr(tr, k)
            for (n, lab), tr in results.items()
            for k in ("q", "qd", "tau")
        },
    )
    return metrics
