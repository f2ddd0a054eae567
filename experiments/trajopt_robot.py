"""Minimum-effort rest-to-rest motion of a URDF arm (the UR5) under joint and torque limits.

Problem, with x = (q, q̇) ∈ ℝ¹², u = τ ∈ ℝ⁶ and the step h = T/N:

    min_U  Σ_k ½ h Σ_i (u_k,i / ū_i)²                       (effort, ū the URDF efforts)
    s.t.   x_{k+1} = F(x_k, u_k)   (zero-order hold, s RK4 steps of the recursive dynamics)
           |u_k,i| ≤ u_max,i,  q_lo ≤ q_k ≤ q_hi,  |q̇_k| ≤ q̇_max,
           x_0 = (q_a, 0),  x_N = (q_b, 0).

Solver: iLQR with box torque limits (:func:`rbx.control.ilqr`, the limits exact
through its box QP). The state limits enter as an exterior penalty
½ h w Σ (max(0, q − q_hi)² + max(0, q_lo − q)²) (and the same on q̇) and the
final state as ½ w_f |x_N − x_b|²; w and w_f grow by ``penalty_growth`` over
``rounds`` warm-started solves (continuation), so the violation falls like
1/w while every solve reuses one compiled iLQR (the weights are traced). The
first solve starts from the torques of the minimum-jerk motion q_a → q_b
(:func:`minimum_jerk_guess`); every round runs until iLQR converges
(``iterations`` is only a limit) and the result's ``converged`` says whether
all of them did: a round cut off at its limit leaves an iterate that depends
on the path of the iterations, hence on rounding.
Collocation with state bounds (:func:`rbx.control.collocate`) would treat the
joint limits as hard constraints, but its augmented-Lagrangian / L-BFGS
program on the 6-DoF recursive dynamics took 26 min to compile on a loaded
2-core CPU (iLQR: 40 s); iLQR differentiates the dynamics once per iteration
(``jax.jacfwd`` of F, whose RK4 stages and substeps are ``lax.scan`` loops, so the
dynamics appear once in the compiled graph). With one RK4 step per h = 0.05 s the
open-loop flow of designed torques drifts tenths of a radian from the design by the end
(the error grows about ×1.4 per step on this unstable motion); 4 substeps bring it
to ~6e-4.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

import rbx
from rbx import control, viz
from rbx import robots as rr
from rbx.run import ConfigError, option

from ._plotting import plt

DATA = Path(__file__).resolve().parents[1] / "data" / "robots"
_RK4_A = (0.0, 0.5, 0.5, 1.0)  # stage offsets of classical RK4
_RK4_B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)  # its weights


@dataclasses.dataclass(frozen=True)
class Config:
    urdf: str = option("ur5/ur5_robot.urdf", doc="robot file under data/robots/")
    link: str = option("tool0", doc="end-effector link of the path figure")
    q_start: tuple[float, ...] = option(
        (0.0, -1.6, 1.6, -1.6, -1.6, 0.0), doc="q_a, the initial configuration [rad]"
    )
    q_goal: tuple[float, ...] = option(
        (1.6, -1.0, 0.6, -1.2, -1.6, 1.0), doc="q_b, the final configuration [rad]"
    )
    q_lower: tuple[float, ...] = option(
        (-6.3, -6.3, 0.0, -6.3, -6.3, -6.3), doc="position lower limits, tightening the URDF's"
    )
    q_upper: tuple[float, ...] = option(
        (6.3, 6.3, 2.5, 6.3, 6.3, 6.3), doc="position upper limits, tightening the URDF's"
    )
    torque_scale: float = option(0.33, gt=0, le=1, doc="u_max = scale · URDF effort")
    duration: float = option(1.5, gt=0, doc="T [s], the fixed motion time")
    steps: int = option(30, ge=2, doc="N control steps (h = T/N)")
    substeps: int = option(4, ge=1, doc="RK4 steps per control step (accuracy of F)")
    iterations: int = option(1000, ge=1, doc="iLQR iterations per continuation round (limit)")
    rounds: int = option(4, ge=1, doc="continuation rounds of the penalty weights")
    penalty: float = option(1e3, gt=0, doc="initial state-limit weight w [1/(rad² s)]")
    final_weight: float = option(1e3, gt=0, doc="initial final-state weight w_f")
    penalty_growth: float = option(10.0, ge=1, doc="w and w_f multiply by this each round")

    def __post_init__(self):
        for key in ("q_start", "q_goal", "q_lower", "q_upper"):
            if len(getattr(self, key)) != 6:
                raise ConfigError(f"{key} = {list(getattr(self, key))}: need 6 joint values")
        if np.any(np.asarray(self.q_lower) >= np.asarray(self.q_upper)):
            raise ConfigError(f"q_lower = {list(self.q_lower)}: must be below q_upper")
        for key in ("q_start", "q_goal"):
            q = np.asarray(getattr(self, key))
            if np.any(q < np.asarray(self.q_lower)) or np.any(q > np.asarray(self.q_upper)):
                raise ConfigError(f"{key} = {list(getattr(self, key))}: outside [q_lower, q_upper]")


@dataclasses.dataclass(frozen=True)
class _RobotRK4:
    """F(x, u): s RK4 steps of h/s of the recursive forward dynamics, u held.

    The stages and the substeps are ``lax.scan`` loops, so the dynamics appear once in
    the compiled graph (compile time of the 6-DoF recursive dynamics dominates).
    """

    robot: rr.Robot
    substeps: int

    def __call__(self, params, dt, x, u):
        n = self.robot.n_q
        h = dt / self.substeps
        ab = jnp.asarray([_RK4_A, _RK4_B], x.dtype).T

        def f(y):
            qdd = rr.recursive_forward_dynamics(self.robot, params, y[:n], y[n:], u)
            return jnp.concatenate([y[n:], qdd])

        def rk4(y, _):
            def stage(carry, c):
                k, acc = carry
                k = f(y + c[0] * h * k)
                return (k, acc + c[1] * k), None

            zero = jnp.zeros_like(y)
            (_, acc), _ = jax.lax.scan(stage, (zero, zero), ab)
            return y + h * acc, None

        return jax.lax.scan(rk4, x, None, self.substeps)[0]


def _running(R, lo, hi, w, h, x, u):
    excess = jnp.maximum(x - hi, 0.0) ** 2 + jnp.maximum(lo - x, 0.0) ** 2
    return 0.5 * h * (u @ R @ u) + 0.5 * h * w * jnp.sum(excess)


def _terminal(x_goal, w, x):
    return 0.5 * w * jnp.sum((x - x_goal) ** 2)


class Problem(NamedTuple):
    robot: rr.Robot
    dynamics: Partial
    R: jnp.ndarray  # (6, 6) effort weight diag(1/ū²)
    x_start: np.ndarray  # (12,)
    x_goal: np.ndarray  # (12,)
    x_lower: np.ndarray  # (12,) position and velocity limits
    x_upper: np.ndarray
    u_max: np.ndarray  # (6,)
    h: float


def problem(cfg: Config) -> Problem:
    robot = rr.load_urdf(DATA / cfg.urdf)
    lim = robot.limits
    if robot.n_q != 6:
        raise ConfigError(f"urdf = {cfg.urdf!r}: needs 6 coordinates, has {robot.n_q}")
    qlo = np.maximum(lim.lower, cfg.q_lower)
    qhi = np.minimum(lim.upper, cfg.q_upper)
    h = cfg.duration / cfg.steps
    F = Partial(_RobotRK4(robot, cfg.substeps), robot.params, jnp.asarray(h))
    zero = np.zeros(6)
    return Problem(
        robot,
        F,
        jnp.diag(1.0 / jnp.asarray(lim.effort) ** 2),
        np.concatenate([cfg.q_start, zero]),
        np.concatenate([cfg.q_goal, zero]),
        np.concatenate([qlo, -lim.velocity]),
        np.concatenate([qhi, lim.velocity]),
        cfg.torque_scale * np.asarray(lim.effort),
        h,
    )


def _costs(pb: Problem, w, wf):
    running = Partial(_running, pb.R, pb.x_lower, pb.x_upper, jnp.asarray(w), jnp.asarray(pb.h))
    return running, Partial(_terminal, jnp.asarray(pb.x_goal), jnp.asarray(wf))


def effort(pb: Problem, U) -> float:
    """The objective without penalties, Σ_k ½ h Σ_i (u_k,i / ū_i)²."""
    return float(0.5 * pb.h * np.einsum("ki,ij,kj->", U, np.asarray(pb.R), U))


def minimum_jerk_guess(pb: Problem, steps: int, duration: float) -> np.ndarray:
    """U⁰, (N, 6): the torques of the rest-to-rest minimum-jerk motion q_a → q_b, clipped.

    q(t) = q_a + (q_b − q_a) σ(t/T), σ(s) = 10s³ − 15s⁴ + 6s⁵, and u_k the inverse
    dynamics ID(q, q̇, q̈) at the step's midpoint t = (k + ½) h.
    """
    s = (np.arange(steps) + 0.5) / steps
    d = pb.x_goal[:6] - pb.x_start[:6]
    sig = 10 * s**3 - 15 * s**4 + 6 * s**5
    dsig = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    ddsig = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    q, qd, qdd = (jnp.asarray(c[:, None] * d) for c in (sig, dsig, ddsig))
    q = q + jnp.asarray(pb.x_start[:6])
    tau = jax.vmap(lambda *a: rr.rnea(pb.robot, pb.robot.params, *a))(q, qd, qdd)
    return np.clip(np.asarray(tau), -pb.u_max, pb.u_max)


def _motion(pb: Problem, cfg: Config, t: np.ndarray, X: np.ndarray) -> viz.Motion:
    """Before and after: the optimal motion over the knots t, and the minimum-jerk path
    q_a + (q_b − q_a) σ(t/T) whose torques were the initial guess (limits ignored)."""
    s = t / cfg.duration
    sig = 10 * s**3 - 15 * s**4 + 6 * s**5
    n = pb.robot.n_q
    guess = pb.x_start[:n] + sig[:, None] * (pb.x_goal[:n] - pb.x_start[:n])
    labels = ("optimal", "minimum-jerk guess (limits ignored)")
    q = np.stack([X[:, :n], guess])
    return viz.robot_motion(pb.robot, t, q, labels=labels, marked=cfg.link)


class TrajoptRobotResult(NamedTuple):
    """What :func:`compute` returns (N steps, n = 6 joints)."""

    t: np.ndarray  # (N+1,) knot times [s]
    X: np.ndarray  # (N+1, 12) states
    U: np.ndarray  # (N, 6) torques [N·m]
    x_goal: np.ndarray  # (12,)
    x_lower: np.ndarray  # (12,)
    x_upper: np.ndarray  # (12,)
    u_max: np.ndarray  # (6,)
    ee_path: np.ndarray  # (N+1, 3) end-effector positions [m]
    effort: float  # the objective at the solution
    history: list  # per round: weights, cost, violation, final error, iterations, converged
    kkt: float | None  # max |projected gradient| of the last round's problem; None: not computed
    newton_step: float  # max |k|, the last backward pass's box-QP step [N·m]
    compile_s: float
    solve_s: float
    converged: bool  # every round's iLQR converged
    motion: viz.Motion | None = None  # the solution's links over the knots


def limit_violation(X, U, x_lower, x_upper, u_max) -> dict:
    """Largest excess over each limit: position [rad], velocity [rad/s], torque [N·m]."""
    ex = np.maximum(np.maximum(X - x_upper, x_lower - X), 0.0)
    return {
        "position": float(ex[:, :6].max()),
        "velocity": float(ex[:, 6:].max()),
        "torque": float(np.maximum(np.abs(U) - u_max, 0.0).max()),
    }


def weights(cfg: Config, r: int) -> tuple[float, float]:
    """(w, w_f) of continuation round r: the initial weights times ``penalty_growth``^r."""
    return cfg.penalty * cfg.penalty_growth**r, cfg.final_weight * cfg.penalty_growth**r


@functools.lru_cache(maxsize=2)
def compiled_solver(cfg: Config, compiler_options: tuple = ()):
    """(problem, compiled ``(x0, U0, w, w_f) -> Solution``, compile seconds) for ``cfg``.

    One iLQR program serves every round (the weights are traced); it is kept per config
    (and compile options) so that a second caller (a test restarting a round) does not
    compile it again. ``compiler_options``: XLA options of this compile as (name, value)
    pairs, e.g. ``(("xla_backend_optimization_level", 2),)``; empty: the process's own.
    """
    pb = problem(cfg)
    solve = jax.jit(
        lambda x0, U0, w, wf: control.ilqr(
            pb.dynamics,
            *_costs(pb, w, wf),
            x0,
            U0,
            lower=-pb.u_max,
            upper=pb.u_max,
            max_iterations=cfg.iterations,
        )
    )
    x0, U = jnp.asarray(pb.x_start), jnp.zeros((cfg.steps, 6))
    t = time.perf_counter()
    compiled = solve.lower(x0, U, 1.0, 1.0).compile(dict(compiler_options) or None)
    return pb, compiled, time.perf_counter() - t


def _solve_rounds(cfg: Config, log, kkt: bool, compiler_options: tuple):
    pb, compiled, compile_s = compiled_solver(cfg, compiler_options)
    x0 = jnp.asarray(pb.x_start)
    U = jnp.asarray(minimum_jerk_guess(pb, cfg.steps, cfg.duration))
    history = []
    t = time.perf_counter()
    for r in range(cfg.rounds):
        w, wf = weights(cfg, r)
        sol = jax.block_until_ready(compiled(x0, U, w, wf))
        U, X = sol.U, np.asarray(sol.X)
        v = limit_violation(X, np.asarray(U), pb.x_lower, pb.x_upper, pb.u_max)
        err = float(np.max(np.abs(X[-1] - pb.x_goal)))
        history.append(
            dict(
                penalty=w,
                final_weight=wf,
                effort=effort(pb, np.asarray(U)),
                final_error=err,
                iterations=int(sol.iterations),
                converged=bool(sol.converged),
                **{f"violation_{k}": x for k, x in v.items()},
            )
        )
        log(
            f"round {r}: w = {w:.0e}, effort {history[-1]['effort']:.4f}, final error "
            f"{err:.1e}, violation {max(v.values()):.1e}, {int(sol.iterations)} iterations, "
            + ("converged" if sol.converged else "NOT converged")
        )
    solve_s = time.perf_counter() - t
    if not kkt:
        return pb, sol, history, None, compile_s, solve_s
    g = control.control_gradient(pb.dynamics, *_costs(pb, w, wf), x0, U)
    res = float(jnp.max(jnp.abs(control.kkt_residual(U, g, lower=-pb.u_max, upper=pb.u_max))))
    if not np.isfinite(res):
        raise FloatingPointError(
            f"the reverse-mode gradient of the last round's cost is not finite (max "
            f"|projected gradient| = {res}) at the returned torques"
        )
    return pb, sol, history, res, compile_s, solve_s


def compute(
    cfg: Config,
    ctx: rbx.run.Context | None = None,
    *,
    kkt: bool = True,
    compiler_options: tuple = (),
) -> TrajoptRobotResult:
    """Solve the rounds; ``kkt``: also the projected gradient by reverse mode (one more
    compile; ``kkt`` is None in the result when it is not computed); ``compiler_options``
    as in :func:`compiled_solver`."""
    ctx = rbx.run.Context() if ctx is None else ctx
    log = ctx.log
    pb, sol, history, kkt, compile_s, solve_s = _solve_rounds(cfg, log, kkt, compiler_options)
    X, U = np.asarray(sol.X), np.asarray(sol.U)
    ee = jax.vmap(lambda q: rr.link_pose(pb.robot, pb.robot.params, q, cfg.link)[:3, 3])(
        jnp.asarray(X[:, :6])
    )
    kkt_text = "not computed" if kkt is None else f"{kkt:.1e}"
    log(f"compile {compile_s:.1f} s, {cfg.rounds} solves {solve_s:.1f} s, KKT {kkt_text}")
    return TrajoptRobotResult(
        pb.h * np.arange(cfg.steps + 1),
        X,
        U,
        pb.x_goal,
        pb.x_lower,
        pb.x_upper,
        pb.u_max,
        np.asarray(ee),
        effort(pb, U),
        history,
        kkt,
        float(jnp.max(jnp.abs(sol.k))),
        compile_s,
        solve_s,
        all(h["converged"] for h in history),
        _motion(pb, cfg, pb.h * np.arange(cfg.steps + 1), X),
    )


def summarize(r: TrajoptRobotResult) -> dict:
    """Effort, limit violations, final error, KKT residual and timings."""
    v = limit_violation(r.X, r.U, r.x_lower, r.x_upper, r.u_max)
    active = np.abs(r.U) >= (1.0 - 1e-6) * r.u_max  # at the bound to 1e-6 relative
    return {
        "effort": r.effort,
        "max_violation": v,
        "final_error_position": float(np.max(np.abs(r.X[-1, :6] - r.x_goal[:6]))),
        "final_error_velocity": float(np.max(np.abs(r.X[-1, 6:]))),
        "kkt_residual": r.kkt,
        "newton_step": r.newton_step,
        "torque_limit_active_steps": int(active.any(axis=1).sum()),
        "position_limit_margin_min": float(
            np.min(np.minimum(r.X[:, :6] - r.x_lower[:6], r.x_upper[:6] - r.X[:, :6]))
        ),
        "converged": r.converged,
        "compile_s": r.compile_s,
        "solve_s": r.solve_s,
        "rounds": r.history,
    }


def _joints_figure(r: TrajoptRobotResult):
    fig, ax = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for i, a in enumerate(ax.ravel()):
        a.plot(r.t, r.X[:, i], color="tab:blue")
        a.axhline(r.x_goal[i], color="tab:green", lw=0.8, ls=":", label="q_b")
        for b in (r.x_lower[i], r.x_upper[i]):
            if abs(b) < 2 * np.pi - 1e-3:  # only the limits tighter than ±2π are drawn
                a.axhline(b, color="k", ls="--", lw=0.8)
        a.set_title(f"joint {i + 1}", fontsize=9)
        a.set_ylabel("q [rad]")
    for a in ax[1]:
        a.set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Joint angles (limits dashed where tighter than ±2π)")
    return fig


def _torques_figure(r: TrajoptRobotResult):
    fig, ax = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for i, a in enumerate(ax.ravel()):
        a.stairs(r.U[:, i], r.t, color="tab:red", baseline=None)
        for s in (1, -1):
            a.axhline(s * r.u_max[i], color="k", ls="--", lw=0.8)
        a.set_title(f"joint {i + 1}", fontsize=9)
        a.set_ylabel("τ [N·m]")
    for a in ax[1]:
        a.set_xlabel("t [s]")
    fig.suptitle("Torques (zero-order hold) against ±u_max (dashed)")
    return fig


def _path_figure(r: TrajoptRobotResult):
    fig = plt.figure(figsize=(6, 5.5))
    a = fig.add_subplot(projection="3d")
    p = r.ee_path
    a.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", marker=".", ms=3)
    a.scatter(*p[0], color="tab:green", s=40, label="start")
    a.scatter(*p[-1], color="tab:red", s=40, label="goal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_zlabel("z [m]")
    a.legend(fontsize=8)
    a.set_title("End-effector path")
    return fig


def figures(r: TrajoptRobotResult, run: rbx.run.Run):
    """joints.png, torques.png and ee_path.png."""
    run.save_figure(_joints_figure(r), "joints.png")
    run.save_figure(_torques_figure(r), "torques.png")
    run.save_figure(_path_figure(r), "ee_path.png")
    run.save_arrays("trajopt_robot.npz", t=r.t, X=r.X, U=r.U, ee_path=r.ee_path)
    run.save_motion(r.motion)
