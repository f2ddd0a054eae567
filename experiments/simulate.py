"""Simulate a system from an initial state: joint trajectory, energy with and without damping."""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._systems import SystemConfig, system_motion

# Measured by benchmarks/precision.py against float64 (pendulum_simulate, planar_2r_simulate).
FLOAT32_CAVEAT = (
    "float32 energy-drift metrics measure float32 rounding, not the integrator: undamped drift "
    "4e-5 J (pendulum) and 8e-4 J (2R arm) against 2e-11 J and 3e-7 J in float64"
)


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="[system] kind and [system.params]")
    q0: tuple[float, ...] = option((1.0,), doc="initial coordinates [rad]")
    qd0: tuple[float, ...] = option((0.0,), doc="initial velocities [rad/s]")
    dt: float = option(0.001, gt=0, le=1.0, doc="integration step [s]")
    duration: float = option(10.0, gt=0, le=1e5, doc="simulated time [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="fixed-step integrator")
    save_every: int = option(1, ge=1, doc="keep every k-th step (must divide the step count)")

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        n = self.system.system.n_q
        for key in ("q0", "qd0"):
            v = getattr(self, key)
            if len(v) != n:
                raise ConfigError(
                    f"{key} = {list(v)!r}: {self.system.kind} has {n} coordinate(s) "
                    f"{list(self.system.system.coordinate_names)}, got {len(v)} values"
                )

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.duration, self.dt, save_every=self.save_every)


class SimulateResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        name: system name; coordinate_names; method, dt, steps.
        params: the system's params; has_fk: whether the system has ``fk``.
        sim_time_s: wall time of the (first, compiling) damped rollout [s].
        arrays: t, q, qd, energy, kinetic/potential energy, the undamped
            rollout (q_undamped, qd_undamped, energy_undamped) and, with
            forward kinematics, end_effector (S, 2) [m].
        drift: max |E(t) − E(0)| of the undamped rollout [J]; scale: the
            energy exchanged, max T + ptp V [J].
    """

    name: str
    coordinate_names: tuple
    method: str
    dt: float
    steps: int
    params: object
    has_fk: bool
    sim_time_s: float
    arrays: dict
    drift: float
    scale: float
    motion: rbx.viz.Motion | None = None


def _energies(system, params, tr):
    f = jax.vmap(
        lambda q, qd: (
            rbx.kinetic_energy(system, params, q, qd),
            rbx.potential_energy(system, params, q),
        )
    )
    T, V = f(tr.q, tr.qd)
    return np.asarray(T), np.asarray(V)


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> SimulateResult:
    """Damped and undamped rollouts from (q0, q̇0), their energies and the drift."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, log = ctx.dtype, ctx.log
    system, module = cfg.system.system, cfg.system.module
    params = cfg.system.build_params()
    q0, qd0 = jnp.asarray(cfg.q0, dtype), jnp.asarray(cfg.qd0, dtype)
    conservative = system.replace(generalized_force=None, name=f"{system.name} (undamped)")
    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)
    if log:
        log(f"{system.name}: {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s")
    t0 = time.perf_counter()
    tr = jax.block_until_ready(rbx.simulate(system, params, q0, qd0, **kw))
    sim_time = time.perf_counter() - t0
    tr0 = jax.block_until_ready(rbx.simulate(conservative, params, q0, qd0, **kw))
    for name, traj in (("damped", tr), ("undamped", tr0)):
        if not np.all(np.isfinite(np.asarray(traj.q))):
            raise FloatingPointError(f"the {name} rollout diverged; reduce dt")
    T, V = _energies(system, params, tr)
    T0, V0 = _energies(system, params, tr0)
    E0 = T0 + V0
    arrays = dict(
        t=np.asarray(tr.t),
        q=np.asarray(tr.q),
        qd=np.asarray(tr.qd),
        energy=T + V,
        kinetic_energy=T,
        potential_energy=V,
        q_undamped=np.asarray(tr0.q),
        qd_undamped=np.asarray(tr0.qd),
        energy_undamped=E0,
    )
    has_fk = hasattr(module, "fk")
    if has_fk:
        arrays["end_effector"] = np.asarray(jax.vmap(lambda q: module.fk(params, q))(tr.q))
    return SimulateResult(
        name=system.name,
        coordinate_names=system.coordinate_names,
        method=cfg.method,
        dt=cfg.dt,
        steps=cfg.steps,
        params=params,
        has_fk=has_fk,
        sim_time_s=sim_time,
        arrays=arrays,
        drift=float(np.max(np.abs(E0 - E0[0]))),
        scale=float(np.max(T0) + np.ptp(V0)) or 1.0,
        motion=system_motion(
            module, params, tr.t, np.stack([tr.q, tr0.q]), labels=("damped", "undamped")
        ),
    )


def summarize(r: SimulateResult) -> dict:
    """Final state, energy dissipated and the undamped energy drift (absolute and relative)."""
    a = r.arrays
    metrics = {
        "system": r.name,
        "steps": r.steps,
        "simulate_wall_time_s": r.sim_time_s,
        "final_q": a["q"][-1].tolist(),
        "final_qd": a["qd"][-1].tolist(),
        "energy_initial_J": float(a["energy"][0]),
        "energy_final_J": float(a["energy"][-1]),
        "energy_dissipated_J": float(a["energy"][0] - a["energy"][-1]),
        "energy_drift_undamped_abs_J": r.drift,
        "energy_scale_J": r.scale,
        "energy_drift_undamped_relative": r.drift / r.scale,
    }
    if r.has_fk:
        metrics["end_effector_final_m"] = a["end_effector"][-1].tolist()
    return metrics


def _trajectory_figure(r: SimulateResult):
    a = r.arrays
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for i, nm in enumerate(r.coordinate_names):
        axes[0].plot(a["t"], a["q"][:, i], label=nm)
        axes[1].plot(a["t"], a["qd"][:, i], label=nm)
    axes[0].set_ylabel("angle [rad]")
    axes[1].set_ylabel("angular velocity [rad/s]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"{r.name}: joint trajectory ({r.method}, dt = {r.dt:g} s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def _energy_figure(r: SimulateResult):
    a, t = r.arrays, r.arrays["t"]
    E0 = a["energy_undamped"]
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    axes[0].plot(t, a["energy"], label="with damping/friction")
    axes[0].plot(t, E0, "--", label="without (conservative)")
    axes[0].set_ylabel("total energy E = T + V [J]")
    axes[0].legend()
    axes[0].set_title(f"{r.name}: energy over time")
    axes[1].plot(t, E0 - E0[0], color="C1")
    axes[1].set_ylabel("E(t) − E(0), undamped [J]")
    axes[1].set_xlabel("time [s]")
    rel = r.drift / r.scale
    axes[1].set_title(f"integrator drift: max |ΔE| / scale = {rel:.2e}", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
    return fig


def _end_effector_figure(r: SimulateResult):
    a, p = r.arrays, r.params
    x = a["end_effector"]
    fig, ax = plt.subplots(figsize=(6, 6))
    sc = ax.scatter(x[:, 0], x[:, 1], c=a["t"], s=2, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="time [s]")
    for k, (style, lab) in ((0, ("k-o", "start")), (-1, ("r-o", "end"))):
        q = a["q"][k]
        p1 = (p.l1 * np.cos(q[0]), p.l1 * np.sin(q[0]))
        ax.plot([0, p1[0], x[k, 0]], [0, p1[1], x[k, 1]], style, lw=2, ms=4, label=f"arm at {lab}")
    reach = p.l1 + p.l2
    ax.set_xlim(-1.1 * reach, 1.1 * reach)
    ax.set_ylim(-1.1 * reach, 1.1 * reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (gravity along −y)")
    ax.set_title(f"{r.name}: end-effector path")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    return fig


def figures(r: SimulateResult, run: rbx.run.Run):
    """trajectory.png, energy.png and (with forward kinematics) end_effector_path.png."""
    run.save_figure(_trajectory_figure(r), "trajectory.png")
    run.save_figure(_energy_figure(r), "energy.png")
    if r.has_fk:
        run.save_figure(_end_effector_figure(r), "end_effector_path.png")
    run.save_arrays("trajectory.npz", **r.arrays)
    run.save_motion(r.motion)
