"""Lyapunov/LaSalle sweep: V̇ ≤ 0 along trajectories, almost-global convergence, counterexamples."""

from __future__ import annotations

import dataclasses
import importlib

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option

from ._systems import SystemConfig
from .phase_portrait import PI, damping_batch, energy_barrier, pi_ticks, stable_equilibrium

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import ListedColormap, Normalize  # noqa: E402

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
        if self.system.kind != "pendulum":
            raise rbx.run.ConfigError("system.kind: lyapunov_sweep supports the pendulum")
        for c in self.candidates:
            if c not in BUILTIN_CANDIDATES and ":" not in c:
                raise rbx.run.ConfigError(
                    f"candidates: {c!r} is neither one of {list(BUILTIN_CANDIDATES)} "
                    "nor 'module:function'"
                )

    @property
    def steps(self) -> int:
        return max(1, round(self.duration / self.dt))


def pendulum_energy(params, q, qd):
    """V = ½ J θ̇² + m g l (1 − cos θ) [J] (written out, not the engine's)."""
    from rbx.systems import pendulum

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
    return -params.damping * v**2 - fc * v * sigma - getattr(params, "torque_offset", 0.0) * v


def _candidate(name: str, system, base):
    if name == "energy":
        return pendulum_energy
    if name == "kinetic":
        return lambda params, q, qd: rbx.kinetic_energy(system, params, q, qd)
    if name == "quadratic":
        q_min = jnp.asarray(stable_equilibrium(system, base))
        H = jax.hessian(lambda q: system.potential_energy(base, q))(q_min)

        def quadratic(params, q, qd):
            dq = q - q_min
            return rbx.kinetic_energy(system, params, q, qd) + 0.5 * dq @ H @ dq

        return quadratic
    mod, _, fn = name.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as e:
        raise rbx.run.ConfigError(f"candidates: cannot import {name!r}: {e}") from e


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


def run(cfg: Config, run: rbx.run.Run) -> dict:
    system = cfg.system.system
    base = cfg.system.build_params()
    dtype = run.dtype
    from rbx.systems import pendulum

    J = float(pendulum.inertia(base))
    mgl = base.mass * base.gravity * base.length
    barrier = energy_barrier(system, base, np.zeros(1))  # 2 m g l
    eps = cfg.converged_energy * barrier
    q_lo, q_hi = cfg.q_range_pi[0] * PI, cfg.q_range_pi[1] * PI
    v_lo, v_hi = cfg.qd_range
    rate_tol = cfg.rate_tolerance * mgl * max(abs(v_lo), abs(v_hi), 1.0)

    s0 = rbx.sim.grid_states([q_lo, q_hi], [v_lo, v_hi], cfg.grid, dtype=dtype)
    q0, qd0 = np.asarray(s0.q), np.asarray(s0.qd)
    Vfun = pendulum_energy

    def reduce(params, c, s, t):
        V = Vfun(params, s.q, s.qd)
        vdot = rbx.analysis.lyapunov_rate(system, params, Vfun, s.q, s.qd)
        err = jnp.abs(vdot - analytic_rate(params, s.q, s.qd))
        return dict(
            v_prev=V,
            max_increase=jnp.maximum(c["max_increase"], V - c["v_prev"]),
            max_vdot=jnp.maximum(c["max_vdot"], vdot),
            max_rate_error=jnp.maximum(c["max_rate_error"], err),
            t_conv=jnp.where(jnp.isinf(c["t_conv"]) & (V < eps), t, c["t_conv"]),
        )

    inf = jnp.asarray(jnp.inf, dtype)
    zero = jnp.zeros((), dtype)
    init = dict(v_prev=inf, max_increase=-inf, max_vdot=-inf, max_rate_error=zero, t_conv=inf)
    batch = damping_batch("pendulum", base, cfg.damping, 1)
    P, B = len(cfg.damping), q0.shape[0]
    run.log(f"LaSalle sweep: {P}×{B} rollouts × {cfg.steps} steps ({cfg.method}, dt={cfg.dt})")
    bar = run.progress(P * B, desc="lyapunov", unit="traj")
    res = rbx.sweep(
        system,
        base,
        q0,
        qd0,
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        params_batch=batch,
        reduce=reduce,
        init=init,
        chunk_size=cfg.chunk_size,
        progress=bar,
    )
    bar.close()
    c = res.carry
    V0 = np.asarray(jax.vmap(lambda q, qd: Vfun(base, q, qd))(jnp.asarray(q0), jnp.asarray(qd0)))
    Vf = c["v_prev"]
    # Trapped: below the saddle energy 2mgl at the horizon, so V̇ ≤ 0 keeps the state in one
    # well and LaSalle gives convergence to its [2πk, 0]; reached: V < ε already.
    converged = Vf < barrier
    reached = Vf < eps
    k_final = np.rint(res.q[..., 0] / (2 * PI)).astype(int)
    upright = np.abs(np.mod(res.q[..., 0] + PI, 2 * PI) - PI) > PI / 2  # final θ nearer π
    t_conv = np.where(reached, c["t_conv"], np.nan)

    # -------------------------------------------------------------- metrics
    per = {}
    for i, b in enumerate(cfg.damping):
        per[f"b={b:g}"] = {
            "converged_fraction": float(np.mean(converged[i])),
            "reached_epsilon_fraction": float(np.mean(reached[i])),
            "not_converged_count": int(np.sum(~converged[i])),
            "final_near_upright_count": int(np.sum(upright[i] & ~converged[i])),
            "max_vdot_W": float(np.max(c["max_vdot"][i])),
            "max_vdot_error_vs_analytic_W": float(np.max(c["max_rate_error"][i])),
            "max_step_increase_of_V_J": float(np.max(c["max_increase"][i])),
            "median_convergence_time_s": float(np.nanmedian(t_conv[i])),
            "revolutions_k_range": [int(k_final[i].min()), int(k_final[i].max())],
        }
    worst_vdot = max(v["max_vdot_W"] for v in per.values())
    worst_inc = max(v["max_step_increase_of_V_J"] for v in per.values())
    # The coursework's claim (ERRATA.md, Ex 7.1): is [π, 0] attractive? Probe a ring of
    # states around the upright and see where they go.
    ang = np.linspace(0, 2 * PI, 16, endpoint=False)
    rq = (PI + cfg.upright_probe_radius * np.cos(ang))[:, None].astype(dtype)
    rv = (cfg.upright_probe_radius * np.sin(ang))[:, None].astype(dtype)
    probe = rbx.sweep(
        system, base, rq, rv, dt=cfg.dt, steps=cfg.steps, method=cfg.method, params_batch=batch
    )
    dist_up = np.hypot(np.mod(probe.q[..., 0], 2 * PI) - PI, probe.qd[..., 0])
    stays_up = int(np.sum(dist_up <= cfg.upright_probe_radius))
    e_probe = 0.5 * J * probe.qd[..., 0] ** 2 + mgl * (1 - np.cos(probe.q[..., 0]))
    probe_hanging = int(np.sum(e_probe < barrier))
    metrics = {
        "per_damping": per,
        "worst_vdot_violation_W": max(worst_vdot, 0.0),
        "worst_V_increase_per_step_J": max(worst_inc, 0.0),
        "vdot_tolerance_W": rate_tol,
        "vdot_le_0_holds": bool(worst_vdot <= rate_tol),
        "stable_equilibrium": [0.0, 0.0],
        "upright_is_stable": bool(stays_up == rq.size * P),
        "upright_probe_starts": int(rq.size * P),
        "upright_probe_still_near_upright": stays_up,
        "upright_probe_converging_to_hanging": probe_hanging,
    }

    # -------------------------------------------------------------- figures
    nq, nv = cfg.grid
    qs, vs = np.linspace(q_lo, q_hi, nq), np.linspace(v_lo, v_hi, nv)
    saddles = [x for x in (-PI, PI) if q_lo - 1e-9 <= x <= q_hi + 1e-9]
    fig, axes = plt.subplots(
        1, P, figsize=(4.6 * P + 1.2, 4.3), sharey=True, squeeze=False, layout="constrained"
    )
    Vgrid = (0.5 * J * vs[None, :] ** 2 + mgl * (1 - np.cos(qs[:, None]))).T
    for i, b in enumerate(cfg.damping):
        ax = axes[0, i]
        pb = base.replace(damping=b)
        tc = t_conv[i].reshape(nq, nv).T
        tmax = float(np.nanmax(tc)) if np.isfinite(tc).any() else cfg.duration
        im = ax.pcolormesh(
            qs,
            vs,
            tc,
            cmap="viridis",
            norm=Normalize(0.0, tmax),
            shading="nearest",
            rasterized=True,
        )
        fig.colorbar(
            im,
            ax=ax,
            fraction=0.05,
            pad=0.01,
            label="time to reach V < ε [s]" if i == P - 1 else None,
        )
        bad = (~converged[i]).reshape(nq, nv).T
        ax.pcolormesh(
            qs,
            vs,
            np.where(bad, 1.0, np.nan),
            cmap=ListedColormap(["#d62728"]),
            shading="nearest",
            rasterized=True,
        )
        slow = (converged[i] & ~reached[i]).reshape(nq, nv).T
        ax.pcolormesh(
            qs,
            vs,
            np.where(slow, 1.0, np.nan),
            cmap=ListedColormap(["#9e9ac8"]),
            shading="nearest",
            rasterized=True,
        )
        cs = ax.contour(
            qs,
            vs,
            Vgrid,
            levels=np.array([0.25, 0.5, 1, 1.5, 2, 3]) * mgl,
            colors="w",
            linewidths=0.6,
            alpha=0.8,
        )
        ax.clabel(cs, fmt=lambda v: f"{v / mgl:g}mgl", fontsize=6)
        ax.contour(qs, vs, Vgrid, levels=[barrier], colors="k", linewidths=1.0, linestyles="--")
        for sq in saddles:
            for bq_, bv_ in stable_manifold(
                system, pb, [sq], duration=cfg.duration, dt=cfg.dt / 4, window=(q_hi, v_hi)
            ):
                ax.plot(bq_, bv_, color="#ff7f0e", lw=1.3)
        ax.plot([0], [0], "o", ms=7, mfc="k", mec="w", zorder=5)
        ax.plot(saddles, [0] * len(saddles), "X", ms=8, mfc="w", mec="k", zorder=5)
        ax.set_xlim(q_lo, q_hi)
        ax.set_ylim(v_lo, v_hi)
        pi_ticks(ax, q_lo, q_hi)
        ax.set_xlabel("θ [rad]")
        frac = 100 * per[f"b={b:g}"]["converged_fraction"]
        ax.set_title(f"b = {b:g} N·m·s/rad: {frac:.2f}% trapped in a well", fontsize=10)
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
        handles,
        labels,
        loc="outside lower center",
        ncol=4,
        frameon=True,
        fontsize=8,
        facecolor="0.85",
    )
    leg.get_frame().set_edgecolor("none")
    fig.suptitle(
        "Damped pendulum, V = ½Jθ̇² + mgl(1 − cos θ): LaSalle convergence is "
        f"almost-global, not global (ε = {cfg.converged_energy:g}·2mgl)"
    )
    run.save_figure(fig, "lasalle.png")

    # Convergence time against initial energy, with the small-oscillation law.
    fig, ax = plt.subplots(figsize=(6.2, 4.2), layout="constrained")
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.85, P))
    for i, b in enumerate(cfg.damping):
        ok = reached[i] & (V0 > eps)
        x = V0[ok] / barrier
        ax.scatter(x, t_conv[i][ok], s=2, color=colors[i], alpha=0.15, rasterized=True)
        edges = np.logspace(np.log10(max(x.min(), 1e-6)), np.log10(x.max()), 30) if ok.any() else []
        if len(edges):
            idx = np.digitize(x, edges)
            med = [
                np.median(t_conv[i][ok][idx == j]) if np.any(idx == j) else np.nan
                for j in range(1, len(edges))
            ]
            ax.plot(
                np.sqrt(edges[1:] * edges[:-1]),
                med,
                "o-",
                color=colors[i],
                lw=1,
                ms=3,
                mec="k",
                mew=0.3,
                label=f"b = {b:g}: median",
            )
        xx = np.logspace(np.log10(cfg.converged_energy * 1.01), np.log10(0.5), 50)
        ax.plot(
            xx,
            (J / b) * np.log(xx / cfg.converged_energy),
            "--",
            color=colors[i],
            lw=1,
            label=f"b = {b:g}: (J/b) ln(V₀/ε)",
        )
    ax.set_xscale("log")
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.text(1.0, ax.get_ylim()[1] * 0.97, " V₀ = 2mgl", va="top", fontsize=8)
    ax.set_xlabel("initial energy V₀ / (2mgl)")
    ax.set_ylabel("convergence time [s]")
    ax.set_title(
        f"Time to reach V < ε = {cfg.converged_energy:g}·2mgl ({cfg.method}, dt={cfg.dt:g} s)"
    )
    ax.legend(fontsize=7, ncol=2, frameon=False)
    run.save_figure(fig, "convergence_time.png")

    # V(t) along sample trajectories, and V̇ (autodiff) against −bθ̇².
    idx = np.linspace(0, B - 1, cfg.samples + 2).round().astype(int)[1:-1]
    bmid = cfg.damping[len(cfg.damping) // 2]
    tr = rbx.sweep(
        system,
        base.replace(damping=bmid),
        q0[idx],
        qd0[idx],
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        save_every=1,
    ).trajectory
    pb = base.replace(damping=bmid)
    Vt = np.asarray(jax.vmap(jax.vmap(lambda q, qd: Vfun(pb, q, qd)))(tr.q, tr.qd))
    rate = jax.vmap(jax.vmap(lambda q, qd: rbx.analysis.lyapunov_rate(system, pb, Vfun, q, qd)))
    Vd = np.asarray(rate(tr.q, tr.qd))
    Va = np.asarray(jax.vmap(jax.vmap(lambda q, qd: analytic_rate(pb, q, qd)))(tr.q, tr.qd))
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    for i in range(len(idx)):
        lab = f"θ₀ = {q0[idx[i], 0]:.2f}, θ̇₀ = {qd0[idx[i], 0]:.2f}"
        ax[0].semilogy(tr.t[i], np.maximum(Vt[i], 1e-300), lw=1, label=lab)
    ax[0].axhline(barrier, color="k", ls="--", lw=0.8)
    ax[0].text(tr.t[0, -1], barrier, "2mgl ", ha="right", va="bottom", fontsize=8)
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("V(t) [J]")
    ax[0].set_title(f"V along sample trajectories (b = {bmid:g}): non-increasing")
    ax[0].legend(fontsize=7, frameon=False)
    ax[1].plot(tr.t[0], Vd[0], lw=1.5, label="V̇ by autodiff (jvp along the vector field)")
    ax[1].plot(tr.t[0], Va[0], "--", lw=1, color="k", label="analytic −bθ̇²")
    ax[1].plot(tr.t[0, 1:], np.diff(Vt[0]) / cfg.dt, ":", lw=1, label="finite difference ΔV/Δt")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("V̇ [W]")
    ax[1].set_title(
        f"rate along the first trajectory: max |error| = {np.max(np.abs(Vd - Va)):.1e} W"
    )
    ax[1].legend(fontsize=8, frameon=False)
    run.save_figure(fig, "lyapunov_V.png")

    # Candidate Lyapunov functions: V̇ over the plane and counterexamples.
    cq, cv = cfg.candidate_grid
    sc = rbx.sim.grid_states([q_lo, q_hi], [v_lo, v_hi], (cq, cv), dtype=dtype)
    cand_metrics = {}
    nc = len(cfg.candidates)
    fig, axes = plt.subplots(
        1, nc, figsize=(4.4 * nc + 1, 4.0), sharey=True, squeeze=False, layout="constrained"
    )
    for ci, name in enumerate(cfg.candidates):
        V = _candidate(name, system, base)
        cex = rbx.analysis.find_lyapunov_counterexamples(
            system,
            pb,
            V,
            sc.q,
            sc.qd,
            tol=rate_tol,
            ascent_steps=cfg.ascent_steps,
            max_candidates=cfg.max_candidates,
            q_bounds=[q_lo, q_hi],
            qd_bounds=[v_lo, v_hi],
        )
        vd = np.asarray(
            jax.vmap(lambda q, qd, V=V: rbx.analysis.lyapunov_rate(system, pb, V, q, qd))(
                sc.q, sc.qd
            )
        )
        ax = axes[0, ci]
        lim = np.max(np.abs(vd)) or 1.0
        im = ax.pcolormesh(
            np.linspace(q_lo, q_hi, cq),
            np.linspace(v_lo, v_hi, cv),
            vd.reshape(cq, cv).T,
            cmap="RdBu_r",
            vmin=-lim,
            vmax=lim,
            shading="nearest",
            rasterized=True,
        )
        if cex.vdot.size:
            ax.plot(
                cex.q_start[:, 0], cex.qd_start[:, 0], ".", color="0.2", ms=3, label="sampled V̇ > 0"
            )
            ax.plot(
                cex.q[:, 0],
                cex.qd[:, 0],
                "*",
                color="gold",
                mec="k",
                mew=0.4,
                ms=7,
                label="refined (gradient ascent)",
            )
            ax.legend(fontsize=7, loc="upper right")
        ax.set_title(
            f"V = {name}: {cex.n_positive_samples} of {cex.n_checked} with V̇ > 0", fontsize=9
        )
        pi_ticks(ax, q_lo, q_hi)
        ax.set_xlabel("θ [rad]")
        fig.colorbar(im, ax=ax, fraction=0.05, pad=0.01, label="V̇ [units of V / s]")
        cand_metrics[name] = {
            "valid_lyapunov_on_box": bool(cex.vdot.size == 0),
            "positive_samples": cex.n_positive_samples,
            "counterexamples": int(cex.vdot.size),
            "max_vdot_sampled": float(np.max(vd)),
            "max_vdot_refined": float(cex.vdot[0]) if cex.vdot.size else float(np.max(vd)),
            "worst_counterexample": [float(cex.q[0, 0]), float(cex.qd[0, 0])]
            if cex.vdot.size
            else None,
        }
        run.save_arrays(
            f"counterexamples_{name.replace(':', '_')}.npz",
            q=cex.q,
            qd=cex.qd,
            vdot=cex.vdot,
            q_start=cex.q_start,
            qd_start=cex.qd_start,
        )
    axes[0, 0].set_ylabel("θ̇ [rad/s]")
    fig.suptitle(f"Candidate Lyapunov functions for the pendulum (b = {bmid:g}): sign of V̇")
    run.save_figure(fig, "candidates.png")

    run.save_arrays(
        "lasalle.npz",
        q0=q0,
        qd0=qd0,
        damping=np.asarray(cfg.damping),
        q_final=res.q,
        qd_final=res.qd,
        V0=V0,
        V_final=Vf,
        t_conv=c["t_conv"],
        max_vdot=c["max_vdot"],
        max_increase=c["max_increase"],
    )
    metrics["candidates"] = cand_metrics
    return metrics
