"""Acrobot (joint 2 driven) and pendubot (joint 1 driven) swing-up of the 2R arm.

For each initial state of a grid around the hanging configuration, iLQR
(vmapped over the grid, warm-started from the nominal solution, then
``neighbour_passes`` times re-solved from the cheapest neighbouring design,
keeping the better) designs a torque-limited swing-up; TVLQR follows it
(reference state interpolated between the knots) to the horizon T, then a
discrete LQR about the upright (the TVLQR recursion on the fixed upright,
whose first gain is the infinite-horizon gain) holds it; the TVLQR's final
cost is that LQR's cost-to-go, so its gains blend into the LQR's at T (with
Q_f = Q the switch saturated the input and the acrobot fell). Success: inside
the upright box (each |q_i − q_i*| < tol_angle mod 2π, |q̇_i| < tol_velocity)
during the whole final dwell of the closed-loop simulation (RK4 at sim_dt).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

import rbx
from rbx import control
from rbx.run import option, step_count
from rbx.systems import planar_2r

from ._plotting import plt

UP = np.array([np.pi / 2, 0.0, 0.0, 0.0])  # angles from +x, gravity −y
DOWN = np.array([-np.pi / 2, 0.0, 0.0, 0.0])
ACTUATION = {"acrobot": np.array([[0.0], [1.0]]), "pendubot": np.array([[1.0], [0.0]])}

# Measured by benchmarks/precision.py against float64 (configs/trajopt_acrobot.toml and
# configs/trajopt_pendubot.toml, 25 starts each), with the knot-reference TVLQR and
# without the neighbour pass; the figures of the current controller are not measured.
FLOAT32_CAVEAT = (
    "float32 changes which grid starts swing up and which iLQR designs converge "
    "(with the knot-reference TVLQR: success 0.72 vs 0.68 acrobot, 0.32 vs 0.36 pendubot)"
)


@dataclasses.dataclass(frozen=True)
class Config:
    variant: str = option("acrobot", choices=tuple(ACTUATION), doc="which joint is driven")
    damping: float = option(0.01, ge=0, doc="viscous damping of both joints [N·m·s/rad]")
    torque_limit: float = option(6.0, gt=0, doc="|u| ≤ u_max on the driven joint [N·m]")
    design_margin: float = option(
        1.0, gt=0, le=1, doc="designs use |u| ≤ margin · u_max, leaving authority to TVLQR"
    )
    dt: float = option(0.02, gt=0, doc="control period h [s]")
    horizon: float = option(6.0, gt=0, doc="swing-up horizon T [s]")
    iterations: int = option(400, ge=1, doc="iLQR iteration limit")
    neighbour_passes: int = option(
        1, ge=0, doc="re-solves of the grid, each start from its best neighbour's design"
    )
    q_weights: tuple[float, float, float, float] = option(
        (1.0, 1.0, 0.05, 0.05), ge=0, doc="running state weights"
    )
    r_weight: float = option(0.05, gt=0, doc="running input weight")
    qf_weights: tuple[float, float, float, float] = option(
        (200.0, 200.0, 20.0, 20.0), ge=0, doc="terminal weights"
    )
    tv_q: tuple[float, float, float, float] = option(
        (10.0, 10.0, 1.0, 1.0), gt=0, doc="TVLQR / LQR state weights"
    )
    tv_r: float = option(1.0, gt=0, doc="TVLQR / LQR input weight")
    grid: int = option(5, ge=1, doc="initial states per axis of the success map")
    spread: float = option(0.3, ge=0, doc="half-width of the grid in q1 and q2 [rad]")
    sim_dt: float = option(0.005, gt=0, doc="closed-loop RK4 step [s]")
    dwell: float = option(2.0, gt=0, doc="success: final time inside the upright box [s]")
    tol_angle: float = option(0.1, gt=0, doc="upright box half-width in angles [rad]")
    tol_velocity: float = option(0.5, gt=0, doc="upright box half-width in velocities [rad/s]")

    def __post_init__(self):
        step_count(self.horizon, self.dt, keys=("horizon", "dt"))

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.horizon, self.dt, keys=("horizon", "dt"))


def _controller(design, h, T, K_top, umax, B, params, state, t):
    """TVLQR along the design (reference state interpolated between knots) until T, then LQR."""
    x = jnp.concatenate([state.q, state.qd])
    err = jnp.concatenate([rbx.core.wrap_angle(state.q - UP[:2]), state.qd])
    u = jnp.where(t < T, control.tvlqr_feedback(design, t, x, dt=h), -K_top @ err)
    return B @ jnp.clip(u, -umax, umax)


class TrajoptArmResult(NamedTuple):
    """What :func:`compute` returns: the designs, the closed loops and their success.

    G = grid² initial states, N = horizon / dt design steps, T closed-loop samples.
    """

    variant: str  # "acrobot" | "pendubot"
    torque_limit: float  # u_max [N·m]
    horizon: float  # T [s], where TVLQR hands over to LQR
    spread: float  # half-width of the initial-state grid [rad]
    grid: int  # initial states per axis
    x0: np.ndarray  # (G, 4) initial states
    X: np.ndarray  # (G, N+1, 4) designs
    U: np.ndarray  # (G, N, 1)
    converged: np.ndarray  # (G,)
    t: np.ndarray  # closed-loop times
    q: np.ndarray  # (G, T, 2)
    tau: np.ndarray  # (G, T, 2)
    success: np.ndarray  # (G,)


def _problem(cfg: Config):
    p = planar_2r.Params(damping=(cfg.damping, cfg.damping))
    B = jnp.asarray(ACTUATION[cfg.variant])
    F = control.rk4_dynamics(planar_2r.system, p, dt=cfg.dt, actuation=B)
    h = cfg.dt
    l = control.quadratic_cost(
        Q=jnp.asarray(cfg.q_weights) * h, R=jnp.array([cfg.r_weight]) * h, x_ref=UP
    )
    lf = control.terminal_quadratic_cost(Q=jnp.asarray(cfg.qf_weights), x_ref=UP)
    return p, B, F, l, lf


def initial_states(cfg: Config) -> np.ndarray:
    g = np.linspace(-cfg.spread, cfg.spread, cfg.grid)
    Q1, Q2 = np.meshgrid(g, g, indexing="ij")
    x0 = np.tile(DOWN, (Q1.size, 1))
    x0[:, 0] += Q1.ravel()
    x0[:, 1] += Q2.ravel()
    return x0


def _from_best_neighbour(cfg: Config, batch, x0, sols):
    """Re-solve each start warm-started from the cheapest design among its grid neighbours
    (8-neighbourhood, itself excluded); keep whichever of the two designs costs less.

    iLQR from one shared warm start lands in different local minima across the
    grid; a neighbour's better swing-up is a good initial guess for its
    neighbours. Returns the merged solutions and how many starts improved."""
    g = cfg.grid
    cost = np.asarray(sols.cost).reshape(g, g)
    src = np.empty(g * g, int)
    for i in range(g):
        for j in range(g):
            best, best_cost = i * g + j, np.inf
            for a in range(max(i - 1, 0), min(i + 2, g)):
                for b in range(max(j - 1, 0), min(j + 2, g)):
                    if (a, b) != (i, j) and cost[a, b] < best_cost:
                        best, best_cost = a * g + b, cost[a, b]
            src[i * g + j] = best
    new = batch(jnp.asarray(x0), sols.U[src])
    better = np.asarray(new.cost < sols.cost)
    pick = lambda a, b: jnp.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
    return jax.tree.map(pick, new, sols), int(better.sum())


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> TrajoptArmResult:
    ctx = rbx.run.Context() if ctx is None else ctx
    log = ctx.log
    p, B, F, l, lf = _problem(cfg)
    u, ud = cfg.torque_limit, cfg.design_margin * cfg.torque_limit
    Q, R = jnp.asarray(cfg.tv_q), jnp.array([cfg.tv_r])
    solve = lambda x0, U0: control.ilqr(
        F, l, lf, x0, U0, lower=-ud, upper=ud, max_iterations=cfg.iterations
    )
    nominal = jax.jit(solve)(
        jnp.asarray(DOWN) + jnp.array([1e-3, 0, 0, 0]), jnp.zeros((cfg.steps, 1))
    )
    log(
        f"{cfg.variant}: nominal J = {float(nominal.cost):.3f}, {int(nominal.iterations)} "
        f"iterations, final state {np.round(np.asarray(nominal.X[-1]), 4)}"
    )
    x0 = initial_states(cfg)
    sols = jax.jit(jax.vmap(solve, (0, None)))(jnp.asarray(x0), nominal.U)
    batch = jax.jit(jax.vmap(solve))
    for p_ in range(cfg.neighbour_passes):
        sols, better = _from_best_neighbour(cfg, batch, x0, sols)
        log(f"{cfg.variant}: pass {p_ + 1} from the best neighbour improved {better} starts")
    top = control.tvlqr(F, jnp.tile(jnp.asarray(UP), (401, 1)), jnp.zeros((400, 1)), Q, R, Q)
    sim_steps = int(round((cfg.horizon + cfg.dwell + 1.0) / cfg.sim_dt))

    def closed(X, U, x_init):
        d = control.tvlqr(F, X, U, Q, R, top.P[0])  # ends in the LQR's cost-to-go
        ctrl = Partial(_controller, d, cfg.dt, cfg.horizon, top.K[0], u, B)
        return rbx.simulate(
            planar_2r.system,
            p,
            x_init[:2],
            x_init[2:],
            dt=cfg.sim_dt,
            steps=sim_steps,
            controller=ctrl,
            save_every=4,
        )

    tr = jax.jit(jax.vmap(closed))(sols.X, sols.U, jnp.asarray(x0))
    t, q, qd = np.asarray(tr.t[0]), np.asarray(tr.q), np.asarray(tr.qd)
    err = np.abs(np.asarray(rbx.core.wrap_angle(jnp.asarray(q) - UP[:2])))
    inside = np.all(err < cfg.tol_angle, axis=-1) & np.all(np.abs(qd) < cfg.tol_velocity, -1)
    success = np.all(inside[:, t >= t[-1] - cfg.dwell], axis=1)
    log(f"{cfg.variant}: success over {len(x0)} initial states {success.mean():.3f}")
    return TrajoptArmResult(
        cfg.variant,
        cfg.torque_limit,
        cfg.horizon,
        cfg.spread,
        cfg.grid,
        x0,
        np.asarray(sols.X),
        np.asarray(sols.U),
        np.asarray(sols.converged),
        t,
        q,
        np.asarray(tr.tau),
        success,
    )


def summarize(r: TrajoptArmResult) -> dict:
    """Success fraction over the grid, at the centre, iLQR convergence and peak input."""
    centre = len(r.x0) // 2
    return {
        "variant": r.variant,
        "success_fraction": float(r.success.mean()),
        "nominal_start_success": bool(r.success[centre]),
        "ilqr_converged_fraction": float(r.converged.mean()),
        "peak_input": float(np.max(np.abs(r.U))),
        "torque_limit": r.torque_limit,
    }


def _trajectory_figure(r: TrajoptArmResult):
    c = len(r.x0) // 2
    j = 1 if r.variant == "acrobot" else 0
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    ax[0].plot(r.t, r.q[c, :, 0], label="q1")
    ax[0].plot(r.t, r.q[c, :, 1], label="q2")
    ax[0].axvline(r.horizon, color="tab:green", lw=0.8, label="TVLQR → LQR")
    ax[0].axhline(UP[0], color="k", lw=0.8, ls=":")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("angle [rad]")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"{r.variant}: closed loop from the hanging state")
    ax[1].plot(r.t, r.tau[c, :, j], label=f"τ{j + 1}")
    for s in (1, -1):
        ax[1].axhline(s * r.torque_limit, color="k", ls="--", lw=0.8)
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("τ [N·m] (limit dashed)")
    ax[2].plot(r.X[c, :, 0], r.X[c, :, 2], label="iLQR design")
    ax[2].set_xlabel("q1 [rad]")
    ax[2].set_ylabel("q̇1 [rad/s]")
    ax[2].set_title("Phase plot (joint 1)")
    return fig


def _map_figure(r: TrajoptArmResult):
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    g = np.linspace(-r.spread, r.spread, r.grid)
    ax.imshow(
        r.success.reshape(r.grid, r.grid).T.astype(float),
        origin="lower",
        extent=[g[0], g[-1], g[0], g[-1]],
        cmap="RdYlGn",
        vmin=0,
        vmax=1,
    )
    ax.set_xlabel("q1 − q1,down [rad]")
    ax.set_ylabel("q2 [rad]")
    ax.set_title(f"{r.variant}: success {r.success.mean():.0%} (green)")
    return fig


def figures(r: TrajoptArmResult, run: rbx.run.Run):
    """<variant>_trajectory.png (centre start) and <variant>_success_map.png (the grid)."""
    run.save_figure(_trajectory_figure(r), f"{r.variant}_trajectory.png")
    run.save_figure(_map_figure(r), f"{r.variant}_success_map.png")
    run.save_arrays(f"trajopt_{r.variant}.npz", x0=r.x0, X=r.X, U=r.U, success=r.success)
