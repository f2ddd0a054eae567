"""Swing-up of the identified DFKI pendulum by iLQR, DDP and collocation; TVLQR + LQR closed loop.

The design model is the identified pendulum with smooth Coulomb friction
(F_c tanh(θ̇/v_s)); the closed loop runs on the same parameters with exact
Coulomb friction sign(θ̇) and the AK80-6 torque–speed envelope, the input
also clipped to the operating limit |τ| ≤ u_max. The controller follows the
iLQR trajectory with TVLQR until the horizon T, then LQR about the upright;
the designs keep |u| ≤ margin · u_max so that the feedback has authority left
(a design at the limit throughout, margin 1, failed on the true plant).
Success: inside the upright box (|θ − π| mod 2π < tol_angle and |θ̇| <
tol_velocity) during the whole final dwell. The robustness map repeats the
closed loop for parameters drawn from a Gaussian around the identified
values, for the nominal design and for a robust design: iLQR of the
feed-forward on the mean cost of the nominal model and of an ensemble of
plants that track it under the nominal TVLQR gains (the feedback inside the
robust problem), the plants spanning ±2σ of the parameter Gaussian along the
direction to which the tracking cost is most sensitive (its gradient in the
parameters, by autodiff through the design model's closed loop).
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

import rbx
from rbx import control
from rbx.run import option, step_count
from rbx.systems import pendulum

from ._plotting import plt

# Measured by benchmarks/precision.py against float64 (configs/trajopt_pendulum.toml).
FLOAT32_CAVEAT = (
    "float32 iLQR stops at KKT residual 2.1 (1e-5 in float64) "
    "and the collocation defect is 10x larger"
)


@dataclasses.dataclass(frozen=True)
class Config:
    inertia: float = option(0.19, gt=0, doc="identified J about the pivot [kg·m²]")
    first_moment: float = option(0.383, gt=0, doc="identified m·l [kg·m]")
    length: float = option(0.5, gt=0, doc="l, which only splits m·l into m and l [m]")
    damping: float = option(0.006, ge=0, doc="identified viscous b [N·m·s/rad]")
    coulomb: float = option(0.164, ge=0, doc="identified Coulomb F_c [N·m]")
    coulomb_scale: float = option(0.05, gt=0, doc="v_s of the design model's tanh [rad/s]")
    std: tuple[float, float, float, float] = option(
        (0.0105, 0.016, 0.003, 0.037), ge=0, doc="std of (J, m·l, b, F_c) for the ensemble"
    )
    torque_limit: float = option(1.5, gt=0, doc="operating limit u_max [N·m]")
    design_margin: float = option(
        0.75, gt=0, le=1, doc="designs use |u| ≤ margin · u_max, leaving authority to TVLQR"
    )
    dt: float = option(0.02, gt=0, doc="control period h of the designs [s]")
    horizon: float = option(4.0, gt=0, doc="swing-up horizon T [s]")
    q_weights: tuple[float, float] = option((1.0, 0.1), ge=0, doc="running (θ, θ̇) weights")
    r_weight: float = option(0.1, gt=0, doc="running input weight")
    qf_weights: tuple[float, float] = option((100.0, 10.0), ge=0, doc="terminal weights")
    tv_q: tuple[float, float] = option((10.0, 1.0), gt=0, doc="TVLQR / LQR state weights")
    tv_r: float = option(1.0, gt=0, doc="TVLQR / LQR input weight")
    sim_dt: float = option(0.002, gt=0, doc="closed-loop RK4 step [s]")
    dwell: float = option(2.0, gt=0, doc="success: final time inside the upright box [s]")
    tol_angle: float = option(0.1, gt=0, doc="upright box half-width in θ [rad]")
    tol_velocity: float = option(0.5, gt=0, doc="upright box half-width in θ̇ [rad/s]")
    samples: int = option(200, ge=1, doc="parameter samples of the robustness map")
    ensemble: int = option(5, ge=1, doc="plants in the robust design's ensemble")
    ensemble_spread: float = option(
        2.0, ge=0, doc="the ensemble spans ±spread·σ along the most sensitive direction"
    )
    sample_seed: int = option(0, ge=0, doc="seed of the parameter samples")

    def __post_init__(self):
        step_count(self.horizon, self.dt, keys=("horizon", "dt"))

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.horizon, self.dt, keys=("horizon", "dt"))


def design_params(cfg: Config, theta=None) -> pendulum.Params:
    """Pendulum params from θ = (J, m·l, b, F_c) (default the identified values)."""
    J, ml, b, fc = (
        (cfg.inertia, cfg.first_moment, cfg.damping, cfg.coulomb) if theta is None else theta
    )
    return pendulum.Params(
        mass=ml / cfg.length,
        length=cfg.length,
        inertia=J,
        damping=b,
        coulomb_friction=fc,
        coulomb_velocity_scale=cfg.coulomb_scale,
    )


def sample_theta(cfg: Config, count: int, seed: int) -> np.ndarray:
    """(count, 4) samples of (J, m·l, b, F_c) ~ N(identified, diag(std²)), clipped at ≥ 0."""
    mean = np.array([cfg.inertia, cfg.first_moment, cfg.damping, cfg.coulomb])
    rng = np.random.default_rng(seed)
    return np.maximum(mean + rng.normal(size=(count, 4)) * np.asarray(cfg.std), 0.0)


def costs(cfg: Config):
    xr = jnp.array([jnp.pi, 0.0])
    h = cfg.dt
    running = control.quadratic_cost(
        Q=jnp.asarray(cfg.q_weights) * h, R=jnp.array([cfg.r_weight]) * h, x_ref=xr
    )
    rate = control.quadratic_cost(
        Q=jnp.asarray(cfg.q_weights), R=jnp.array([cfg.r_weight]), x_ref=xr
    )
    terminal = control.terminal_quadratic_cost(Q=jnp.asarray(cfg.qf_weights), x_ref=xr)
    return running, rate, terminal


def _tvlqr_then_lqr(design, h, T, K_top, umax, motor, params, state, t):
    """τ: TVLQR along the design for t < T (:func:`rbx.control.tvlqr_feedback`: input of
    period k = ⌊t/h⌋, reference state interpolated between the knots), then LQR at the
    top; clipped to ±u_max and to the motor's envelope at the current speed."""
    x = jnp.concatenate([state.q, state.qd])
    u_tv = control.tvlqr_feedback(design, t, x, dt=h)
    err = jnp.concatenate([rbx.core.wrap_angle(state.q - jnp.pi), state.qd])
    u = jnp.where(t < T, u_tv, -K_top @ err)
    u = jnp.clip(u, -umax, umax)
    lo, hi = rbx.actuation.torque_limits(motor, state.qd)
    return jnp.clip(u, lo, hi)


def _tracking_ensemble_map(nominal, members, K, umax, z, u):
    """Discrete map of z = (k, x̄, x⁽¹⁾, …, x⁽ᴹ⁾): the nominal model x̄ under the
    feed-forward u, each member i under TVLQR, u⁽ⁱ⁾ = clip(u − K_k (x⁽ⁱ⁾ − x̄), ±u_max)."""
    k = jnp.clip(jnp.round(z[0]).astype(int), 0, K.shape[0] - 1)
    xbar, X = z[1:3], z[3:].reshape(-1, 2)
    ui = jnp.clip(u[0] - (X - xbar) @ K[k][0], -umax, umax)
    F, params, B, dt = members.func, *members.args
    size = X.shape[0]
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (size,)) if jnp.ndim(a) == 0 else a, params)
    step = lambda p, x, v: F.base(p, B, dt, x, v[None])
    Xn = jax.vmap(step)(params, X, ui)
    return jnp.concatenate([z[:1] + 1.0, nominal(xbar, u), Xn.reshape(-1)])


def _mean_running(running, z, u):
    return jnp.mean(jax.vmap(lambda x: running(x, u))(z[1:].reshape(-1, 2)))


def _mean_terminal(terminal, z):
    return jnp.mean(jax.vmap(terminal)(z[1:].reshape(-1, 2)))


def _tracking_problem(cfg: Config, design: control.TVLQR, thetas):
    """(map, running, terminal, z₀) of the nominal model and the plants θ⁽ⁱ⁾ under TVLQR."""
    running, _, terminal = costs(cfg)
    F = control.rk4_dynamics(pendulum.system, design_params(cfg), dt=cfg.dt)
    batch = design_params(cfg, tuple(thetas[:, i] for i in range(4)))
    Fe = control.ensemble_rk4_dynamics(pendulum.system, batch, dt=cfg.dt)
    G = Partial(_tracking_ensemble_map, F, Fe, design.K, cfg.torque_limit)
    z0 = jnp.zeros(3 + 2 * thetas.shape[0])
    return G, Partial(_mean_running, running), Partial(_mean_terminal, terminal), z0


def sensitive_ensemble(cfg: Config, design: control.TVLQR) -> np.ndarray:
    """(M, 4) plants θ̄ + s·c·σ⊙d, s ∈ linspace(−1, 1, M) (s = 1 for M = 1), c =
    ``ensemble_spread``, along the direction d = σ⊙g/‖σ⊙g‖ of steepest ascent, in units
    of σ, of the tracking cost of the design, g = σ⊙∂J_TVLQR/∂θ at θ̄ (autodiff through
    the design model's closed loop, the plant under TVLQR about the nominal model).

    The design model and the parameter Gaussian alone define it, not the evaluation samples.
    """
    mean = jnp.array([cfg.inertia, cfg.first_moment, cfg.damping, cfg.coulomb])
    std = jnp.asarray(cfg.std)

    def cost(theta):
        G, l, lf, z0 = _tracking_problem(cfg, design, theta[None])
        Z = control.open_loop_rollout(G, z0, design.U)
        return control.trajectory_cost(l, lf, Z, design.U)

    g = std * jax.grad(cost)(mean)
    if not bool(jnp.linalg.norm(g) > 0):
        raise ValueError(f"the tracking cost's parameter gradient is {g}: no sensitive direction")
    d = std * g / jnp.linalg.norm(g)
    s = (np.linspace(-1.0, 1.0, cfg.ensemble) if cfg.ensemble > 1 else np.ones(1))[:, None]
    return np.maximum(np.asarray(mean + s * cfg.ensemble_spread * d), 0.0)


def robust_design(cfg: Config, nominal: control.Solution, *, log=print):
    """iLQR of the feed-forward on the mean cost of the nominal model and of the plants of
    :func:`sensitive_ensemble`, each tracking the nominal model under the nominal design's
    TVLQR gains (so the feedback is part of the robust problem). Returns (Solution on z, θ)."""
    F = control.rk4_dynamics(pendulum.system, design_params(cfg), dt=cfg.dt)
    design = tvlqr_design(cfg, F, nominal.X, nominal.U)
    thetas = sensitive_ensemble(cfg, design)
    G, l, lf, z0 = _tracking_problem(cfg, design, jnp.asarray(thetas))
    u = cfg.design_margin * cfg.torque_limit
    sol = control.ilqr(G, l, lf, z0, nominal.U, lower=-u, upper=u, max_iterations=400)
    log(f"robust ensemble (J, m·l, b, F_c): {np.round(thetas, 4).tolist()}")
    return sol, thetas


def tvlqr_design(cfg: Config, F, X, U) -> control.TVLQR:
    Q, R = jnp.asarray(cfg.tv_q), jnp.array([cfg.tv_r])
    return control.tvlqr(F, X, U, Q, R, Q)


class ClosedLoop(NamedTuple):
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    success: np.ndarray


def closed_loop(cfg: Config, design: control.TVLQR, theta_batch: np.ndarray) -> ClosedLoop:
    """Closed loops on the true plants θ (exact Coulomb friction, motor envelope), vmapped."""
    nominal = design_params(cfg)
    top = control.lqr_design(
        pendulum.system,
        nominal,
        q_eq=jnp.array([jnp.pi]),
        Q=jnp.asarray(cfg.tv_q),
        R=jnp.array([cfg.tv_r]),
    )
    ctrl = Partial(
        _tvlqr_then_lqr,
        design,
        cfg.dt,
        cfg.horizon,
        top.K,
        cfg.torque_limit,
        rbx.actuation.ak80_6(),
    )
    steps = int(round((cfg.horizon + cfg.dwell + 1.0) / cfg.sim_dt))

    def one(theta):
        p = design_params(cfg, theta).replace(coulomb_velocity_scale=0.0)
        return rbx.simulate(
            pendulum.system,
            p,
            jnp.zeros(1),
            jnp.zeros(1),
            dt=cfg.sim_dt,
            steps=steps,
            controller=ctrl,
            save_every=5,
        )

    tr = jax.jit(jax.vmap(one))(jnp.asarray(theta_batch))
    t, q, qd, tau = (np.asarray(a) for a in (tr.t[0], tr.q[..., 0], tr.qd[..., 0], tr.tau[..., 0]))
    err = np.abs(np.asarray(rbx.core.wrap_angle(jnp.asarray(q) - np.pi)))
    inside = (err < cfg.tol_angle) & (np.abs(qd) < cfg.tol_velocity)
    last = t >= t[-1] - cfg.dwell
    return ClosedLoop(t, q, qd, tau, np.all(inside[:, last], axis=1))


class Designs(NamedTuple):
    ilqr: control.Solution
    ddp: control.Solution
    collocation: control.Collocation
    robust: control.Solution
    ensemble: np.ndarray
    times: dict
    kkt: dict


def _timed(fn, *args, **kw):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kw))
    return out, time.perf_counter() - t


def optimise(cfg: Config, log=print) -> Designs:
    running, rate, terminal = costs(cfg)
    p = design_params(cfg)
    F = control.rk4_dynamics(pendulum.system, p, dt=cfg.dt)
    x0, U0, u = jnp.zeros(2), jnp.zeros((cfg.steps, 1)), cfg.design_margin * cfg.torque_limit
    box = dict(lower=-u, upper=u, max_iterations=400)
    times, kkt = {}, {}
    sols = {}
    for name, solver in (("ilqr", control.ilqr), ("ddp", control.ddp)):
        sols[name], times[name] = _timed(solver, F, running, terminal, x0, U0, **box)
        g = control.control_gradient(F, running, terminal, x0, sols[name].U)
        kkt[name] = float(
            jnp.max(jnp.abs(control.kkt_residual(sols[name].U, g, lower=-u, upper=u)))
        )
        log(
            f"{name}: J = {float(sols[name].cost):.4f}, {int(sols[name].iterations)} "
            f"iterations, {times[name]:.1f} s (incl. compile), KKT residual {kkt[name]:.1e}"
        )
    N = cfg.steps
    guess = jnp.linspace(x0, jnp.array([jnp.pi, 0.0]), N + 1)
    col, times["collocation"] = _timed(
        control.collocate,
        control.state_derivative(pendulum.system, p),
        rate,
        terminal,
        x0,
        guess,
        jnp.zeros((N + 1, 1)),
        T=cfg.horizon,
        u_bounds=(-u, u),
    )
    log(
        f"collocation: J = {float(col.cost):.4f}, defect {float(col.defect):.1e}, "
        f"{times['collocation']:.1f} s"
    )
    (robust, ens), times["robust"] = _timed(robust_design, cfg, sols["ilqr"], log=log)
    log(
        f"robust (nominal + {cfg.ensemble} tracking plants): mean J = {float(robust.cost):.4f}, "
        f"{int(robust.iterations)} iterations, {times['robust']:.1f} s"
    )
    return Designs(sols["ilqr"], sols["ddp"], col, robust, ens, times, kkt)


class TrajoptPendulumResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        designs: the iLQR, DDP, collocation and robust solutions.
        nominal: the closed loop on the identified plant (batch of one).
        thetas: (S, 4) sampled (J, m·l, b, F_c).
        map_nominal, map_robust: closed loops of the two designs on the samples.
        config: the config it was computed from (the figures read its grid and limits).
    """

    designs: Designs
    nominal: ClosedLoop
    thetas: np.ndarray
    map_nominal: ClosedLoop
    map_robust: ClosedLoop
    config: Config | None = None


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> TrajoptPendulumResult:
    ctx = rbx.run.Context() if ctx is None else ctx
    log = ctx.log
    d = optimise(cfg, log)
    F = control.rk4_dynamics(pendulum.system, design_params(cfg), dt=cfg.dt)
    nominal_design = tvlqr_design(cfg, F, d.ilqr.X, d.ilqr.U)
    robust = tvlqr_design(cfg, F, d.robust.X[:, 1:3], d.robust.U)
    ident = np.array([[cfg.inertia, cfg.first_moment, cfg.damping, cfg.coulomb]])
    nominal = closed_loop(cfg, nominal_design, ident)
    thetas = sample_theta(cfg, cfg.samples, cfg.sample_seed)
    map_nominal = closed_loop(cfg, nominal_design, thetas)
    map_robust = closed_loop(cfg, robust, thetas)
    log(
        f"closed loop on the identified plant: success {bool(nominal.success[0])}; "
        f"over {cfg.samples} samples: nominal design {map_nominal.success.mean():.3f}, "
        f"robust design {map_robust.success.mean():.3f}"
    )
    return TrajoptPendulumResult(d, nominal, thetas, map_nominal, map_robust, cfg)


def summarize(r: TrajoptPendulumResult) -> dict:
    d = r.designs
    out = {}
    for name, s in (("ilqr", d.ilqr), ("ddp", d.ddp), ("robust", d.robust)):
        out[name] = {
            "cost": float(s.cost),
            "iterations": int(s.iterations),
            "converged": bool(s.converged),
            "time_s_incl_compile": d.times[name],
            "peak_torque": float(jnp.max(jnp.abs(s.U))),
        }
        if name in d.kkt:
            out[name]["kkt_residual"] = d.kkt[name]
    out["robust"]["ensemble_J_ml_b_Fc"] = np.asarray(d.ensemble).tolist()
    c = d.collocation
    out["collocation"] = {
        "cost": float(c.cost),
        "defect": float(c.defect),
        "bound_violation": float(c.bound_violation),
        "outer_iterations": int(c.outer_iterations),
        "stationarity": float(c.stationarity),
        "converged": bool(c.converged),
        "time_s_incl_compile": d.times["collocation"],
        "relative_cost_difference_to_ilqr": float((c.cost - d.ilqr.cost) / d.ilqr.cost),
    }
    out["closed_loop_success"] = bool(r.nominal.success[0])
    out["closed_loop_peak_torque"] = float(np.max(np.abs(r.nominal.tau)))
    out["success_fraction_nominal_design"] = float(r.map_nominal.success.mean())
    out["success_fraction_robust_design"] = float(r.map_robust.success.mean())
    return out


def _designs_figure(r: TrajoptPendulumResult, cfg: Config):
    d = r.designs
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    tk = cfg.dt * np.arange(cfg.steps + 1)
    for name, s, ls in (("iLQR", d.ilqr, "-"), ("DDP", d.ddp, "--")):
        ax[0].plot(tk, s.X[:, 0], ls, label=f"{name} (J = {float(s.cost):.3f})")
        ax[1].step(tk[:-1], s.U[:, 0], ls, where="post", label=name)
    c = d.collocation
    ax[0].plot(c.t, c.X[:, 0], ":", label=f"Hermite–Simpson (J = {float(c.cost):.3f})")
    ax[1].plot(c.t, c.U[:, 0], ":", label="Hermite–Simpson")
    for s in (1, -1):
        ax[1].axhline(s * cfg.torque_limit, color="k", lw=0.8, ls="--")
    ax[0].axhline(np.pi, color="k", lw=0.8, ls=":")
    ax[0].set_ylabel("θ [rad]")
    ax[1].set_ylabel("τ [N·m] (limit dashed)")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Swing-up of the identified pendulum, |τ| ≤ u_max")
    return fig


def _closed_loop_figure(r: TrajoptPendulumResult, cfg: Config):
    n = r.nominal
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(n.t, n.q[0], label="θ")
    ax[0].plot(n.t, n.tau[0], label="τ applied")
    for s in (1, -1):
        ax[0].axhline(s * cfg.torque_limit, color="k", lw=0.8, ls="--")
    ax[0].axvline(cfg.horizon, color="tab:green", lw=0.8, label="TVLQR → LQR")
    ax[0].axhline(np.pi, color="k", lw=0.8, ls=":")
    ax[0].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Closed loop: exact Coulomb friction, AK80-6 envelope")
    ax[1].plot(r.designs.ilqr.X[:, 0], r.designs.ilqr.X[:, 1], label="iLQR design")
    ax[1].plot(n.q[0], n.qd[0], "--", label="closed loop")
    ax[1].set_xlabel("θ [rad]")
    ax[1].set_ylabel("θ̇ [rad/s]")
    ax[1].legend(fontsize=8)
    ax[1].set_title("Phase plot")
    return fig


def _robustness_figure(r: TrajoptPendulumResult):
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for a, m, name in ((ax[0], r.map_nominal, "nominal"), (ax[1], r.map_robust, "robust")):
        ok = m.success
        a.scatter(r.thetas[ok, 1], r.thetas[ok, 3], s=12, c="tab:green", label="success")
        a.scatter(
            r.thetas[~ok, 1], r.thetas[~ok, 3], s=12, c="tab:red", marker="x", label="failure"
        )
        a.set_xlabel("m·l [kg·m]")
        a.set_title(f"{name} design: {ok.mean():.1%} of {ok.size} samples")
        a.legend(fontsize=8)
    ax[0].set_ylabel("F_c [N·m]")
    return fig


def figures(r: TrajoptPendulumResult, run: rbx.run.Run):
    """trajopt_designs.png, closed_loop.png, robustness_map.png and trajopt_pendulum.npz."""
    cfg = r.config
    run.save_figure(_designs_figure(r, cfg), "trajopt_designs.png")
    run.save_figure(_closed_loop_figure(r, cfg), "closed_loop.png")
    run.save_figure(_robustness_figure(r), "robustness_map.png")
    d = r.designs
    run.save_arrays(
        "trajopt_pendulum.npz",
        ilqr_X=d.ilqr.X,
        ilqr_U=d.ilqr.U,
        ddp_U=d.ddp.U,
        collocation_X=d.collocation.X,
        collocation_U=d.collocation.U,
        robust_U=d.robust.U,
        robust_ensemble=d.ensemble,
        thetas=r.thetas,
        success_nominal=r.map_nominal.success,
        success_robust=r.map_robust.success,
    )
