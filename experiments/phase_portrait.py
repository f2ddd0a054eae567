"""Phase portraits with basins of attraction (pendulum, or one joint of the 2R arm)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option

from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402

PI = math.pi


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="[system] kind and params")
    damping: tuple[float, ...] = option(
        (0.1, 0.5), ge=0, doc="viscous damping values, one panel each (2R: every joint) [N·m·s/rad]"
    )
    joint: int = option(1, ge=1, doc="joint whose (q, q̇) plane is drawn (1-based)")
    other_q: tuple[float, ...] | None = option(
        None, doc="initial angles of the other joints [rad]; none: their hanging angles"
    )
    other_qd: tuple[float, ...] | None = option(
        None, doc="initial velocities of the other joints [rad/s]; none: zero"
    )
    q_range_pi: tuple[float, float] = option(
        (-3.0, 3.0), doc="range of the drawn angle, in units of π, relative to hanging"
    )
    qd_range: tuple[float, float] = option((-8.0, 8.0), doc="range of the drawn velocity [rad/s]")
    wrap: bool = option(False, doc="wrap angles to (−π, π] around hanging (range forced to ±π)")
    basin_grid: tuple[int, int] = option((241, 161), ge=2, doc="basin grid (angle, velocity)")
    trajectory_grid: tuple[int, int] = option((7, 4), ge=1, doc="trajectory starts (angle, vel.)")
    field_grid: tuple[int, int] = option((60, 40), ge=4, doc="vector-field grid (angle, velocity)")
    dt: float = option(0.02, gt=0, doc="integration step [s]")
    duration: float = option(20.0, gt=0, doc="horizon of every rollout [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="integrator")
    save_every: int = option(2, ge=1, doc="keep every k-th state of the drawn trajectories")
    trajectory_duration: float | None = option(
        8.0, gt=0, doc="draw trajectories up to this time [s]; none: the whole horizon"
    )
    energy_samples: int = option(4, ge=1, doc="trajectories in the energy figure")
    chunk_size: int = option(65536, ge=1, doc="rollouts per compiled chunk")

    def __post_init__(self):
        if self.q_range_pi[1] <= self.q_range_pi[0]:
            raise rbx.run.ConfigError("q_range_pi: hi must exceed lo")
        if self.qd_range[1] <= self.qd_range[0]:
            raise rbx.run.ConfigError("qd_range: hi must exceed lo")
        if not self.damping:
            raise rbx.run.ConfigError("damping: give at least one value")

    @property
    def steps(self) -> int:
        return max(1, round(self.duration / self.dt))


# ------------------------------------------------------------------ helpers


def stable_equilibrium(system, params, *, grid: int = 24) -> np.ndarray:
    """A minimum of the potential V(q): grid search over [−π, π)ⁿ, then Newton on ∇V = 0."""
    n = system.n_q
    axes = [np.linspace(-PI, PI, grid, endpoint=False)] * n
    pts = jnp.asarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n))
    V = jax.vmap(lambda q: system.potential_energy(params, q))(pts)
    q = pts[jnp.argmin(V)]
    grad = jax.grad(lambda q_: system.potential_energy(params, q_))
    hess = jax.hessian(lambda q_: system.potential_energy(params, q_))
    for _ in range(30):
        q = q - jnp.linalg.solve(hess(q) + 1e-12 * jnp.eye(n, dtype=q.dtype), grad(q))
    return np.asarray(q)


def energy_barrier(system, params, q_min) -> float:
    """Lowest potential among the other equilibria q_min + π·c, c ∈ {0,1}ⁿ∖{0} [J].

    For planar chains these are the "some links up" equilibria (the pendulum's
    upright, the 2R arm's saddles); below this energy a damped trajectory can
    no longer leave the well of its minimum.
    """
    n = system.n_q
    combos = [c for c in itertools.product((0.0, 1.0), repeat=n) if any(c)]
    return float(
        min(
            system.potential_energy(params, jnp.asarray(q_min + PI * np.asarray(c))) for c in combos
        )
    )


def pi_ticks(ax, lo: float, hi: float, *, axis: str = "x"):
    """Ticks at multiples of π (or π/2 on short ranges) labelled symbolically."""
    step = PI if hi - lo > 3 * PI else PI / 2
    ticks = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step

    def label(v):
        k = round(2 * v / PI)
        if k == 0:
            return "0"
        if k % 2 == 0:
            m = k // 2
            return {1: "π", -1: "−π"}.get(m, f"{m}π".replace("-", "−"))
        return {1: "π/2", -1: "−π/2"}.get(k, f"{k}π/2".replace("-", "−"))

    (ax.set_xticks if axis == "x" else ax.set_yticks)(ticks, [label(v) for v in ticks])


def wrap_angle(x, centre=0.0):
    """Wrap to (centre − π, centre + π]."""
    return centre - (np.mod(centre - x + PI, 2 * PI) - PI)


def _break_wraps(x, y):
    """Insert NaN where a wrapped angle jumps by more than π (so lines do not streak)."""
    jumps = np.nonzero(np.abs(np.diff(x)) > PI)[0]
    return np.insert(x, jumps + 1, np.nan), np.insert(y, jumps + 1, np.nan)


def with_damping(kind: str, params, b):
    """params with viscous damping b on every joint."""
    if kind == "pendulum":
        return params.replace(damping=b)
    return params.replace(damping=tuple([b] * len(np.atleast_1d(params.damping))))


def damping_batch(kind: str, params, values, n: int) -> dict:
    b = np.asarray(values, dtype=float)
    return {"damping": b if kind == "pendulum" else np.repeat(b[:, None], n, axis=1)}


# ------------------------------------------------------------------ experiment


def run(cfg: Config, run: rbx.run.Run) -> dict:
    kind = cfg.system.kind
    system = cfg.system.system
    base = cfg.system.build_params()
    n = system.n_q
    j = cfg.joint - 1
    if j >= n:
        raise rbx.run.ConfigError(f"joint = {cfg.joint}: {system.name} has {n} joint(s)")
    dtype = run.dtype
    q_min = stable_equilibrium(system, base)
    barrier = energy_barrier(system, base, q_min)
    e_min = float(system.potential_energy(base, jnp.asarray(q_min)))
    others = [i for i in range(n) if i != j]
    oq = np.asarray(cfg.other_q if cfg.other_q is not None else q_min[others], float)
    oqd = np.asarray(cfg.other_qd if cfg.other_qd is not None else np.zeros(n - 1), float)
    if oq.shape != (n - 1,) or oqd.shape != (n - 1,):
        raise rbx.run.ConfigError(f"other_q/other_qd: need {n - 1} value(s) for {system.name}")
    centre = float(q_min[j])
    lo_pi, hi_pi = (-1.0, 1.0) if cfg.wrap else cfg.q_range_pi
    q_lo, q_hi = centre + lo_pi * PI, centre + hi_pi * PI
    v_lo, v_hi = cfg.qd_range

    def states(nq, nv, *, centres=False):
        if centres:  # cell centres: trajectory starts avoid the equilibria on the grid lines
            qs = q_lo + (np.arange(nq) + 0.5) * (q_hi - q_lo) / nq
            vs = v_lo + (np.arange(nv) + 0.5) * (v_hi - v_lo) / nv
        else:
            qs, vs = np.linspace(q_lo, q_hi, nq), np.linspace(v_lo, v_hi, nv)
        Q, Vd = np.meshgrid(qs, vs, indexing="ij")
        q0 = np.empty((Q.size, n), dtype)
        qd0 = np.empty((Q.size, n), dtype)
        q0[:, j], qd0[:, j] = Q.ravel(), Vd.ravel()
        q0[:, others], qd0[:, others] = oq, oqd
        return qs, vs, q0, qd0

    batch = damping_batch(kind, base, cfg.damping, n)
    P = len(cfg.damping)

    # Basins: final states of a dense grid, for every damping value.
    qs, vs, q0, qd0 = states(*cfg.basin_grid)
    total = P * q0.shape[0]
    run.log(f"basins: {total} rollouts × {cfg.steps} steps ({cfg.method}, dt={cfg.dt})")
    bar = run.progress(total, desc="basins", unit="traj")
    res = rbx.sweep(
        system,
        base,
        q0,
        qd0,
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        params_batch=batch,
        chunk_size=cfg.chunk_size,
        progress=bar,
    )
    bar.close()
    energy = jax.jit(
        jax.vmap(jax.vmap(lambda q, qd: rbx.total_energy(system, base, q, qd)))
    )  # damping does not enter E
    e_final = np.asarray(energy(jnp.asarray(res.q), jnp.asarray(res.qd)))
    settled = e_final < barrier
    k = np.rint((res.q[..., j] - centre) / (2 * PI)).astype(int)
    basin = np.where(settled, k, np.iinfo(np.int32).min).reshape(P, *cfg.basin_grid)

    # Sample trajectories (decimated) for the drawing and the energy figure.
    tq, tv, tq0, tqd0 = states(*cfg.trajectory_grid, centres=True)
    traj = rbx.sweep(
        system,
        base,
        tq0,
        tqd0,
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        params_batch=batch,
        save_every=cfg.save_every,
    ).trajectory
    undamped_batch = damping_batch(kind, base, [0.0], n)
    e_idx = np.linspace(0, tq0.shape[0] - 1, cfg.energy_samples).round().astype(int)
    traj0 = rbx.sweep(
        system,
        base,
        tq0[e_idx],
        tqd0[e_idx],
        dt=cfg.dt,
        steps=cfg.steps,
        method=cfg.method,
        params_batch=undamped_batch,
        save_every=cfg.save_every,
    ).trajectory

    # Vector field on the plane (other joints held at their initial state).
    fq, fv, fq0, fqd0 = states(*cfg.field_grid)

    def field(b):
        p = with_damping(kind, base, b)
        acc = jax.vmap(lambda q, qd: rbx.forward_dynamics(system, p, q, qd, jnp.zeros_like(qd)))
        return np.asarray(acc(jnp.asarray(fq0), jnp.asarray(fqd0)))[:, j].reshape(cfg.field_grid)

    # --------------------------------------------------------------- figure
    unset = np.iinfo(np.int32).min
    ks = np.unique(basin[basin > unset])
    kmax = max(1, int(np.max(np.abs(ks))) if ks.size else 1)
    levels = np.arange(-kmax, kmax + 1)
    # Distinct hues, neighbouring k far apart on the colour wheel (golden-ratio order).
    hsv = plt.get_cmap("hsv")
    colors = ["#d0d0d0"] + [
        matplotlib.colors.to_hex(0.55 * np.asarray(hsv((0.58 + 0.618034 * v) % 1.0)[:3]) + 0.45)
        for v in levels
    ]
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(-kmax - 1.5, kmax + 1.5), cmap.N)
    panels = P
    fig, axes = plt.subplots(
        1,
        panels,
        figsize=(4.6 * panels + 1.0, 4.4),
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    sym = "θ" if kind == "pendulum" else f"q{cfg.joint}"
    metrics: dict = {"basins": {}}
    if kind == "pendulum":
        mgl = base.mass * base.gravity * base.length
        J = float(rbx.mass_matrix(system, base, jnp.zeros(1))[0, 0])
    for p_i, b in enumerate(cfg.damping):
        ax = axes[0, p_i]
        lab = np.where(basin[p_i] == unset, -kmax - 1, basin[p_i])
        mesh = ax.pcolormesh(
            qs, vs, lab.T, cmap=cmap, norm=norm, shading="nearest", rasterized=True
        )
        F = field(b)
        ax.streamplot(
            fq,
            fv,
            np.broadcast_to(fv[None, :], F.shape).T,
            F.T,
            density=1.1,
            color="0.45",
            linewidth=0.5,
            arrowsize=0.7,
        )
        n_draw = (
            traj.q.shape[2]
            if cfg.trajectory_duration is None
            else min(
                traj.q.shape[2], 1 + round(cfg.trajectory_duration / (cfg.dt * cfg.save_every))
            )
        )
        for i in range(traj.q.shape[1]):
            x, y = traj.q[p_i, i, :n_draw, j], traj.qd[p_i, i, :n_draw, j]
            if cfg.wrap:
                x, y = _break_wraps(wrap_angle(x, centre), y)
            ax.plot(x, y, color="#1f3b73", lw=0.8, alpha=0.9)
            ax.plot(x[0], y[0], "o", color="#1f3b73", ms=3)
        if kind == "pendulum":
            th = np.linspace(q_lo, q_hi, 800)
            sep = 2 * np.sqrt(mgl / J) * np.abs(np.cos(th / 2))
            for sgn in (1, -1):
                ax.plot(
                    th,
                    sgn * sep,
                    "--",
                    color="k",
                    lw=1.1,
                    label="separatrix, b = 0" if sgn == 1 else None,
                )
        stable_at_slice = kind == "pendulum" or (np.allclose(oq, q_min[others]) and not oqd.any())
        if stable_at_slice:
            kk = np.arange(
                math.floor((q_lo - centre) / (2 * PI)) - 1,
                math.ceil((q_hi - centre) / (2 * PI)) + 2,
            )
            st = centre + 2 * PI * kk
            sd = centre + PI + 2 * PI * kk
            st, sd = st[(st >= q_lo) & (st <= q_hi)], sd[(sd >= q_lo) & (sd <= q_hi)]
            ax.plot(
                st, 0 * st, "o", ms=7, mfc="k", mec="w", mew=1.0, zorder=5, label="stable (hanging)"
            )
            ax.plot(
                sd,
                0 * sd,
                "X",
                ms=8,
                mfc="w",
                mec="k",
                mew=1.0,
                zorder=5,
                label="saddle (upright)" if n == 1 else "unstable (upright)",
            )
        ax.set_xlim(q_lo, q_hi)
        ax.set_ylim(v_lo, v_hi)
        pi_ticks(ax, q_lo, q_hi)
        ax.set_xlabel(f"{sym} [rad]")
        ax.set_title(f"b = {b:g} N·m·s/rad")
        unresolved = float(np.mean(basin[p_i] == unset))
        fractions = {int(v): float(np.mean(basin[p_i] == v)) for v in ks}
        metrics["basins"][f"b={b:g}"] = {
            "fraction_per_k": {str(v): f for v, f in fractions.items()},
            "unsettled_fraction": unresolved,
        }
    axes[0, 0].set_ylabel(f"{sym}̇ [rad/s]" if kind == "pendulum" else f"q̇{cfg.joint} [rad/s]")
    cb = fig.colorbar(
        mesh, ax=axes[0, :].tolist(), ticks=np.arange(-kmax - 1, kmax + 1), fraction=0.03, pad=0.01
    )
    step = max(1, round(kmax / 5))
    cb.set_ticks([-kmax - 1, *levels[::step]])
    cb.set_ticklabels(["unsettled"] + [f"{v:d}" for v in levels[::step]])
    cb.set_label(
        f"basin index k (settles at {sym} = {'' if centre == 0 else f'{centre:.2f} + '}2πk)"
    )
    handles, names = axes[0, -1].get_legend_handles_labels()
    handles += [
        plt.Line2D([], [], color="#1f3b73", lw=0.9, marker="o", ms=3),
        plt.Line2D([], [], color="0.45", lw=0.5),
    ]
    names += ["trajectories (dot: start)", "vector field (streamlines)"]
    fig.legend(
        handles, names, loc="outside lower center", ncol=len(names), frameon=False, fontsize=8.5
    )
    what = "Damped pendulum" if kind == "pendulum" else f"2R arm, joint {cfg.joint} plane"
    sub = (
        ""
        if kind == "pendulum"
        else f" (other joint starts at q={oq.round(3).tolist()}, q̇={oqd.tolist()})"
    )
    fig.suptitle(f"{what}: phase portrait and basins of attraction{sub}")
    run.save_figure(fig, "phase_portrait.png")

    # Energy along sample trajectories: undamped (conserved) and damped (decaying).
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    e0 = jax.jit(jax.vmap(jax.vmap(lambda q, qd: rbx.total_energy(system, base, q, qd))))
    E_und = np.asarray(e0(jnp.asarray(traj0.q[0]), jnp.asarray(traj0.qd[0])))
    E_dmp = np.asarray(e0(jnp.asarray(traj.q[-1][e_idx]), jnp.asarray(traj.qd[-1][e_idx])))
    tt = traj0.t[0, 0]
    for i in range(len(e_idx)):
        ax[0].plot(tt, E_und[i] - E_und[i, 0], lw=1)
        ax[1].plot(tt, E_dmp[i], lw=1)
    ax[1].axhline(barrier, color="k", ls="--", lw=0.8, label="lowest saddle energy")
    ax[0].set_title("undamped (b = 0): energy error E(t) − E(0)")
    ax[1].set_title(f"damped (b = {cfg.damping[-1]:g}): energy E(t)")
    for a in ax:
        a.set_xlabel("t [s]")
    ax[0].set_ylabel("E − E₀ [J]")
    ax[1].set_ylabel("E [J]")
    ax[1].legend(frameon=False)
    fig.suptitle(
        f"{system.name}: mechanical energy along sample trajectories "
        f"({cfg.method}, dt={cfg.dt:g} s)"
    )
    fig.tight_layout()
    run.save_figure(fig, "energy.png")

    run.save_arrays(
        "basins.npz",
        q=qs,
        qd=vs,
        damping=np.asarray(cfg.damping),
        basin=basin,
        q_final=res.q,
        qd_final=res.qd,
        energy_final=e_final,
    )
    run.save_arrays("trajectories.npz", t=traj.t[0, 0], q=traj.q, qd=traj.qd)
    metrics.update(
        rollouts=int(total),
        steps=cfg.steps,
        stable_equilibrium=q_min.tolist(),
        energy_barrier_J=barrier - e_min,
        undamped_energy_drift_max_J=float(np.max(np.abs(E_und - E_und[:, :1]))),
    )
    return metrics
