"""Lyapunov/LaSalle sweep: V̇ ≤ 0 along trajectories, almost-global convergence, counterexamples.

V = ½Jθ̇² + mgl(1 − cos θ) is the pendulum's energy measured from its
hanging minimum q* (computed, :func:`rbx.analysis.stable_equilibrium`); the
barrier is the upright's energy (:func:`rbx.analysis.energy_barrier`). With
viscous damping and Coulomb friction V̇ = −bθ̇² − F_c θ̇ σ(θ̇) ≤ 0, so a start
whose V falls below the barrier is trapped in one well and converges to that
well's equilibrium set (with Coulomb friction F_c the set |mgl sin θ| ≤ F_c,
so V may stay above ε). A torque offset τ₀ moves the equilibria and makes V̇
sign-indefinite; such configs are rejected.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.colors import ListedColormap, Normalize

import rbx
from rbx.run import ConfigError, option, step_count
from rbx.systems import pendulum

from ._plotting import PI, pi_ticks, plt
from ._systems import SystemConfig

# Measured by benchmarks/precision.py against float64 (pendulum_lyapunov_sweep).
FLOAT32_CAVEAT = (
    "float32 V along trajectories rises by up to 1.9e-6 J per step from rounding (0 to 5e-16 J "
    "in float64) and the rate check against the analytic V̇ sits at 1.5e-5 W (3e-14 W)"
)

BUILTIN_CANDIDATES = ("energy", "kinetic", "quadratic")


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="[system]: the pendulum")
    damping: tuple[float, ...] = option((0.2, 0.5, 1.0), gt=0, doc="viscous b [N·m·s/rad]")
    q_range_pi: tuple[float, float] = option((-1.0, 1.0), doc="θ range in units of π")
    qd_range: tuple[float, float] = option((-7.0, 7.0), doc="θ̇ range [rad/s]")
    grid: tuple[int, int] = option((151, 121), ge=2, doc="initial-state grid (θ, θ̇)")
    dt: float = option(0.02, gt=0, doc="integration step [s]")
    duration: float = option(40.0, gt=0, doc="horizon [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="integrator")
    converged_energy: float = option(
        1e-3, gt=0, lt=1, doc="converged when V < this fraction of the barrier 2mgl"
    )
    rate_tolerance: float = option(
        1e-9, gt=0, doc="V̇ ≤ tol·(mgl·max|θ̇|) counts as satisfied (round-off)"
    )
    samples: int = option(6, ge=1, doc="sample trajectories in the V(t) figure")
    candidates: tuple[str, ...] = option(
        BUILTIN_CANDIDATES,
        doc="candidate V to test: energy, kinetic, quadratic, or 'module:function' V(params,q,qd)",
    )
    candidate_grid: tuple[int, int] = option((121, 97), ge=2, doc="grid for the V̇ > 0 search")
    ascent_steps: int = option(100, ge=0, doc="gradient-ascent steps refining counterexamples")
    max_candidates: int = option(256, ge=1, doc="samples refined by gradient ascent")
    upright_probe_radius: float = option(
        0.05, gt=0, lt=1, doc="radius of the ring of starts around [π, 0] [rad, rad/s]"
    )
    chunk_size: int = option(65536, ge=1, doc="rollouts per compiled chunk")

    def __post_init__(self):
        step_count(self.duration, self.dt)
        if self.system.kind != "pendulum":
            raise ConfigError(
                f"system.kind = {self.system.kind!r}: lyapunov_sweep supports the pendulum"
            )
        tau0 = self.system.params["torque_offset"]
        if tau0 != 0.0:
            raise ConfigError(
                f"system.params.torque_offset = {tau0}: lyapunov_sweep needs τ₀ = 0 (a torque "
                "offset moves the equilibria to m g l sin θ = −τ₀ and makes V̇ of the energy "
                "sign-indefinite)"
            )
        if self.system.params["gravity"] == 0.0:
            raise ConfigError("system.params.gravity = 0: the sweep needs g > 0 (no barrier)")
        for c in self.candidates:
            if c not in BUILTIN_CANDIDATES and ":" not in c:
                raise ConfigError(
                    f"candidates: {c!r} is neither one of {list(BUILTIN_CANDIDATES)} "
                    "nor 'module:function'"
                )

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt)


def pendulum_energy(params, q, qd):
    """V = ½ J θ̇² + m g l (1 − cos θ) [J] (written out, not the engine's)."""
    J = pendulum.inertia(params)
    return 0.5 * J * jnp.sum(qd**2) + params.mass * params.gravity * params.length * jnp.sum(
        1 - jnp.cos(q)
    )


def analytic_rate(params, q, qd):
    """V̇ = θ̇ Q_nc = −b θ̇² − F_c θ̇ σ(θ̇) − τ₀ θ̇ for the pendulum's energy [W]."""
    v = qd[0]
    fc = params.coulomb_friction
    s = params.coulomb_velocity_scale
    sigma = jnp.where(s > 0, jnp.tanh(v / jnp.where(s > 0, s, 1.0)), jnp.sign(v))
    return -params.damping * v**2 - fc * v * sigma - params.torque_offset * v


def _candidate(name: str, system, base, q_min):
    if name == "energy":
        return pendulum_energy
    if name == "kinetic":
        return lambda params, q, qd: rbx.kinetic_energy(system, params, q, qd)
    if name == "quadratic":
        q_min = jnp.asarray(q_min)
        H = jax.hessian(lambda q: system.potential_energy(base, q))(q_min)

        def quadratic(params, q, qd):
            dq = q - q_min
            return rbx.kinetic_energy(system, params, q, qd) + 0.5 * dq @ H @ dq

        return quadratic
    mod, _, fn = name.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"candidates: cannot import {name!r}: {e}") from e


def stable_manifold(system, params, saddle, *, duration, dt, window):
    """Both branches of the stable manifold of a saddle, by integrating backwards in time.

    Reversing time maps (q, q̇) to (q, v = −q̇) and the system to the same
    Lagrangian with generalized force Q(q, −v) (damping becomes negative), so
    the forward integrators apply. Starts δ = 1e-6 along the stable
    eigenvector of the linearisation.
    """
    n = system.n_q
    Q = system.generalized_force
    reverse = system.replace(generalized_force=lambda p, q, v: Q(p, q, -v))
    saddle = jnp.asarray(saddle)

    def f(x):
        return jnp.concatenate(
            [x[n:], rbx.forward_dynamics(system, params, x[:n], x[n:], jnp.zeros(n, x.dtype))]
        )

    A = np.asarray(jax.jacfwd(f)(jnp.concatenate([saddle, jnp.zeros(n, saddle.dtype)])))
    w, vecs = np.linalg.eig(A)
    e = np.real(vecs[:, np.argmin(np.real(w))])
    branches = []
    steps = max(1, round(duration / dt))
    for sgn in (1.0, -1.0):
        x0 = np.concatenate([np.asarray(saddle), np.zeros(n)]) + sgn * 1e-6 * e
        tr = rbx.simulate(reverse, params, x0[:n], -x0[n:], dt=dt, steps=steps)
        q, qd = np.asarray(tr.q[:, 0]), -np.asarray(tr.qd[:, 0])
        inside = (np.abs(qd) <= window[1] * 1.2) & (np.abs(q - float(saddle[0])) < 4 * PI)
        stop = int(np.argmin(inside)) if not inside.all() else len(q)
        branches.append((q[: stop + 1], qd[: stop + 1]))
    return branches


# ------------------------------------------------------------------ result


class Samples(NamedTuple):
    """V(t) and V̇ along sample trajectories at the middle damping ``b``."""

    b: float
    idx: np.ndarray
    t: np.ndarray
    V: np.ndarray
    vdot: np.ndarray
    vdot_analytic: np.ndarray


class Candidate(NamedTuple):
    """Counterexample search for one candidate V on the candidate grid."""

    counterexamples: rbx.analysis.Counterexamples
    vdot: np.ndarray


class LyapunovResult(NamedTuple):
    """What :func:`compute` returns (P damping values, B grid starts).

    Attributes:
        q0, qd0: (B, 1) starts; damping (P,); J, mgl; q_min (1,) stable
            equilibrium; barrier: upright energy above q_min [J] (= 2mgl);
            eps: convergence threshold [J]; rate_tol: V̇ tolerance [W].
        V0: (B,) initial V; V_final (P, B); carry: the sweep's reductions;
            q_final, qd_final (P, B, 1); converged (V_final < barrier),
            reached (V_final < eps); t_conv: first time V < eps (nan: never).
        probe: (still near upright, converging to hanging, starts).
        manifolds: per damping, the upright's stable-manifold branches.
        samples: V(t) along a few trajectories; candidates: name → search.
    """

    cfg: Config
    q0: np.ndarray
    qd0: np.ndarray
    damping: np.ndarray
    J: float
    mgl: float
    q_min: np.ndarray
    barrier: float
    eps: float
    rate_tol: float
    V0: np.ndarray
    V_final: np.ndarray
    carry: dict
    q_final: np.ndarray
    qd_final: np.ndarray
    converged: np.ndarray
    reached: np.ndarray
    t_conv: np.ndarray
    probe: tuple[int, int, int]
    manifolds: list
    samples: Samples
    candidates: dict


# ------------------------------------------------------------------ compute


def _lasalle_sweep(cfg, system, base, q0, qd0, eps, progress, store=None):
    """Sweep every start for every damping, reducing V, V̇ and the convergence time."""
    dtype = q0.dtype

    def reduce(params, c, s, t):
        V = pendulum_energy(params, s.q, s.qd)
        vdot = rbx.analysis.lyapunov_rate(system, params, pendulum_energy, s.q, s.qd)
        err = jnp.abs(vdot - analytic_rate(params, s.q, s.qd))
        return dict(
            v_prev=V,
            max_increase=jnp.maximum(c["max_increase"], V - c["v_prev"]),
            max_vdot=jnp.maximum(c["max_vdot"], vdot),
            max_rate_error=jnp.maximum(c["max_rate_error"], err),
            t_conv=jnp.where(jnp.isinf(c["t_conv"]) & (V < eps), t, c["t_conv"]),
        )

    inf, zero = jnp.asarray(jnp.inf, dtype), jnp.zeros((), dtype)
    init = dict(v_prev=inf, max_increase=-inf, max_vdot=-inf, max_rate_error=zero, t_conv=inf)
    total = len(cfg.damping) * q0.shape[0]
    bar = progress(total, desc="lyapunov", unit="traj") if progress else None
    res = rbx.sweep(
        system,
        base,
        q0,
        qd0,
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        params_batch={"damping": np.asarray(cfg.damping, float)},
        reduce=reduce,
        init=init,
        chunk_size=cfg.chunk_size,
        progress=bar,
        checkpoint=store("lasalle") if store else None,
    )
    if bar:
        bar.close()
    return res


def _upright_probe(cfg, system, base, dtype, barrier, J, mgl):
    """Where does a ring of starts around [π, 0] go? (stays near, trapped below, total)."""
    ang = np.linspace(0, 2 * PI, 16, endpoint=False)
    rq = (PI + cfg.upright_probe_radius * np.cos(ang))[:, None].astype(dtype)
    rv = (cfg.upright_probe_radius * np.sin(ang))[:, None].astype(dtype)
    batch = {"damping": np.asarray(cfg.damping, float)}
    probe = rbx.sweep(
        system, base, rq, rv, dt=cfg.dt, steps=cfg.steps, method=cfg.method, params_batch=batch
    )
    dist_up = np.hypot(np.mod(probe.q[..., 0], 2 * PI) - PI, probe.qd[..., 0])
    e_probe = 0.5 * J * probe.qd[..., 0] ** 2 + mgl * (1 - np.cos(probe.q[..., 0]))
    n = rq.size * len(cfg.damping)
    return int(np.sum(dist_up <= cfg.upright_probe_radius)), int(np.sum(e_probe < barrier)), n


def _samples(cfg, system, base, q0, qd0) -> Samples:
    idx = np.linspace(0, q0.shape[0] - 1, cfg.samples + 2).round().astype(int)[1:-1]
    b = cfg.damping[len(cfg.damping) // 2]
    pb = base.replace(damping=b)
    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=1)
    tr = rbx.sweep(system, pb, q0[idx], qd0[idx], **kw).trajectory

    def over(f):
        return np.asarray(jax.vmap(jax.vmap(f))(tr.q, tr.qd))

    return Samples(
        b=b,
        idx=idx,
        t=np.asarray(tr.t),
        V=over(lambda q, qd: pendulum_energy(pb, q, qd)),
        vdot=over(lambda q, qd: rbx.analysis.lyapunov_rate(system, pb, pendulum_energy, q, qd)),
        vdot_analytic=over(lambda q, qd: analytic_rate(pb, q, qd)),
    )


def _candidate_search(cfg, system, base, q_min, rate_tol, dtype, b) -> dict:
    bounds = [cfg.q_range_pi[0] * PI, cfg.q_range_pi[1] * PI], list(cfg.qd_range)
    sc = rbx.sim.grid_states(*bounds, cfg.candidate_grid, dtype=dtype)
    pb = base.replace(damping=b)
    out = {}
    for name in cfg.candidates:
        V = _candidate(name, system, base, q_min)
        cex = rbx.analysis.find_lyapunov_counterexamples(
            system,
            pb,
            V,
            sc.q,
            sc.qd,
            tol=rate_tol,
            ascent_steps=cfg.ascent_steps,
            max_candidates=cfg.max_candidates,
            q_bounds=bounds[0],
            qd_bounds=bounds[1],
        )
        rate = jax.vmap(lambda q, qd, V=V: rbx.analysis.lyapunov_rate(system, pb, V, q, qd))
        out[name] = Candidate(cex, np.asarray(rate(sc.q, sc.qd)))
    return out


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> LyapunovResult:
    """The LaSalle sweep, the upright probe, sample rates and the candidate search.

    ``store(label)``: the LaSalle sweep's checkpoint (:meth:`rbx.run.Run.sweep_store`).
    """
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log, progress, store = ctx.dtype, ctx.log, ctx.progress, ctx.store
    dtype = np.dtype(dtype)
    system, base = cfg.system.system, cfg.system.build_params()
    J = float(pendulum.inertia(base))
    mgl = base.mass * base.gravity * base.length
    q_min = rbx.analysis.stable_equilibrium(system, base)
    V_min = float(system.potential_energy(base, jnp.asarray(q_min)))
    barrier = rbx.analysis.energy_barrier(system, base, q_min) - V_min  # 2 m g l
    eps = cfg.converged_energy * barrier
    rate_tol = cfg.rate_tolerance * mgl * max(abs(cfg.qd_range[0]), abs(cfg.qd_range[1]), 1.0)
    q_lo, q_hi = cfg.q_range_pi[0] * PI, cfg.q_range_pi[1] * PI
    s0 = rbx.sim.grid_states([q_lo, q_hi], list(cfg.qd_range), cfg.grid, dtype=dtype)
    q0, qd0 = np.asarray(s0.q), np.asarray(s0.qd)
    if log:
        n = len(cfg.damping) * q0.shape[0]
        log(f"LaSalle sweep: {n} rollouts × {cfg.steps} steps ({cfg.method}, dt={cfg.dt})")
    res = _lasalle_sweep(cfg, system, base, q0, qd0, eps, progress, store)
    c = {k: np.asarray(v) for k, v in res.carry.items()}
    V0 = np.asarray(jax.vmap(lambda q, qd: pendulum_energy(base, q, qd))(q0, qd0))
    reached = c["v_prev"] < eps
    saddles = [x for x in (-PI, PI) if q_lo - 1e-9 <= x <= q_hi + 1e-9]
    manifolds = [
        [
            branch
            for sq in saddles
            for branch in stable_manifold(
                system,
                base.replace(damping=b),
                [sq],
                duration=cfg.duration,
                dt=cfg.dt / 4,
                window=(q_hi, cfg.qd_range[1]),
            )
        ]
        for b in cfg.damping
    ]
    samples = _samples(cfg, system, base, q0, qd0)
    return LyapunovResult(
        cfg=cfg,
        q0=q0,
        qd0=qd0,
        damping=np.asarray(cfg.damping, float),
        J=J,
        mgl=mgl,
        q_min=q_min,
        barrier=barrier,
        eps=eps,
        rate_tol=rate_tol,
        V0=V0,
        V_final=c["v_prev"],
        carry=c,
        q_final=np.asarray(res.q),
        qd_final=np.asarray(res.qd),
        converged=c["v_prev"] < barrier,
        reached=reached,
        t_conv=np.where(reached, c["t_conv"], np.nan),
        probe=_upright_probe(cfg, system, base, dtype, barrier, J, mgl),
        manifolds=manifolds,
        samples=samples,
        candidates=_candidate_search(cfg, system, base, q_min, rate_tol, dtype, samples.b),
    )


# ------------------------------------------------------------------ metrics


def _per_damping(r: LyapunovResult, i: int) -> dict:
    c = r.carry
    k_final = np.rint((r.q_final[i, :, 0] - r.q_min[0]) / (2 * PI)).astype(int)
    wrapped = np.asarray(rbx.core.wrap_angle(r.q_final[i, :, 0] - r.q_min[0]))
    near_up = np.abs(wrapped) > PI / 2  # final θ nearer the upright than the bottom
    t = r.t_conv[i]
    return {
        "converged_fraction": float(np.mean(r.converged[i])),
        "reached_epsilon_fraction": float(np.mean(r.reached[i])),
        "not_converged_count": int(np.sum(~r.converged[i])),
        "final_near_upright_count": int(np.sum(near_up & ~r.converged[i])),
        "max_vdot_W": float(np.max(c["max_vdot"][i])),
        "max_vdot_error_vs_analytic_W": float(np.max(c["max_rate_error"][i])),
        "max_step_increase_of_V_J": float(np.max(c["max_increase"][i])),
        "median_convergence_time_s": float(np.nanmedian(t)) if np.isfinite(t).any() else None,
        "revolutions_k_range": [int(k_final.min()), int(k_final.max())],
    }


def _candidate_metrics(cand: Candidate) -> dict:
    cex, vd = cand
    found = bool(cex.vdot.size)
    return {
        "valid_lyapunov_on_box": not found,
        "positive_samples": cex.n_positive_samples,
        "counterexamples": int(cex.vdot.size),
        "max_vdot_sampled": float(np.max(vd)),
        "max_vdot_refined": float(cex.vdot[0]) if found else float(np.max(vd)),
        "worst_counterexample": [float(cex.q[0, 0]), float(cex.qd[0, 0])] if found else None,
    }


def summarize(r: LyapunovResult) -> dict:
    """Per-damping convergence, the V̇ ≤ 0 check, the upright probe and the candidates."""
    per = {f"b={b:g}": _per_damping(r, i) for i, b in enumerate(r.damping)}
    worst_vdot = max(v["max_vdot_W"] for v in per.values())
    worst_inc = max(v["max_step_increase_of_V_J"] for v in per.values())
    stays_up, probe_hanging, n_probe = r.probe
    return {
        "per_damping": per,
        "worst_vdot_violation_W": max(worst_vdot, 0.0),
        "worst_V_increase_per_step_J": max(worst_inc, 0.0),
        "vdot_tolerance_W": r.rate_tol,
        "vdot_le_0_holds": bool(worst_vdot <= r.rate_tol),
        "stable_equilibrium": [float(r.q_min[0]), 0.0],
        "energy_barrier_J": r.barrier,
        "upright_is_stable": bool(stays_up == n_probe),
        "upright_probe_starts": n_probe,
        "upright_probe_still_near_upright": stays_up,
        "upright_probe_converging_to_hanging": probe_hanging,
        "candidates": {name: _candidate_metrics(c) for name, c in r.candidates.items()},
    }


# ------------------------------------------------------------------ figures


def _lasalle_panel(ax, fig, r: LyapunovResult, i: int, Vgrid, last: bool):
    cfg = r.cfg
    nq, nv = cfg.grid
    qs, vs = np.unique(r.q0[:, 0]), np.unique(r.qd0[:, 0])
    tc = r.t_conv[i].reshape(nq, nv).T
    tmax = float(np.nanmax(tc)) if np.isfinite(tc).any() else cfg.duration
    shade = dict(shading="nearest", rasterized=True)
    im = ax.pcolormesh(qs, vs, tc, cmap="viridis", norm=Normalize(0.0, tmax), **shade)
    label = "time to reach V < ε [s]" if last else None
    fig.colorbar(im, ax=ax, fraction=0.05, pad=0.01, label=label)
    for mask, colour in (
        (~r.converged[i], "#d62728"),
        (r.converged[i] & ~r.reached[i], "#9e9ac8"),
    ):
        grid = np.where(mask.reshape(nq, nv).T, 1.0, np.nan)
        ax.pcolormesh(qs, vs, grid, cmap=ListedColormap([colour]), **shade)
    mgl = r.mgl
    levels = np.array([0.25, 0.5, 1, 1.5, 2, 3]) * mgl
    cs = ax.contour(qs, vs, Vgrid, levels=levels, colors="w", linewidths=0.6, alpha=0.8)
    ax.clabel(cs, fmt=lambda v: f"{v / mgl:g}mgl", fontsize=6)
    ax.contour(qs, vs, Vgrid, levels=[r.barrier], colors="k", linewidths=1.0, linestyles="--")
    for bq, bv in r.manifolds[i]:
        ax.plot(bq, bv, color="#ff7f0e", lw=1.3)
    q_lo, q_hi = qs[0], qs[-1]
    saddles = [x for x in (-PI, PI) if q_lo - 1e-9 <= x <= q_hi + 1e-9]
    ax.plot([r.q_min[0]], [0], "o", ms=7, mfc="k", mec="w", zorder=5)
    ax.plot(saddles, [0] * len(saddles), "X", ms=8, mfc="w", mec="k", zorder=5)
    ax.set_xlim(q_lo, q_hi)
    ax.set_ylim(vs[0], vs[-1])
    pi_ticks(ax, q_lo, q_hi)
    ax.set_xlabel("θ [rad]")
    frac = 100 * float(np.mean(r.converged[i]))
    ax.set_title(f"b = {r.damping[i]:g} N·m·s/rad: {frac:.2f}% trapped in a well", fontsize=10)


def _lasalle_figure(r: LyapunovResult):
    cfg, P = r.cfg, len(r.damping)
    fig, axes = plt.subplots(
        1, P, figsize=(4.6 * P + 1.2, 4.3), sharey=True, squeeze=False, layout="constrained"
    )
    qs, vs = np.unique(r.q0[:, 0]), np.unique(r.qd0[:, 0])
    Vgrid = (0.5 * r.J * vs[None, :] ** 2 + r.mgl * (1 - np.cos(qs[:, None]))).T
    for i in range(P):
        _lasalle_panel(axes[0, i], fig, r, i, Vgrid, last=i == P - 1)
    axes[0, 0].set_ylabel("θ̇ [rad/s]")
    handles = [
        plt.Line2D([], [], ls="", marker="s", color="#d62728", ms=5),
        plt.Line2D([], [], ls="", marker="s", color="#9e9ac8", ms=5),
        plt.Line2D([], [], color="#ff7f0e", lw=1.3),
        plt.Line2D([], [], color="w", lw=0.8, marker="", mec="k"),
        plt.Line2D([], [], color="k", ls="--"),
        plt.Line2D([], [], ls="", marker="o", mfc="k", mec="w", ms=7),
        plt.Line2D([], [], ls="", marker="X", mfc="w", mec="k", ms=8),
    ]
    labels = [
        f"V ≥ 2mgl at t = {cfg.duration:g} s (not trapped)",
        f"trapped (V < 2mgl), V > ε at {cfg.duration:g} s",
        "stable manifold of the upright",
        "level sets of V",
        "V = 2mgl",
        "[0, 0]: asymptotically stable",
        "[±π, 0]: unstable (saddle)",
    ]
    leg = fig.legend(
        handles, labels, loc="outside lower center", ncol=4, fontsize=8, facecolor="0.85"
    )
    leg.get_frame().set_edgecolor("none")
    fig.suptitle(
        "Damped pendulum, V = ½Jθ̇² + mgl(1 − cos θ): LaSalle convergence is "
        f"almost-global, not global (ε = {cfg.converged_energy:g}·2mgl)"
    )
    return fig


def _convergence_figure(r: LyapunovResult):
    """Convergence time against initial energy, with the small-oscillation law."""
    cfg = r.cfg
    fig, ax = plt.subplots(figsize=(6.2, 4.2), layout="constrained")
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.85, len(r.damping)))
    for i, b in enumerate(r.damping):
        ok = r.reached[i] & (r.V0 > r.eps)
        x, t = r.V0[ok] / r.barrier, r.t_conv[i][ok]
        ax.scatter(x, t, s=2, color=colors[i], alpha=0.15, rasterized=True)
        if ok.any():
            edges = np.logspace(np.log10(max(x.min(), 1e-6)), np.log10(x.max()), 30)
            idx = np.digitize(x, edges)
            med = [np.median(t[idx == j]) if np.any(idx == j) else np.nan for j in range(1, 30)]
            mid = np.sqrt(edges[1:] * edges[:-1])
            kw = dict(color=colors[i], lw=1, ms=3, mec="k", mew=0.3)
            ax.plot(mid, med, "o-", label=f"b = {b:g}: median", **kw)
        xx = np.logspace(np.log10(cfg.converged_energy * 1.01), np.log10(0.5), 50)
        law = (r.J / b) * np.log(xx / cfg.converged_energy)
        ax.plot(xx, law, "--", color=colors[i], lw=1, label=f"b = {b:g}: (J/b) ln(V₀/ε)")
    ax.set_xscale("log")
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.text(1.0, ax.get_ylim()[1] * 0.97, " V₀ = 2mgl", va="top", fontsize=8)
    ax.set_xlabel("initial energy V₀ / (2mgl)")
    ax.set_ylabel("convergence time [s]")
    ax.set_title(
        f"Time to reach V < ε = {cfg.converged_energy:g}·2mgl ({cfg.method}, dt={cfg.dt:g} s)"
    )
    ax.legend(fontsize=7, ncol=2, frameon=False)
    return fig


def _samples_figure(r: LyapunovResult):
    """V(t) along sample trajectories, and V̇ (autodiff) against −bθ̇²."""
    s, dt = r.samples, r.cfg.dt
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    for i, k in enumerate(s.idx):
        lab = f"θ₀ = {r.q0[k, 0]:.2f}, θ̇₀ = {r.qd0[k, 0]:.2f}"
        ax[0].semilogy(s.t[i], np.maximum(s.V[i], 1e-300), lw=1, label=lab)
    ax[0].axhline(r.barrier, color="k", ls="--", lw=0.8)
    ax[0].text(s.t[0, -1], r.barrier, "2mgl ", ha="right", va="bottom", fontsize=8)
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("V(t) [J]")
    ax[0].set_title(f"V along sample trajectories (b = {s.b:g}): non-increasing")
    ax[0].legend(fontsize=7, frameon=False)
    ax[1].plot(s.t[0], s.vdot[0], lw=1.5, label="V̇ by autodiff (jvp along the vector field)")
    ax[1].plot(s.t[0], s.vdot_analytic[0], "--", lw=1, color="k", label="analytic −bθ̇²")
    ax[1].plot(s.t[0, 1:], np.diff(s.V[0]) / dt, ":", lw=1, label="finite difference ΔV/Δt")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("V̇ [W]")
    err = np.max(np.abs(s.vdot - s.vdot_analytic))
    ax[1].set_title(f"rate along the first trajectory: max |error| = {err:.1e} W")
    ax[1].legend(fontsize=8, frameon=False)
    return fig


def _candidates_figure(r: LyapunovResult):
    """Candidate Lyapunov functions: V̇ over the plane and counterexamples."""
    cfg, nc = r.cfg, len(r.candidates)
    cq, cv = cfg.candidate_grid
    q_lo, q_hi = cfg.q_range_pi[0] * PI, cfg.q_range_pi[1] * PI
    qs, vs = np.linspace(q_lo, q_hi, cq), np.linspace(*cfg.qd_range, cv)
    fig, axes = plt.subplots(
        1, nc, figsize=(4.4 * nc + 1, 4.0), sharey=True, squeeze=False, layout="constrained"
    )
    for ax, (name, (cex, vd)) in zip(axes[0], r.candidates.items(), strict=True):
        lim = np.max(np.abs(vd)) or 1.0
        im = ax.pcolormesh(
            qs, vs, vd.reshape(cq, cv).T, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest"
        )
        if cex.vdot.size:
            ax.plot(cex.q_start[:, 0], cex.qd_start[:, 0], ".", color="0.2", ms=3)
            ax.plot(cex.q[:, 0], cex.qd[:, 0], "*", color="gold", mec="k", mew=0.4, ms=7)
            ax.legend(["sampled V̇ > 0", "refined (gradient ascent)"], fontsize=7)
        n_pos, n = cex.n_positive_samples, cex.n_checked
        ax.set_title(f"V = {name}: {n_pos} of {n} with V̇ > 0", fontsize=9)
        pi_ticks(ax, q_lo, q_hi)
        ax.set_xlabel("θ [rad]")
        fig.colorbar(im, ax=ax, fraction=0.05, pad=0.01, label="V̇ [units of V / s]")
    axes[0, 0].set_ylabel("θ̇ [rad/s]")
    fig.suptitle(f"Candidate Lyapunov functions for the pendulum (b = {r.samples.b:g}): sign of V̇")
    return fig


def figures(r: LyapunovResult, run: rbx.run.Run):
    """lasalle.png, convergence_time.png, lyapunov_V.png and candidates.png."""
    run.save_figure(_lasalle_figure(r), "lasalle.png")
    run.save_figure(_convergence_figure(r), "convergence_time.png")
    run.save_figure(_samples_figure(r), "lyapunov_V.png")
    run.save_figure(_candidates_figure(r), "candidates.png")
    for name, (cex, _) in r.candidates.items():
        path = f"counterexamples_{name.replace(':', '_')}.npz"
        run.save_fields(path, cex, "q", "qd", "vdot", "q_start", "qd_start")
    carry = {k: r.carry[k] for k in ("t_conv", "max_vdot", "max_increase")}
    fields = ("q0", "qd0", "damping", "q_final", "qd_final", "V0", "V_final")
    run.save_fields("lasalle.npz", r, *fields, **carry)


# ------------------------------------------------------------------ experiment
