"""A robot from a URDF falling under gravity with joint damping/friction: the energy balance.

With Q_nc the joint damping and Coulomb friction (``rbx.robots``:
Q_nc = Eᵀ(−d ⊙ θ̇ − f ⊙ sign θ̇)), the work-energy theorem for τ = 0 reads

    E(t) + W(t) = E(0),   E = T + V,   W(t) = ∫₀ᵗ q̇ᵀ (−Q_nc(q, q̇)) dt' ≥ 0

(W the work dissipated by the joints). W is integrated alongside the state:
the system is augmented with one coordinate s whose velocity is W,
s̈ = Ẇ = −q̇ᵀQ_nc, so the same integrator stages step q, q̇ and W and the
balance residual E + W − E(0) measures the integrator alone (RK4: O(dt⁴)).
For comparison W is also formed by the trapezoid rule on the saved samples
(O((save_every·dt)²), larger: it shows what a post-hoc quadrature costs).
The dynamics is the robot's recursive forward dynamics (the ``System``'s
forward-dynamics shortcut); joint limits are not enforced (a falling arm may
pass through them).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
import rbx.viz
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._robots import load_robot, per_joint
from ._timing import first_and_second_call

DYNAMICS = ("auto", "unrolled", "looped")


@dataclasses.dataclass(frozen=True)
class Config:
    robot: str = option("ur5", doc="shipped robot (ur5, panda, double_pendulum, solo12) or URDF")
    q0: tuple[float, ...] | None = option(None, doc="initial coordinates [rad or m]; none: zeros")
    qd0: tuple[float, ...] | None = option(None, doc="initial velocities; none: zeros")
    damping: tuple[float, ...] | None = option(
        (0.5,), ge=0, doc="viscous damping, 1 value or one per moving joint; none: the file's"
    )
    friction: tuple[float, ...] | None = option(
        (0.0,), ge=0, doc="Coulomb friction [N·m], 1 value or one per moving joint; none: file's"
    )
    dt: float = option(0.001, gt=0, le=0.1, doc="integration step [s]")
    duration: float = option(3.0, gt=0, le=1e4, doc="simulated time [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="fixed-step integrator")
    save_every: int = option(1, ge=1, doc="keep every k-th step (must divide the step count)")
    dynamics: str = option(
        "looped", choices=DYNAMICS, doc="recursive forward dynamics variant (looped: fast compile)"
    )

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        robot = load_robot(self.robot)
        n, n_m = robot.n_q, len(robot.moving_joint_names)
        for key in ("q0", "qd0"):
            v = getattr(self, key)
            if v is not None and len(v) != n:
                raise ConfigError(
                    f"{key} = {list(v)}: {robot.name} has {n} coordinate(s) "
                    f"{list(robot.joint_names)}, got {len(v)} values"
                )
        for key in ("damping", "friction"):
            v = getattr(self, key)
            if v is not None:
                per_joint(v, n_m, key=key)

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt, save_every=self.save_every)


class RobotSimResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        name: robot name; joint_names; method, dt, steps, dynamics.
        sim_time_s: wall time of the first (compiling) rollout [s];
            steady_time_s: of a second, compiled one [s].
        arrays: t (S,) [s]; q, qd (S, n); kinetic, potential, energy (S,) [J];
            work (S,) W integrated with the state [J]; work_trapezoid (S,) [J];
            residual, residual_trapezoid (S,) E + W − E(0) [J].
        scale: energy exchanged, max T + range of V [J].
    """

    name: str
    joint_names: tuple
    method: str
    dt: float
    steps: int
    dynamics: str
    sim_time_s: float
    steady_time_s: float
    arrays: dict
    scale: float
    motion: rbx.viz.Motion | None = None


def robot_params(cfg: Config, robot: rr.Robot, dtype) -> rr.RobotParams:
    """The file's params with the config's damping and friction, in ``dtype``."""
    n_m = len(robot.moving_joint_names)
    p = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), robot.params)
    if cfg.damping is not None:
        p = p.replace(damping=jnp.asarray(per_joint(cfg.damping, n_m, key="damping"), dtype))
    if cfg.friction is not None:
        p = p.replace(friction=jnp.asarray(per_joint(cfg.friction, n_m, key="friction"), dtype))
    return p


@functools.lru_cache(maxsize=8)
def work_augmented_system(robot: rr.Robot, dynamics: str) -> rbx.System:
    """The robot plus a coordinate s with ṡ = W: T + ½ṡ², V, Q = (Q_nc, −q̇ᵀQ_nc).

    Its mass matrix is blockdiag(M, 1), so s̈ = −q̇ᵀQ_nc = Ẇ exactly; the
    forward dynamics is the robot's recursive one for q̈.
    """
    sys_, n = robot.system, robot.n_q

    def force(params, qa, qda):
        Q = sys_.generalized_force(params, qa[:n], qda[:n])
        return jnp.concatenate([Q, -(qda[:n] @ Q)[None]])

    def fd(params, qa, qda, tau):
        q, qd = qa[:n], qda[:n]
        qdd = rr.recursive_forward_dynamics(robot, params, q, qd, tau[:n], method=dynamics)
        power = -(qd @ sys_.generalized_force(params, q, qd))
        return jnp.concatenate([qdd, (power + tau[n])[None]])

    return rbx.System(
        kinetic_energy=lambda p, qa, qda: (
            sys_.kinetic_energy(p, qa[:n], qda[:n]) + 0.5 * qda[n] ** 2
        ),
        potential_energy=lambda p, qa: sys_.potential_energy(p, qa[:n]),
        n_q=n + 1,
        coordinate_names=(*robot.joint_names, "s (ṡ = dissipated work)"),
        generalized_force=force,
        name=f"{robot.name} + dissipated work",
        forward_dynamics=fd,
    )


@functools.lru_cache(maxsize=8)
def _energy_fn(robot: rr.Robot):
    sys_ = robot.system
    f = lambda p, q, qd: (sys_.kinetic_energy(p, q, qd), sys_.potential_energy(p, q))
    power = lambda p, q, qd: -(qd @ sys_.generalized_force(p, q, qd))
    both = lambda p, q, qd: (*f(p, q, qd), power(p, q, qd))
    return jax.jit(jax.vmap(both, in_axes=(None, 0, 0)))


def _trapezoid(t, power):
    return np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (power[1:] + power[:-1]))])


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> RobotSimResult:
    """Roll the work-augmented system out from (q0, q̇0, W = 0); energies and the balance."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log = ctx.dtype, ctx.log
    robot = load_robot(cfg.robot)
    n = robot.n_q
    params = robot_params(cfg, robot, dtype)
    system = work_augmented_system(robot, cfg.dynamics)
    q0 = np.zeros(n + 1, dtype)
    qd0 = np.zeros(n + 1, dtype)
    q0[:n] = 0.0 if cfg.q0 is None else cfg.q0
    qd0[:n] = 0.0 if cfg.qd0 is None else cfg.qd0
    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)
    if log:
        log(f"{robot.name}: {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s ({cfg.dynamics})")
    tr, first, steady = first_and_second_call(lambda: rbx.simulate(system, params, q0, qd0, **kw))
    q, qd = np.asarray(tr.q[:, :n]), np.asarray(tr.qd[:, :n])
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        raise ConfigError(
            f"dt = {cfg.dt}: the {robot.name} rollout diverged (non-finite state); reduce dt "
            "(an explicit integrator needs dt well below the joints' damping time J/b)"
        )
    T, V, P = (np.asarray(x) for x in _energy_fn(robot)(params, jnp.asarray(q), jnp.asarray(qd)))
    t, E, W = np.asarray(tr.t), T + V, np.asarray(tr.qd[:, n])
    W_trap = _trapezoid(t, P)
    arrays = dict(
        t=t,
        q=q,
        qd=qd,
        kinetic=T,
        potential=V,
        energy=E,
        work=W,
        work_trapezoid=W_trap,
        residual=E + W - E[0],
        residual_trapezoid=E + W_trap - E[0],
    )
    return RobotSimResult(
        name=robot.name,
        joint_names=robot.joint_names,
        method=cfg.method,
        dt=cfg.dt,
        steps=cfg.steps,
        dynamics=cfg.dynamics,
        sim_time_s=first,
        steady_time_s=steady,
        arrays=arrays,
        scale=float(np.max(T) + np.ptp(V)) or 1.0,
        motion=rbx.viz.robot_motion(robot, t, q),
    )


def summarize(r: RobotSimResult) -> dict:
    """Energy balance max |E + W − E(0)| (absolute, relative to the energy exchanged), times."""
    a = r.arrays
    res, res_tr = np.max(np.abs(a["residual"])), np.max(np.abs(a["residual_trapezoid"]))
    return {
        "robot": r.name,
        "steps": r.steps,
        "dynamics": r.dynamics,
        "simulate_wall_time_s": r.sim_time_s,
        "simulate_steady_state_s": r.steady_time_s,
        "steps_per_s_steady": r.steps / r.steady_time_s,
        "energy_initial_J": float(a["energy"][0]),
        "energy_final_J": float(a["energy"][-1]),
        "work_dissipated_J": float(a["work"][-1]),
        "energy_scale_J": r.scale,
        "balance_residual_max_J": float(res),
        "balance_residual_relative": float(res / r.scale),
        "balance_residual_trapezoid_max_J": float(res_tr),
        "balance_residual_trapezoid_relative": float(res_tr / r.scale),
        "final_q": a["q"][-1].tolist(),
    }


def _energy_figure(r: RobotSimResult):
    a, t = r.arrays, r.arrays["t"]
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, layout="constrained")
    ax = axes[0]
    ax.plot(t, a["energy"], label="E = T + V")
    ax.plot(t, a["work"], label="W, dissipated work")
    ax.plot(t, a["energy"] + a["work"], "k--", lw=1.2, label="E + W")
    ax.plot(t, a["kinetic"], lw=0.8, alpha=0.7, label="T")
    ax.set_ylabel("energy [J]")
    ax.legend(loc="best", fontsize=8.5)
    ax.set_title(f"{r.name}: energy balance E(t) + W(t) = E(0) ({r.method}, dt = {r.dt:g} s)")
    ax = axes[1]
    floor = np.finfo(float).tiny
    for key, lab in (("residual", "W integrated with the state"), ("residual_trapezoid", None)):
        lab = lab or "W by the trapezoid rule on the saved samples"
        ax.semilogy(t[1:], np.maximum(np.abs(a[key][1:]), floor), lw=0.9, label=lab)
    ax.set_ylabel("|E + W − E(0)| [J]")
    ax.set_xlabel("time [s]")
    rel = np.max(np.abs(a["residual"])) / r.scale
    ax.set_title(
        f"balance residual; max / energy exchanged ({r.scale:.3g} J) = {rel:.1e}", fontsize=10
    )
    ax.legend(loc="lower right", fontsize=8.5)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def _joints_figure(r: RobotSimResult):
    a = r.arrays
    fig, axes = plt.subplots(2, 1, figsize=(9.5, 6), sharex=True, layout="constrained")
    for i, nm in enumerate(r.joint_names):
        axes[0].plot(a["t"], a["q"][:, i], label=nm)
        axes[1].plot(a["t"], a["qd"][:, i], label=nm)
    axes[0].set_ylabel("q [rad or m]")
    axes[1].set_ylabel("q̇ [rad/s or m/s]")
    axes[1].set_xlabel("time [s]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)
    axes[0].set_title(f"{r.name} falling under gravity: joint coordinates")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def figures(r: RobotSimResult, run: rbx.run.Run):
    """energy_balance.png (E, W, E + W; residual on a log axis) and joint_angles.png."""
    run.save_figure(_energy_figure(r), "energy_balance.png")
    run.save_figure(_joints_figure(r), "joint_angles.png")
    run.save_arrays("trajectory.npz", **r.arrays)
    run.save_motion(r.motion)
