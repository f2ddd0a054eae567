"""A ball thrown to hit a target after a bounce: Gauss–Newton through the contact rollout.

A ball (mass m, radius r, spinning about y) is thrown from (0, z₀) with velocity
(v_x, v_z); it bounces on the ground (Hunt–Crossley normal force, regularised Coulomb
friction, ``rbx.contact``) and must be at the target (x*, z*) at time T. The throw is
found by Gauss–Newton on the residual r(v) = (x(T), z(T)) − (x*, z*), its Jacobian by
forward-mode differentiation through the whole rollout, impact included. The run
reports the cost ½‖r‖² before and after, the number of bounces, and the check of that
Jacobian against central differences of the rollout at the optimum.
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
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._timing import compile_then_run


@dataclasses.dataclass(frozen=True)
class Config:
    mass: float = option(0.5, gt=0, doc="m [kg]")
    radius: float = option(0.1, gt=0, le=10.0, doc="r [m]")
    height: float = option(1.0, gt=0, doc="initial height of the centre z₀ [m]")
    spin: float = option(-10.0, doc="initial spin about y, ω_y [rad/s]")
    guess: tuple[float, float] = option((1.0, 0.5), length=2, doc="initial guess (v_x, v_z) [m/s]")
    target: tuple[float, float] = option((1.46, 0.37), length=2, doc="(x*, z*) of the centre [m]")
    stiffness: float = option(1e5, gt=0, doc="contact stiffness k [N/m^1.5]")
    damping: float = option(0.2, ge=0, doc="Hunt–Crossley damping c [s/m]")
    friction: float = option(0.5, ge=0, doc="Coulomb friction coefficient μ")
    slip_speed: float = option(0.2, gt=0, doc="friction regularisation ε [m/s]")
    dt: float = option(1e-4, gt=0, le=0.01, doc="integration step [s]")
    duration: float = option(1.0, gt=0, le=100.0, doc="T, the time at the target [s]")
    iterations: int = option(10, ge=1, le=1000, doc="Gauss–Newton iterations at most")

    def __post_init__(self):
        step_count(self.duration, self.dt)
        if self.height <= self.radius:
            raise ConfigError(
                f"height = {self.height}: the ball must start above the ground (> radius "
                f"{self.radius})"
            )

    @property
    def steps(self) -> int:
        return step_count(self.duration, self.dt)


class ThrowResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        guess, throw: (v_x, v_z) [m/s] before and after; cost_before, cost_after: ½‖r‖²
            [m²]; costs: the guess's, then after each Gauss–Newton iteration; bounces:
            contact intervals of the optimised throw; jacobian, jacobian_fd:
            ∂(x, z)(T)/∂(v_x, v_z) by autodiff and by central differences at the optimum;
            first_call_s, steady_s: the solve [s].
        arrays: t (S,); guess_path, throw_path (S, 2) the centre's (x, z) [m].
    """

    guess: tuple
    throw: tuple
    cost_before: float
    cost_after: float
    costs: np.ndarray
    bounces: int
    jacobian: np.ndarray
    jacobian_fd: np.ndarray
    first_call_s: float
    steady_s: float
    target: tuple
    radius: float
    arrays: dict


def _ball_urdf(mass: float, radius: float) -> str:
    i = 0.4 * mass * radius * radius
    return (
        f'<robot name="ball"><link name="ball"><inertial><mass value="{mass!r}"/>'
        f'<inertia ixx="{i!r}" ixy="0" ixz="0" iyy="{i!r}" iyz="0" izz="{i!r}"/>'
        "</inertial></link></robot>"
    )


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> ThrowResult:
    """Solve for the throw; check the rollout's Jacobian at the solution."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype = ctx.dtype
    robot = rr.load_urdf(_ball_urdf(cfg.mass, cfg.radius), floating_base=True, dtype=dtype)
    contacts = rc.robot_contacts(robot, [rc.Sphere("ball", cfg.radius)])
    system = rc.with_contact(robot.system, contacts)
    material = dict(
        stiffness=cfg.stiffness,
        damping=cfg.damping,
        friction=cfg.friction,
        slip_speed=cfg.slip_speed,
    )
    params = rc.WithContact(robot.params, rc.contact_params(contacts, dtype=dtype, **material))
    q0 = jnp.asarray([0.0, 0.0, cfg.height, 0.0, 0.0, 0.0, 1.0], dtype)
    target = jnp.asarray(cfg.target, dtype)

    def rollout(v):
        v0 = jnp.stack([v[0], 0.0, v[1], 0.0, cfg.spin, 0.0]).astype(dtype)
        return rbx.simulate(system, params, q0, v0, dt=cfg.dt, steps=cfg.steps)

    def residual(v):
        return rollout(v).q[-1, [0, 2]] - target

    def solve(v):
        return rbx.core.least_squares(
            residual, v, method="gauss_newton", steps=cfg.iterations, learning_rate=0.0
        )

    guess = jnp.asarray(cfg.guess, dtype)
    if ctx.log:
        ctx.log(f"throw: Gauss–Newton through {cfg.steps} rk4 steps of dt = {cfg.dt} s")
    (v, hist), first, steady = compile_then_run(solve, guess)
    # the paths of the guess, of the solution and of the solution moved by ±h along each
    # v_i (central differences, h relative to |v| ~ 1 m/s), in one program
    h = 1e-6
    steps = h * np.eye(2)
    points = jnp.concatenate([jnp.stack([guess, v]), v + steps, v - steps]).astype(dtype)
    paths = np.asarray(jax.jit(jax.vmap(lambda v: rollout(v).q[:, [0, 2]]))(points))
    guess_path, throw_path = paths[0], paths[1]
    r_before, r_after = paths[0, -1] - cfg.target, paths[1, -1] - cfg.target
    J = np.asarray(jax.jit(jax.jacfwd(residual))(v))
    J_fd = ((paths[2:4, -1] - paths[4:6, -1]) / (2 * h)).T
    # the guess's cost, then ½ mean(r²) after each Gauss–Newton iteration (NaN once it
    # stopped) as ½‖r‖²
    hist = np.asarray(hist)
    costs = np.r_[0.5 * r_before @ r_before, 2.0 * hist[np.isfinite(hist)]]
    touching = throw_path[:, 1] < cfg.radius
    bounces = int(np.sum(touching[1:] & ~touching[:-1]))
    t = np.arange(cfg.steps + 1) * cfg.dt
    return ThrowResult(
        tuple(np.asarray(guess).tolist()),
        tuple(np.asarray(v).tolist()),
        float(0.5 * r_before @ r_before),
        float(0.5 * r_after @ r_after),
        costs,
        bounces,
        J,
        J_fd,
        first,
        steady,
        tuple(cfg.target),
        cfg.radius,
        dict(t=t, guess_path=guess_path, throw_path=throw_path),
    )


def summarize(r: ThrowResult) -> dict:
    """The throw, the costs, the bounces, the Jacobian check, times."""
    err = np.max(np.abs(r.jacobian - r.jacobian_fd)) / np.max(np.abs(r.jacobian_fd))
    return {
        "throw_vx": r.throw[0],
        "throw_vz": r.throw[1],
        "cost_before_m2": r.cost_before,
        "cost_after_m2": r.cost_after,
        "iterations": int(r.costs.size - 1),
        "bounces": r.bounces,
        "jacobian_vs_central_differences_relative": float(err),
        "solve_first_call_s": r.first_call_s,
        "solve_steady_state_s": r.steady_s,
    }


def _throw_figure(r: ThrowResult):
    a = r.arrays
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    ax = axes[0]
    ax.plot(*a["guess_path"].T, "--", label=f"guess v = ({r.guess[0]:.2f}, {r.guess[1]:.2f}) m/s")
    ax.plot(*a["throw_path"].T, label=f"solution v = ({r.throw[0]:.3f}, {r.throw[1]:.3f}) m/s")
    ax.plot(*r.target, "kx", ms=10, mew=2, label="target at T")
    ax.axhline(r.radius, color="0.5", lw=0.8, label="centre height at touch-down")
    ax.axhline(0.0, color="k", lw=1.2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"ball centre, {r.bounces} bounce(s)")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.semilogy(np.arange(r.costs.size), np.maximum(r.costs, np.finfo(float).tiny), "o-")
    ax.set_xlabel("Gauss–Newton iteration (0: the guess)")
    ax.set_ylabel("½‖r‖² [m²]")
    ax.set_title("cost through the contact rollout")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def figures(r: ThrowResult, run: rbx.run.Run):
    """throw.png (paths of the guess and the solution; cost per iteration), paths.npz."""
    run.save_figure(_throw_figure(r), "throw.png")
    run.save_arrays("paths.npz", **r.arrays)
