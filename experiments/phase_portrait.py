"""Phase portraits with basins of attraction (pendulum, one joint of the 2R arm or of a robot).

A start is assigned to the basin of the hanging equilibrium q* + 2πk (k
counted on the drawn joint) when its energy T + V at the horizon is below the
energy barrier (the lowest "some links up" equilibrium): energy never
increases along the damped flow, so it can no longer leave that well. Starts
still above the barrier at the horizon are "unsettled". Viscous damping and
Coulomb friction both keep the energy non-increasing; a constant torque
offset does not (its work is unbounded), so it is rejected.

A ``[robot]`` table replaces ``[system]`` by a URDF robot with one or two
free joints, the others locked at given angles (``_robots.locked_system``);
the barrier's candidate equilibria q* + π·c must then be equilibria (true for
joints with parallel horizontal axes, a planar chain), which is checked.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap

import rbx
import rbx.viz
from rbx.run import ConfigError, from_dict, option, step_count, to_dict

from ._plotting import PI, break_wraps, pi_ticks, plt, trajectory_color
from ._robots import LockedRobotConfig
from ._systems import SYSTEMS, SystemConfig, system_motion

# Measured by benchmarks/precision.py against float64 (pendulum_phase_portrait,
# planar_2r_phase_portrait).
FLOAT32_CAVEAT = (
    "float32 energy drift of the undamped samples is float32 rounding (pendulum 4.7e-4 J, "
    "2R arm 7.1e-4 J, against 1.4e-5 J and 7.4e-6 J in float64), and cells on basin "
    "boundaries may settle elsewhere (2R arm: a basin fraction 1.6 % apart)"
)

UNSETTLED = np.iinfo(np.int32).min
"""Basin label of a start whose energy is still above the barrier at the horizon."""


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="[system] kind and params")
    robot: dict | None = option(
        None, doc="[robot] name, joints, hold: a URDF robot, 1–2 joints free (replaces [system])"
    )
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
    wrap: bool = option(False, doc="wrap angles to [−π, π) around hanging (range forced to ±π)")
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
        step_count(self.duration, self.dt)
        locked = None
        if self.robot is not None:  # validated here so that errors name robot.<key>
            locked = from_dict(LockedRobotConfig, self.robot, prefix="robot.")
            object.__setattr__(self, "robot", to_dict(locked))  # what config.toml records
        else:
            self.system.require("phase_portrait", "with_damping")
        object.__setattr__(self, "_locked", locked)  # not a field: kept, not parsed again
        if self.q_range_pi[1] <= self.q_range_pi[0]:
            raise ConfigError("q_range_pi: hi must exceed lo")
        if self.qd_range[1] <= self.qd_range[0]:
            raise ConfigError("qd_range: hi must exceed lo")
        if not self.damping:
            raise ConfigError("damping: give at least one value")
        n = self.model_system.n_q
        if self.joint > n:
            raise ConfigError(f"joint = {self.joint}: {self.kind} has {n} free joint(s)")
        for key in ("other_q", "other_qd"):
            v = getattr(self, key)
            if v is not None and len(v) != n - 1:
                raise ConfigError(f"{key} = {list(v)}: need {n - 1} value(s) for {self.kind}")
        if self.system.params.get("torque_offset", 0.0) != 0.0:
            raise ConfigError(
                f"system.params.torque_offset = {self.system.params['torque_offset']}: "
                "phase_portrait classifies basins by the energy barrier, which needs a "
                "non-increasing energy; a torque offset does work without bound (use 0)"
            )

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt)

    @property
    def kind(self) -> str:
        """``"robot"`` with a ``[robot]`` table, else the ``[system]`` kind."""
        return "robot" if self.robot is not None else self.system.kind

    @property
    def locked(self) -> LockedRobotConfig | None:
        """The parsed ``[robot]`` table (None without one)."""
        return self._locked

    @property
    def model_system(self) -> rbx.System:
        return self.locked.system if self.robot is not None else self.system.system

    def build_params(self):
        if self.robot is not None:
            return self.locked.robot.params
        return self.system.build_params()


class Plane(NamedTuple):
    """The drawn plane (q_j, q̇_j), the other joints held at (oq, oqd)."""

    n: int
    j: int
    others: tuple[int, ...]
    oq: np.ndarray
    oqd: np.ndarray
    centre: float
    q_lo: float
    q_hi: float
    v_lo: float
    v_hi: float

    def states(self, nq: int, nv: int, dtype, *, centres: bool = False):
        """(qs, vs, q0, qd0) of an nq × nv grid; ``centres``: cell centres, not edges."""
        if centres:  # trajectory starts off the grid lines (which hold the equilibria)
            qs = self.q_lo + (np.arange(nq) + 0.5) * (self.q_hi - self.q_lo) / nq
            vs = self.v_lo + (np.arange(nv) + 0.5) * (self.v_hi - self.v_lo) / nv
        else:
            qs, vs = np.linspace(self.q_lo, self.q_hi, nq), np.linspace(self.v_lo, self.v_hi, nv)
        Q, Vd = np.meshgrid(qs, vs, indexing="ij")
        q0, qd0 = np.empty((Q.size, self.n), dtype), np.empty((Q.size, self.n), dtype)
        q0[:, self.j], qd0[:, self.j] = Q.ravel(), Vd.ravel()
        q0[:, list(self.others)], qd0[:, list(self.others)] = self.oq, self.oqd
        return qs, vs, q0, qd0


class PortraitResult(NamedTuple):
    """What :func:`compute` returns (P damping values; arrays in the run's dtype).

    Attributes:
        kind, name: system kind and name; plane: the drawn plane.
        damping: (P,) [N·m·s/rad]; steps: steps per rollout; method, dt.
        q_min: stable equilibrium (n,); e_min = V(q_min); barrier: absolute
            barrier energy [J] (see :func:`rbx.analysis.energy_barrier`).
        qs, vs: basin grid axes; basin: (P, nq, nv) k, or ``UNSETTLED``.
        q_final, qd_final: (P, nq·nv, n); e_final: (P, nq·nv) [J].
        traj: damped sample trajectories (P, B_t, S, n); traj0: undamped ones
            (1, B_e, S, n); e_idx: which samples; E_und, E_dmp: their energies.
        field_q, field_v, field: vector field q̈_j on the plane, (P, nf_q, nf_v).
        separatrix_rate: √(mgl/J) of the pendulum (None for other systems).
        trajectory_samples: samples drawn per trajectory; coordinate_names: of q.
    """

    kind: str
    name: str
    plane: Plane
    damping: np.ndarray
    steps: int
    method: str
    dt: float
    q_min: np.ndarray
    e_min: float
    barrier: float
    qs: np.ndarray
    vs: np.ndarray
    basin: np.ndarray
    q_final: np.ndarray
    qd_final: np.ndarray
    e_final: np.ndarray
    traj: rbx.sim.Trajectory
    traj0: rbx.sim.Trajectory
    e_idx: np.ndarray
    E_und: np.ndarray
    E_dmp: np.ndarray
    field_q: np.ndarray
    field_v: np.ndarray
    field: np.ndarray
    separatrix_rate: float | None
    trajectory_samples: int
    coordinate_names: tuple = ()
    wrap: bool = False
    motion: rbx.viz.Motion | None = None


# ------------------------------------------------------------------ compute


def with_damping(cfg: Config, params, b):
    """``params`` with viscous damping b on every joint: the system module's
    ``with_damping``, or on a robot every moving joint (its locked ones too)."""
    if cfg.robot is not None:
        return params.replace(damping=jnp.full_like(params.damping, b))
    return cfg.system.module.with_damping(params, b)


def damping_batch(cfg: Config, params, values) -> dict:
    """``params_batch`` for :func:`rbx.sweep`: one row of :func:`with_damping` per value."""
    rows = [np.asarray(with_damping(cfg, params, float(b)).damping, float) for b in values]
    return {"damping": np.stack(rows)}


def _plane(cfg: Config, n: int, q_min: np.ndarray) -> Plane:
    j = cfg.joint - 1
    others = tuple(i for i in range(n) if i != j)
    oq = np.asarray(cfg.other_q if cfg.other_q is not None else q_min[list(others)], float)
    oqd = np.asarray(cfg.other_qd if cfg.other_qd is not None else np.zeros(n - 1), float)
    centre = float(q_min[j])
    lo_pi, hi_pi = (-1.0, 1.0) if cfg.wrap else cfg.q_range_pi
    v_lo, v_hi = cfg.qd_range
    return Plane(
        n, j, others, oq, oqd, centre, centre + lo_pi * PI, centre + hi_pi * PI, v_lo, v_hi
    )


def _energies(system, params, q, qd):
    """T + V over leading batch axes (damping does not enter E)."""
    f = jax.vmap(jax.vmap(lambda a, b: rbx.total_energy(system, params, a, b)))
    return np.asarray(jax.jit(f)(jnp.asarray(q), jnp.asarray(qd)))


def _vector_field(cfg, system, base, plane, dtype):
    fq, fv, fq0, fqd0 = plane.states(*cfg.field_grid, dtype)
    out = []
    for b in cfg.damping:
        p = with_damping(cfg, base, b)
        acc = jax.vmap(
            lambda q, qd, p=p: rbx.forward_dynamics(system, p, q, qd, jnp.zeros_like(qd))
        )
        out.append(np.asarray(acc(jnp.asarray(fq0), jnp.asarray(fqd0)))[:, plane.j])
    return fq, fv, np.stack(out).reshape(len(cfg.damping), *cfg.field_grid)


def _check_barrier_equilibria(system, params, q_min):
    """ConfigError unless every q* + π·c (the barrier's candidates) is an equilibrium, ∇V = 0."""
    n = system.n_q
    grad = jax.jit(jax.vmap(jax.grad(lambda q: system.potential_energy(params, q))))
    combos = np.asarray(np.meshgrid(*[[0.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    g = np.abs(np.asarray(grad(jnp.asarray(q_min + PI * combos))))
    scale = float(np.max(np.abs(np.asarray(grad(jnp.asarray(q_min + 0.5 * combos))))))
    if np.max(g) > 1e-8 * max(scale, 1.0):
        raise ConfigError(
            f"robot.joints: the configurations q* + π·c (q* = {np.round(q_min, 4).tolist()}) "
            f"are not all equilibria (max |∇V| = {np.max(g):.3g} N·m): the free joints do not "
            "form a planar chain under gravity, so the energy barrier is not defined"
        )


def _model(cfg: Config, dtype):
    """(system, params, kind, stable equilibrium q*, absolute barrier energy [J])."""
    system, base, kind = cfg.model_system, cfg.build_params(), cfg.kind
    if kind == "robot":
        base = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), base)
    q_min = rbx.analysis.stable_equilibrium(system, base)
    if kind == "robot":
        _check_barrier_equilibria(system, base, q_min)
    return system, base, kind, q_min, rbx.analysis.energy_barrier(system, base, q_min)


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> PortraitResult:
    """Basins, sample trajectories, energies and the vector field of ``cfg``
    (``ctx.store`` gives the basin sweep its checkpoint)."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log, progress, store = ctx.dtype, ctx.log, ctx.progress, ctx.store
    dtype = np.dtype(dtype)
    system, base, kind, q_min, barrier = _model(cfg, dtype)
    n = system.n_q
    plane = _plane(cfg, n, q_min)
    batch = damping_batch(cfg, base, cfg.damping)
    sweep = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, params_batch=batch)

    qs, vs, q0, qd0 = plane.states(*cfg.basin_grid, dtype)
    total = len(cfg.damping) * q0.shape[0]
    if log:
        log(f"basins: {total} rollouts × {cfg.steps} steps ({cfg.method}, dt={cfg.dt})")
    bar = progress(total, desc="basins", unit="traj") if progress else None
    ckpt = store("basins") if store else None
    res = rbx.sweep(
        system, base, q0, qd0, chunk_size=cfg.chunk_size, progress=bar, checkpoint=ckpt, **sweep
    )
    if bar:
        bar.close()
    e_final = _energies(system, base, res.q, res.qd)
    k = np.rint((res.q[..., plane.j] - plane.centre) / (2 * PI)).astype(np.int64)
    basin = np.where(e_final < barrier, k, UNSETTLED).reshape(len(cfg.damping), *cfg.basin_grid)

    _, _, tq0, tqd0 = plane.states(*cfg.trajectory_grid, dtype, centres=True)
    traj = rbx.sweep(system, base, tq0, tqd0, save_every=cfg.save_every, **sweep).trajectory
    e_idx = np.linspace(0, tq0.shape[0] - 1, cfg.energy_samples).round().astype(int)
    sweep0 = {**sweep, "params_batch": damping_batch(cfg, base, [0.0])}
    traj0 = rbx.sweep(
        system, base, tq0[e_idx], tqd0[e_idx], save_every=cfg.save_every, **sweep0
    ).trajectory
    fq, fv, field = _vector_field(cfg, system, base, plane, dtype)
    rate = None
    if kind == "pendulum":
        J = float(rbx.mass_matrix(system, base, jnp.zeros(1))[0, 0])
        rate = math.sqrt(base.mass * base.gravity * base.length / J)
    n_draw = traj.q.shape[2]
    if cfg.trajectory_duration is not None:
        n_draw = min(n_draw, 1 + round(cfg.trajectory_duration / (cfg.dt * cfg.save_every)))
    return PortraitResult(
        kind=kind,
        name=system.name,
        plane=plane,
        damping=np.asarray(cfg.damping, float),
        steps=cfg.steps,
        method=cfg.method,
        dt=cfg.dt,
        q_min=q_min,
        e_min=float(system.potential_energy(base, jnp.asarray(q_min))),
        barrier=barrier,
        qs=qs,
        vs=vs,
        basin=basin,
        q_final=np.asarray(res.q),
        qd_final=np.asarray(res.qd),
        e_final=e_final,
        traj=traj,
        traj0=traj0,
        e_idx=e_idx,
        E_und=_energies(system, base, traj0.q[0], traj0.qd[0]),
        E_dmp=_energies(system, base, traj.q[-1][e_idx], traj.qd[-1][e_idx]),
        field_q=fq,
        field_v=fv,
        field=field,
        separatrix_rate=rate,
        trajectory_samples=n_draw,
        coordinate_names=system.coordinate_names,
        wrap=cfg.wrap,
        motion=_motion(kind, base, traj, tq0, cfg.damping[-1]),
    )


def _motion(kind, params, traj, q0, damping) -> rbx.viz.Motion | None:
    """The sample trajectories of the last damping, for playback (shipped systems only)."""
    module = SYSTEMS.get(kind)
    if module is None or not hasattr(module, "points"):
        return None
    labels = [f"b = {damping:g}, q0 = {np.round(np.asarray(q), 2).tolist()}" for q in q0]
    return system_motion(module, params, traj.t[-1, 0], traj.q[-1], labels=labels)


# ------------------------------------------------------------------ metrics


def summarize(r: PortraitResult) -> dict:
    """Basin fractions per damping value (they and the unsettled fraction sum to 1)."""
    ks = np.unique(r.basin[r.basin > UNSETTLED])
    basins = {}
    for p_i, b in enumerate(r.damping):
        basins[f"b={b:g}"] = {
            "fraction_per_k": {str(int(v)): float(np.mean(r.basin[p_i] == v)) for v in ks},
            "unsettled_fraction": float(np.mean(r.basin[p_i] == UNSETTLED)),
        }
    return {
        "basins": basins,
        "rollouts": int(r.basin.size),
        "steps": r.steps,
        "stable_equilibrium": r.q_min.tolist(),
        "energy_barrier_J": r.barrier - r.e_min,
        "undamped_energy_drift_max_J": float(np.max(np.abs(r.E_und - r.E_und[:, :1]))),
    }


# ------------------------------------------------------------------ figures


def _basin_colours(basin):
    """(cmap, norm, kmax): distinct hues, neighbouring k far apart (golden-ratio order)."""
    ks = np.unique(basin[basin > UNSETTLED])
    kmax = max(1, int(np.max(np.abs(ks))) if ks.size else 1)
    hsv = plt.get_cmap("hsv")
    colors = ["#d0d0d0"] + [
        matplotlib.colors.to_hex(0.55 * np.asarray(hsv((0.58 + 0.618034 * v) % 1.0)[:3]) + 0.45)
        for v in range(-kmax, kmax + 1)
    ]
    cmap = ListedColormap(colors)
    return cmap, BoundaryNorm(np.arange(-kmax - 1.5, kmax + 1.5), cmap.N), kmax


def _equilibrium_marks(ax, r: PortraitResult):
    pl = r.plane
    kk = np.arange(
        math.floor((pl.q_lo - pl.centre) / (2 * PI)) - 1,
        math.ceil((pl.q_hi - pl.centre) / (2 * PI)) + 2,
    )
    st, sd = pl.centre + 2 * PI * kk, pl.centre + PI + 2 * PI * kk
    st, sd = st[(st >= pl.q_lo) & (st <= pl.q_hi)], sd[(sd >= pl.q_lo) & (sd <= pl.q_hi)]
    ax.plot(st, 0 * st, "o", ms=7, mfc="k", mec="w", mew=1.0, zorder=5, label="stable (hanging)")
    up = "saddle (upright)" if pl.n == 1 else "unstable (upright)"
    ax.plot(sd, 0 * sd, "X", ms=8, mfc="w", mec="k", mew=1.0, zorder=5, label=up)


def _panel(ax, r: PortraitResult, p_i: int, cmap, norm, kmax, wrap: bool):
    pl = r.plane
    lab = np.where(r.basin[p_i] == UNSETTLED, -kmax - 1, r.basin[p_i])
    mesh = ax.pcolormesh(
        r.qs, r.vs, lab.T, cmap=cmap, norm=norm, shading="nearest", rasterized=True
    )
    F = r.field[p_i]
    v_grid = np.broadcast_to(r.field_v[None, :], F.shape).T
    ax.streamplot(
        r.field_q, r.field_v, v_grid, F.T, density=1.1, color="0.45", linewidth=0.5, arrowsize=0.7
    )
    n_draw = r.trajectory_samples
    for i in range(r.traj.q.shape[1]):
        x, y = r.traj.q[p_i, i, :n_draw, pl.j], r.traj.qd[p_i, i, :n_draw, pl.j]
        if wrap:
            x, y = break_wraps(np.asarray(rbx.core.wrap_angle(x, centre=pl.centre)), y)
        ax.plot(x, y, color=trajectory_color, lw=0.8, alpha=0.9)
        ax.plot(x[0], y[0], "o", color=trajectory_color, ms=3)
    if r.separatrix_rate is not None:
        th = np.linspace(pl.q_lo, pl.q_hi, 800)
        sep = 2 * r.separatrix_rate * np.abs(np.cos(th / 2))
        ax.plot(th, sep, "--", color="k", lw=1.1, label="separatrix, b = 0")
        ax.plot(th, -sep, "--", color="k", lw=1.1)
    at_rest = np.allclose(pl.oq, r.q_min[list(pl.others)]) and not pl.oqd.any()
    if r.kind == "pendulum" or at_rest:
        _equilibrium_marks(ax, r)
    ax.set_xlim(pl.q_lo, pl.q_hi)
    ax.set_ylim(pl.v_lo, pl.v_hi)
    pi_ticks(ax, pl.q_lo, pl.q_hi)
    ax.set_title(f"b = {r.damping[p_i]:g} N·m·s/rad")
    return mesh


def _portrait_figure(r: PortraitResult, wrap: bool):
    P, pl = len(r.damping), r.plane
    cmap, norm, kmax = _basin_colours(r.basin)
    fig, axes = plt.subplots(
        1, P, figsize=(4.6 * P + 1.0, 4.4), sharey=True, squeeze=False, layout="constrained"
    )
    sym = "θ" if r.kind == "pendulum" else f"q{pl.j + 1}"
    for p_i in range(P):
        mesh = _panel(axes[0, p_i], r, p_i, cmap, norm, kmax, wrap)
        axes[0, p_i].set_xlabel(f"{sym} [rad]")
    axes[0, 0].set_ylabel(f"{sym}̇ [rad/s]" if r.kind == "pendulum" else f"q̇{pl.j + 1} [rad/s]")
    levels = np.arange(-kmax, kmax + 1)
    cb = fig.colorbar(mesh, ax=axes[0, :].tolist(), fraction=0.03, pad=0.01)
    step = max(1, round(kmax / 5))
    cb.set_ticks([-kmax - 1, *levels[::step]])
    cb.set_ticklabels(["unsettled"] + [f"{v:d}" for v in levels[::step]])
    at = "" if pl.centre == 0 else f"{pl.centre:.2f} + "
    cb.set_label(f"basin index k (settles at {sym} = {at}2πk)")
    handles, names = axes[0, -1].get_legend_handles_labels()
    handles += [
        plt.Line2D([], [], color=trajectory_color, lw=0.9, marker="o", ms=3),
        plt.Line2D([], [], color="0.45", lw=0.5),
    ]
    names += ["trajectories (dot: start)", "vector field (streamlines)"]
    fig.legend(
        handles, names, loc="outside lower center", ncol=len(names), frameon=False, fontsize=8.5
    )
    if r.kind == "pendulum":
        what, sub = "Damped pendulum", ""
    elif r.kind == "robot":
        what = f"{r.name}: {r.coordinate_names[pl.j]} plane"
        held = ", ".join(
            f"{r.coordinate_names[i]}({q:.2f}, {v:.2f})"
            for i, q, v in zip(pl.others, pl.oq, pl.oqd, strict=True)
        )
        sub = f"\nstarts of the other free joint (q, q̇): {held}" if held else ""
    else:
        what = f"2R arm, joint {pl.j + 1} plane"
        sub = f" (other joint starts at q={pl.oq.round(3).tolist()}, q̇={pl.oqd.tolist()})"
    fig.suptitle(f"{what}: phase portrait and basins of attraction{sub}")
    return fig


def _energy_figure(r: PortraitResult):
    """Energy along sample trajectories: undamped (conserved) and damped (decaying)."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    tt = r.traj0.t[0, 0]
    for i in range(len(r.e_idx)):
        ax[0].plot(tt, r.E_und[i] - r.E_und[i, 0], lw=1)
        ax[1].plot(tt, r.E_dmp[i], lw=1)
    ax[1].axhline(r.barrier, color="k", ls="--", lw=0.8, label="lowest saddle energy")
    ax[0].set_title("undamped (b = 0): energy error E(t) − E(0)")
    ax[1].set_title(f"damped (b = {r.damping[-1]:g}): energy E(t)")
    for a in ax:
        a.set_xlabel("t [s]")
    ax[0].set_ylabel("E − E₀ [J]")
    ax[1].set_ylabel("E [J]")
    ax[1].legend(frameon=False)
    fig.suptitle(
        f"{r.name}: mechanical energy along sample trajectories ({r.method}, dt={r.dt:g} s)"
    )
    fig.tight_layout()
    return fig


def figures(r: PortraitResult, run: rbx.run.Run):
    """phase_portrait.png (basins, field, trajectories; angles wrapped to (−π, π] with
    ``wrap``), energy.png, basins.npz and trajectories.npz."""
    run.save_figure(_portrait_figure(r, r.wrap), "phase_portrait.png")
    run.save_figure(_energy_figure(r), "energy.png")
    fields = ("damping", "basin", "q_final", "qd_final")
    run.save_fields("basins.npz", r, *fields, q=r.qs, qd=r.vs, energy_final=r.e_final)
    run.save_arrays("trajectories.npz", t=r.traj.t[0, 0], q=r.traj.q, qd=r.traj.qd)
    if r.motion is not None:
        run.save_motion(r.motion)


# ------------------------------------------------------------------ experiment
