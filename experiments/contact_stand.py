"""A legged robot dropped onto the ground settles to a stance: compliant contact on its feet.

The floating-base robot (Solo-12 by default) starts ``drop_height`` above the ground with
its joints in a crouch held by PD, τ_j = −k_p (q_j − q_j,0) − k_d q̇_j; a sphere on each
foot meets the plane z = 0 with the Hunt–Crossley force and regularised Coulomb friction
of ``rbx.contact``. It falls, lands and comes to rest. At rest the feet carry the weight,

    Σ_feet λ_z = m g,

and the energy T + V + U_contact (U_contact = Σ k δ^(p+1)/(p+1), the feet's elastic
energy) only decreases, except for the work of the PD torques, which is reported with it.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.contact as rc
import rbx.robots as rr
import rbx.viz
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._robots import check_joint_values, load_robot
from ._timing import compile_then_run


@dataclasses.dataclass(frozen=True)
class Config:
    robot: str = option("solo12", doc="shipped robot or a URDF path (loaded with a floating base)")
    feet: tuple[str, ...] = option(
        ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"), doc="links that carry a contact sphere"
    )
    foot_radius: float = option(0.0175, gt=0, le=1.0, doc="contact sphere radius r [m]")
    drop_height: float = option(0.3, gt=0, le=10.0, doc="lowest foot's initial height [m]")
    q0: tuple[float, ...] | None = option(None, doc="joint posture held by PD; none: zeros")
    kp: float = option(5.0, ge=0, doc="PD stiffness on every joint [N·m/rad]")
    kd: float = option(0.1, ge=0, doc="PD damping on every joint [N·m·s/rad]")
    stiffness: float = option(1e5, gt=0, doc="contact stiffness k [N/m^1.5]")
    damping: float = option(2.0, ge=0, doc="Hunt–Crossley damping c [s/m]")
    friction: float = option(1.0, ge=0, doc="Coulomb friction coefficient μ")
    slip_speed: float = option(0.02, gt=0, doc="friction regularisation ε [m/s]")
    dt: float = option(2e-4, gt=0, le=0.01, doc="integration step [s]")
    duration: float = option(2.0, gt=0, le=100.0, doc="simulated time [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="fixed-step integrator")
    save_every: int = option(25, ge=1, doc="keep every k-th step (must divide the step count)")

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        robot = load_robot(self.robot, floating_base=True)
        missing = [f for f in self.feet if f not in robot.link_names]
        if missing or not self.feet:
            raise ConfigError(
                f"feet = {list(self.feet)}: {robot.name} has no link(s) {missing}; its links "
                f"are {list(robot.link_names)}"
            )
        check_joint_values(robot, "q0", self.q0)

    @property
    def steps(self) -> int:
        return step_count(self.duration, self.dt, save_every=self.save_every)


class StandResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        name, feet, method, dt, steps, mass [kg], weight [N]; first_call_s, steady_s [s].
        arrays: t (S,); q (S, n_q); v (S, n_v); base_height (S,) [m]; foot_force (S, F, 3)
            [N]; depth (S, F) [m]; energy (S,) T + V + U_contact [J]; pd_work (S,) the
            work the PD torques did since t = 0 [J].
    """

    name: str
    feet: tuple
    method: str
    dt: float
    steps: int
    mass: float
    weight: float
    first_call_s: float
    steady_s: float
    arrays: dict
    motion: rbx.viz.Motion | None = None


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> StandResult:
    """Drop the robot, roll it out with its feet in contact, and report forces and energy."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype = ctx.dtype
    robot = load_robot(cfg.robot, floating_base=True)
    contacts = rc.robot_contacts(robot, [rc.Sphere(f, cfg.foot_radius) for f in cfg.feet])
    system = rc.with_contact(robot.system, contacts)
    base = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), robot.params)
    material = dict(
        stiffness=cfg.stiffness,
        damping=cfg.damping,
        friction=cfg.friction,
        slip_speed=cfg.slip_speed,
    )
    params = rc.WithContact(base, rc.contact_params(contacts, dtype=dtype, **material))
    n = robot.n_joints
    joints0 = np.zeros(n) if cfg.q0 is None else np.asarray(cfg.q0, float)
    q_base = np.concatenate([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], joints0])
    feet = np.asarray(
        rc.contact_forces(contacts, robot.system, params, q_base, np.zeros(6 + n)).point
    )
    lift = cfg.drop_height - feet[:, 2].min()  # the lowest sphere's bottom at drop_height
    q0 = q_base.copy()
    q0[2] = lift
    q0, v0 = q0.astype(dtype), np.zeros(6 + n, dtype)
    hold = jnp.asarray(joints0, dtype)

    def pd(params, state, t):
        tau = -cfg.kp * (state.q[7:] - hold) - cfg.kd * state.qd[6:]
        return jnp.concatenate([jnp.zeros(6, tau.dtype), tau])

    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)
    if ctx.log:
        ctx.log(
            f"{robot.name} dropped from {cfg.drop_height} m onto the ground, "
            f"{len(cfg.feet)} foot contacts: {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s"
        )
    tr, first, steady = compile_then_run(
        lambda q0, v0: rbx.simulate(system, params, q0, v0, controller=pd, **kw), q0, v0
    )
    if not np.all(np.isfinite(np.asarray(tr.qd))):
        raise ConfigError(
            f"dt = {cfg.dt}: the rollout diverged (non-finite state); reduce dt, the contact "
            "stiffness, or raise slip_speed (the friction's time constant ε m/(μ λ_n) must "
            "exceed the step)"
        )

    @jax.jit
    @jax.vmap
    def report(q, v):
        f = rc.contact_forces(contacts, robot.system, params, q, v)
        energy = rbx.total_energy(system, params, q, v) + rc.contact_energy(contacts, params, q)
        power = jnp.dot(pd(params, rbx.State(q, v), 0.0), v)
        return f.force, f.depth, energy, power

    force, depth, energy, power = (np.asarray(x) for x in report(tr.q, tr.qd))
    t = np.asarray(tr.t)
    # the PD torques' work by the trapezoidal rule on the saved samples
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])
    m = float(rr.total_mass(robot, base))
    g = float(np.linalg.norm(np.asarray(base.gravity)))
    arrays = dict(
        t=t,
        q=np.asarray(tr.q),
        v=np.asarray(tr.qd),
        base_height=np.asarray(tr.q[:, 2]),
        foot_force=force,
        depth=depth,
        energy=energy,
        pd_work=work,
    )
    head = (robot.name, tuple(cfg.feet), cfg.method, cfg.dt, cfg.steps, m, m * g)
    return StandResult(*head, first, steady, arrays, _motion(robot, cfg, arrays, m * g))


FORCE_ARROW_M_PER_WEIGHT = 0.3
"""Playback arrows: a foot force equal to the robot's weight is drawn 0.3 m long."""


def _motion(robot, cfg, arrays, weight) -> rbx.viz.Motion:
    """The links, and each foot's contact force as an arrow from the sphere's lowest point."""
    m = rbx.viz.robot_motion(robot, arrays["t"], arrays["q"])
    force = arrays["foot_force"]
    feet = [robot.link_index(f) for f in cfg.feet]
    start = m.points[0][:, feet] - np.array([0.0, 0.0, cfg.foot_radius])
    end = start + force * (FORCE_ARROW_M_PER_WEIGHT / weight)
    arrows = np.stack([start, end], axis=2)[None]  # (1, T, feet, 2, 3)
    return rbx.viz.Motion(m.t, m.points, m.segments, m.names, m.labels, marked=-1, arrows=arrows)


def summarize(r: StandResult) -> dict:
    """Force balance and motion at the end, landing, energy, times."""
    a = r.arrays
    fz = a["foot_force"][:, :, 2].sum(axis=1)
    speed = np.abs(a["v"][-1]).max()
    return {
        "robot": r.name,
        "steps": r.steps,
        "total_mass_kg": r.mass,
        "weight_N": r.weight,
        "final_vertical_force_N": float(fz[-1]),
        "force_balance_error_relative": float(abs(fz[-1] - r.weight) / r.weight),
        "final_speed_max": float(speed),
        "final_base_height_m": float(a["base_height"][-1]),
        "peak_vertical_force_N": float(fz.max()),
        "max_penetration_m": float(a["depth"].max()),
        "feet_in_contact_at_end": int(np.sum(a["depth"][-1] > 0)),
        "energy_lost_J": float(a["energy"][0] - a["energy"][-1] + a["pd_work"][-1]),
        "simulate_first_call_s": r.first_call_s,
        "simulate_steady_state_s": r.steady_s,
    }


def _stand_figure(r: StandResult):
    a, t = r.arrays, r.arrays["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, layout="constrained")
    axes[0].plot(t, a["base_height"])
    axes[0].set_ylabel("base height [m]")
    axes[0].set_title(f"{r.name} dropped onto the ground, joints under PD")
    for i, nm in enumerate(r.feet):
        axes[1].plot(t, a["foot_force"][:, i, 2], lw=0.9, label=nm)
    axes[1].plot(t, a["foot_force"][:, :, 2].sum(1), "k", lw=1.2, label="Σ λ_z")
    axes[1].axhline(r.weight, color="k", ls="--", lw=0.8, label=f"m g = {r.weight:.2f} N")
    axes[1].set_ylabel("vertical foot force [N]")
    axes[1].set_ylim(0, 4 * r.weight)
    axes[1].legend(fontsize=8, ncol=3)
    axes[2].plot(t, a["energy"], label="T + V + U_contact")
    axes[2].plot(t, a["energy"] - a["pd_work"], label="… minus the PD torques' work")
    axes[2].set_ylabel("energy [J]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def figures(r: StandResult, run: rbx.run.Run):
    """stand.png (base height, foot forces against m g, energy) and trajectory.npz."""
    run.save_figure(_stand_figure(r), "stand.png")
    run.save_arrays("trajectory.npz", **r.arrays)
    run.save_motion(r.motion)
