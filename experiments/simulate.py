"""Simulate a system from an initial state: joint trajectory, energy with and without damping."""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import ConfigError, option

from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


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
        n = self.system.system.n_q
        for key in ("q0", "qd0"):
            v = getattr(self, key)
            if len(v) != n:
                raise ConfigError(
                    f"{key} = {list(v)!r}: {self.system.kind} has {n} coordinate(s) "
                    f"{list(self.system.system.coordinate_names)}, got {len(v)} values"
                )
        if self.steps < 1:
            raise ConfigError(f"duration = {self.duration} is shorter than one step dt = {self.dt}")
        if not math.isclose(self.steps * self.dt, self.duration, rel_tol=1e-9, abs_tol=1e-12):
            raise ConfigError(
                f"duration = {self.duration} is not a whole number of steps dt = {self.dt}"
            )
        if self.steps % self.save_every:
            raise ConfigError(
                f"save_every = {self.save_every} must divide the step count "
                f"duration/dt = {self.steps}"
            )

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


def _energies(system, params, tr):
    f = jax.vmap(
        lambda q, qd: (
            rbx.kinetic_energy(system, params, q, qd),
            rbx.potential_energy(system, params, q),
        )
    )
    T, V = f(tr.q, tr.qd)
    return np.asarray(T), np.asarray(V)


def run(cfg: Config, run: rbx.run.Run) -> dict:
    system, module = cfg.system.system, cfg.system.module
    params = cfg.system.build_params()
    dtype = run.dtype
    q0 = jnp.asarray(cfg.q0, dtype)
    qd0 = jnp.asarray(cfg.qd0, dtype)
    conservative = system.replace(generalized_force=None, name=f"{system.name} (undamped)")
    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)

    run.log(f"{system.name}: {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s")
    t0 = time.perf_counter()
    tr = jax.block_until_ready(rbx.simulate(system, params, q0, qd0, **kw))
    sim_time = time.perf_counter() - t0
    tr0 = jax.block_until_ready(rbx.simulate(conservative, params, q0, qd0, **kw))
    for name, traj in (("damped", tr), ("undamped", tr0)):
        if not np.all(np.isfinite(np.asarray(traj.q))):
            raise FloatingPointError(f"the {name} rollout diverged; reduce dt")
    T, V = _energies(system, params, tr)
    T0, V0 = _energies(system, params, tr0)
    E, E0 = T + V, T0 + V0
    # scale for the relative drift: the energy exchanged between T and V
    scale = float(np.max(T0) + np.ptp(V0)) or 1.0
    drift = float(np.max(np.abs(E0 - E0[0])))

    t = np.asarray(tr.t)
    names = system.coordinate_names
    arrays = dict(
        t=t,
        q=np.asarray(tr.q),
        qd=np.asarray(tr.qd),
        energy=E,
        kinetic_energy=T,
        potential_energy=V,
        q_undamped=np.asarray(tr0.q),
        qd_undamped=np.asarray(tr0.qd),
        energy_undamped=E0,
    )

    # -- joint trajectory
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for i, nm in enumerate(names):
        axes[0].plot(t, arrays["q"][:, i], label=nm)
        axes[1].plot(t, arrays["qd"][:, i], label=nm)
    axes[0].set_ylabel("angle [rad]")
    axes[1].set_ylabel("angular velocity [rad/s]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"{system.name}: joint trajectory ({cfg.method}, dt = {cfg.dt:g} s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    run.save_figure(fig, "trajectory.png")

    # -- energy
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    axes[0].plot(t, E, label="with damping/friction")
    axes[0].plot(t, E0, "--", label="without (conservative)")
    axes[0].set_ylabel("total energy E = T + V [J]")
    axes[0].legend()
    axes[0].set_title(f"{system.name}: energy over time")
    axes[1].plot(t, E0 - E0[0], color="C1")
    axes[1].set_ylabel("E(t) − E(0), undamped [J]")
    axes[1].set_xlabel("time [s]")
    axes[1].set_title(f"integrator drift: max |ΔE| / scale = {drift / scale:.2e}", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
    run.save_figure(fig, "energy.png")

    metrics = {
        "system": system.name,
        "steps": cfg.steps,
        "simulate_wall_time_s": sim_time,
        "final_q": arrays["q"][-1].tolist(),
        "final_qd": arrays["qd"][-1].tolist(),
        "energy_initial_J": float(E[0]),
        "energy_final_J": float(E[-1]),
        "energy_dissipated_J": float(E[0] - E[-1]),
        "energy_drift_undamped_abs_J": drift,
        "energy_scale_J": scale,
        "energy_drift_undamped_relative": drift / scale,
    }

    # -- end-effector path (systems with forward kinematics)
    if hasattr(module, "fk"):
        x = np.asarray(jax.vmap(lambda q: module.fk(params, q))(tr.q))
        arrays["end_effector"] = x
        fig, ax = plt.subplots(figsize=(6, 6))
        sc = ax.scatter(x[:, 0], x[:, 1], c=t, s=2, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="time [s]")
        for k, (style, lab) in ((0, ("k-o", "start")), (-1, ("r-o", "end"))):
            q = arrays["q"][k]
            p1 = (params.l1 * np.cos(q[0]), params.l1 * np.sin(q[0]))
            ax.plot(
                [0, p1[0], x[k, 0]], [0, p1[1], x[k, 1]], style, lw=2, ms=4, label=f"arm at {lab}"
            )
        reach = params.l1 + params.l2
        ax.set_xlim(-1.1 * reach, 1.1 * reach)
        ax.set_ylim(-1.1 * reach, 1.1 * reach)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m] (gravity along −y)")
        ax.set_title(f"{system.name}: end-effector path")
        ax.legend(loc="upper right")
        ax.grid(alpha=0.3)
        run.save_figure(fig, "end_effector_path.png")
        metrics["end_effector_final_m"] = x[-1].tolist()

    run.save_arrays("trajectory.npz", **arrays)
    return metrics
