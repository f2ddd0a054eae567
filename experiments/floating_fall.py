"""A floating-base robot falling freely with its joints under PD: the momentum balance.

With no contact, the only external force on a floating robot is gravity, so its
centroidal momentum h_G = (P, L_G) (Orin & Goswami; ``rbx.robots.centroidal_momentum``)
obeys

    Ṗ = m g,   L̇_G = 0

whatever its joints do: the joint torques are internal. The joints here hold the
initial posture by PD, τ_j = −k_p (q_j − q_j,0) − k_d q̇_j (the base is unactuated), so
the limbs swing while the centre of mass follows the parabola c(t) = c₀ + ċ₀ t + ½ g t².
The residuals P(t) − P(0) − m g t and L_G(t) − L_G(0) measure the integrator and the
floating-base dynamics together (RK4 on SE(3) × ℝⁿ).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
import rbx.viz
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._robots import check_joint_values, load_robot
from ._timing import first_and_second_call


@dataclasses.dataclass(frozen=True)
class Config:
    robot: str = option("solo12", doc="shipped robot (solo12, ur5, panda, …) or a URDF path")
    base_height: float = option(0.5, doc="initial height of the base origin [m]")
    base_twist: tuple[float, ...] = option(
        (0.2, 0.0, 1.0, 0.5, -0.3, 0.8),
        length=6,
        doc="initial base velocity (ν, ω), base frame [m/s, rad/s]",
    )
    q0: tuple[float, ...] | None = option(None, doc="initial joint coordinates; none: zeros")
    qd0: tuple[float, ...] | None = option(None, doc="initial joint rates; none: zeros")
    kp: float = option(2.0, ge=0, doc="PD stiffness on every joint [N·m/rad]")
    kd: float = option(0.02, ge=0, doc="PD damping on every joint [N·m·s/rad]")
    dt: float = option(0.001, gt=0, le=0.1, doc="integration step [s]")
    duration: float = option(1.0, gt=0, le=1e3, doc="simulated time [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="fixed-step integrator")
    save_every: int = option(10, ge=1, doc="keep every k-th step (must divide the step count)")

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        robot = load_robot(self.robot, floating_base=True)
        for key in ("q0", "qd0"):
            check_joint_values(robot, key, getattr(self, key))

    @property
    def steps(self) -> int:
        return step_count(self.duration, self.dt, save_every=self.save_every)


class FallResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        name, joint_names, method, dt, steps, mass [kg], gravity [m/s²]; first_call_s,
            steady_s [s].
        arrays: t (S,); q (S, n_q); v (S, n_v); momentum (S, 6) h_G; com (S, 3) [m];
            linear_residual (S, 3) P − P₀ − m g t; angular_residual (S, 3) L_G − L_G,0.
    """

    name: str
    joint_names: tuple
    method: str
    dt: float
    steps: int
    mass: float
    gravity: tuple
    first_call_s: float
    steady_s: float
    arrays: dict
    motion: rbx.viz.Motion | None = None


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> FallResult:
    """Roll the robot out under gravity with the PD hold; momentum and centre of mass."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype = ctx.dtype
    robot = load_robot(cfg.robot, floating_base=True)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), robot.params)
    n = robot.n_joints
    joints0 = np.zeros(n) if cfg.q0 is None else np.asarray(cfg.q0, float)
    q0 = np.concatenate([[0.0, 0.0, cfg.base_height, 0.0, 0.0, 0.0, 1.0], joints0]).astype(dtype)
    rates0 = np.zeros(n) if cfg.qd0 is None else np.asarray(cfg.qd0, float)
    v0 = np.concatenate([cfg.base_twist, rates0]).astype(dtype)
    hold = jnp.asarray(joints0, dtype)
    kp, kd = cfg.kp, cfg.kd

    def pd(params, state, t):
        tau = -kp * (state.q[7:] - hold) - kd * state.qd[6:]
        return jnp.concatenate([jnp.zeros(6, tau.dtype), tau])

    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)
    if ctx.log:
        ctx.log(f"{robot.name} (floating): {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s")
    tr, first, steady = first_and_second_call(
        lambda: rbx.simulate(robot.system, params, q0, v0, controller=pd, **kw)
    )
    if not np.all(np.isfinite(np.asarray(tr.qd))):
        raise ConfigError(
            f"dt = {cfg.dt}: the rollout diverged (non-finite state); reduce dt or the PD gains"
        )
    both = jax.jit(
        jax.vmap(
            lambda q, v: (
                rr.centroidal_momentum(robot, params, q, v),
                rr.center_of_mass(robot, params, q),
            )
        )
    )
    H, c = (np.asarray(x) for x in both(tr.q, tr.qd))
    t = np.asarray(tr.t)
    m = float(rr.total_mass(robot, params))
    g = np.asarray(params.gravity, float)
    arrays = dict(
        t=t,
        q=np.asarray(tr.q),
        v=np.asarray(tr.qd),
        momentum=H,
        com=c,
        linear_residual=H[:, :3] - H[0, :3] - m * t[:, None] * g,
        angular_residual=H[:, 3:] - H[0, 3:],
    )
    return FallResult(
        robot.name,
        robot.joint_names,
        cfg.method,
        cfg.dt,
        cfg.steps,
        m,
        tuple(g.tolist()),
        first,
        steady,
        arrays,
        rbx.viz.robot_motion(robot, t, arrays["q"]),
    )


def summarize(r: FallResult) -> dict:
    """Momentum-balance residuals, the centre of mass's fall, times."""
    a = r.arrays
    scale = float(np.max(np.abs(a["momentum"])))
    return {
        "robot": r.name,
        "steps": r.steps,
        "total_mass_kg": r.mass,
        "simulate_first_call_s": r.first_call_s,
        "simulate_steady_state_s": r.steady_s,
        "momentum_scale": scale,
        "linear_momentum_residual_max": float(np.max(np.abs(a["linear_residual"]))),
        "angular_momentum_residual_max": float(np.max(np.abs(a["angular_residual"]))),
        "com_drop_m": float(a["com"][0, 2] - a["com"][-1, 2]),
    }


def _momentum_figure(r: FallResult):
    a, t = r.arrays, r.arrays["t"]
    floor = np.finfo(float).tiny
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    ax = axes[0]
    ax.plot(t, a["com"][:, 2], label="centre of mass height c_z")
    c0, cd0 = a["com"][0], a["momentum"][0, :3] / r.mass
    gz = r.gravity[2]
    ax.plot(t, c0[2] + cd0[2] * t + 0.5 * gz * t**2, "k--", lw=1, label="c₀ + ċ₀ t + ½ g t²")
    ax.set_ylabel("height [m]")
    ax.set_title(f"{r.name} falling freely, joints under PD")
    ax.legend(fontsize=9)
    ax = axes[1]
    ax.semilogy(
        t[1:], np.maximum(np.abs(a["linear_residual"][1:]).max(1), floor), label="‖P − P₀ − m g t‖∞"
    )
    ax.semilogy(
        t[1:], np.maximum(np.abs(a["angular_residual"][1:]).max(1), floor), label="‖L_G − L_G,0‖∞"
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("momentum residual")
    ax.legend(fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def _joints_figure(r: FallResult):
    a = r.arrays
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    for i, nm in enumerate(r.joint_names):
        ax.plot(a["t"], a["q"][:, 7 + i], lw=0.9, label=nm)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint coordinate [rad or m]")
    ax.set_title("joints held by PD while the base tumbles")
    if r.joint_names:
        fig.legend(fontsize=7, loc="outside right upper", frameon=False)
    ax.grid(alpha=0.3)
    return fig


def figures(r: FallResult, run: rbx.run.Run):
    """momentum_balance.png (c_z against the parabola; residuals on a log axis) and joints.png."""
    run.save_figure(_momentum_figure(r), "momentum_balance.png")
    run.save_figure(_joints_figure(r), "joints.png")
    run.save_arrays("trajectory.npz", **r.arrays)
    run.save_motion(r.motion)
