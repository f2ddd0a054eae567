"""A free rigid body tumbling in zero gravity: conservation and the intermediate-axis flip.

A box of mass m with principal moments I₁ < I₂ < I₃ (principal axes along its link
frame, centre of mass at its origin) is a floating-base robot with no joints
(``rbx.robots.load_urdf(..., floating_base=True)``); its state q = (p, quaternion),
v = (ν, ω) in the body frame. Without gravity or forces the energy E = ½ vᵀ M v and the
world momentum h_G = (P, L_G) are constant; integrated on SE(3) (RK4 in the exponential
chart) both hold to rounding and the quaternion stays unit. Spun near the intermediate
axis (ω ≈ ω₂ e₂ with a small perturbation), Euler's equations I ω̇ = (I ω) × ω make the
spin flip periodically (the tennis-racket or Dzhanibekov effect): ω₂ alternates between
±|ω₂| while ω₁, ω₃ pulse.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
from rbx.run import ConfigError, option, step_count

from ._plotting import plt
from ._timing import first_and_second_call


@dataclasses.dataclass(frozen=True)
class Config:
    mass: float = option(2.0, gt=0, doc="m [kg]")
    inertia: tuple[float, float, float] = option(
        (0.1, 0.2, 0.3), gt=0, length=3, doc="principal moments I₁, I₂, I₃ [kg·m²]"
    )
    omega0: tuple[float, float, float] = option(
        (0.01, 2.0, 0.0), length=3, doc="initial angular velocity, body frame [rad/s]"
    )
    velocity0: tuple[float, float, float] = option(
        (0.1, 0.0, 0.0), length=3, doc="initial velocity of the centre, body frame [m/s]"
    )
    dt: float = option(0.001, gt=0, le=0.1, doc="integration step [s]")
    duration: float = option(10.0, gt=0, le=1e4, doc="simulated time [s]")
    method: str = option("rk4", choices=tuple(rbx.sim.INTEGRATORS), doc="fixed-step integrator")
    save_every: int = option(1, ge=1, doc="keep every k-th step (must divide the step count)")

    def __post_init__(self):
        step_count(self.duration, self.dt, save_every=self.save_every)
        a, b, c = sorted(self.inertia)
        if a + b < c:
            raise ConfigError(
                f"inertia = {list(self.inertia)}: principal moments of a body satisfy the "
                f"triangle inequality I₁ + I₂ ≥ I₃ ({a} + {b} < {c})"
            )

    @property
    def steps(self) -> int:
        return step_count(self.duration, self.dt, save_every=self.save_every)


def box_urdf(mass: float, inertia) -> str:
    """The URDF of one link with its centre of mass at the origin and principal axes x, y, z."""
    i1, i2, i3 = (float(x) for x in inertia)
    return (
        f'<robot name="free_body"><link name="body"><inertial><mass value="{mass!r}"/>'
        f'<inertia ixx="{i1!r}" ixy="0" ixz="0" iyy="{i2!r}" iyz="0" izz="{i3!r}"/>'
        "</inertial></link></robot>"
    )


class FreeBodyResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        method, dt, steps; first_call_s, steady_s: wall times of the first (compiling)
            and a second rollout [s].
        arrays: t (S,) [s]; q (S, 7); v (S, 6); energy (S,) [J]; momentum (S, 6) h_G =
            (P, L_G) [kg·m/s, kg·m²/s]; quaternion_norm (S,).
    """

    method: str
    dt: float
    steps: int
    first_call_s: float
    steady_s: float
    arrays: dict


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> FreeBodyResult:
    """Roll the body out from the origin with (ν₀, ω₀); energy, momentum, quaternion norm."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype = ctx.dtype
    robot = rr.load_urdf(box_urdf(cfg.mass, cfg.inertia), floating_base=True, dtype=dtype)
    params = robot.params.replace(gravity=jnp.zeros(3, dtype))
    q0 = np.array([0, 0, 0, 0, 0, 0, 1], dtype)
    v0 = np.asarray([*cfg.velocity0, *cfg.omega0], dtype)
    kw = dict(dt=cfg.dt, steps=cfg.steps, method=cfg.method, save_every=cfg.save_every)
    if ctx.log:
        ctx.log(f"free body: {cfg.steps} {cfg.method} steps of dt = {cfg.dt} s on SE(3)")
    tr, first, steady = first_and_second_call(
        lambda: rbx.simulate(robot.system, params, q0, v0, **kw)
    )
    both = jax.jit(
        jax.vmap(
            lambda q, v: (
                rbx.total_energy(robot.system, params, q, v),
                rr.centroidal_momentum(robot, params, q, v),
            )
        )
    )
    E, H = (np.asarray(x) for x in both(tr.q, tr.qd))
    q = np.asarray(tr.q)
    arrays = dict(
        t=np.asarray(tr.t),
        q=q,
        v=np.asarray(tr.qd),
        energy=E,
        momentum=H,
        quaternion_norm=np.linalg.norm(q[:, 3:7], axis=1),
    )
    return FreeBodyResult(cfg.method, cfg.dt, cfg.steps, first, steady, arrays)


def _flips(omega_mid) -> int:
    """Sign changes of the intermediate-axis rate."""
    s = np.sign(omega_mid[np.abs(omega_mid) > 1e-3 * np.abs(omega_mid).max()])
    return int(np.sum(s[1:] != s[:-1]))


def summarize(r: FreeBodyResult) -> dict:
    """Drifts of energy (relative), momentum (absolute), quaternion norm; flips; times."""
    a = r.arrays
    E, H = a["energy"], a["momentum"]
    return {
        "steps": r.steps,
        "method": r.method,
        "simulate_first_call_s": r.first_call_s,
        "simulate_steady_state_s": r.steady_s,
        "energy_J": float(E[0]),
        "energy_drift_relative": float(np.max(np.abs(E - E[0])) / abs(E[0])),
        "linear_momentum_drift": float(np.max(np.abs(H[:, :3] - H[0, :3]))),
        "angular_momentum_drift": float(np.max(np.abs(H[:, 3:] - H[0, 3:]))),
        "quaternion_norm_error": float(np.max(np.abs(a["quaternion_norm"] - 1))),
        "intermediate_axis_flips": _flips(a["v"][:, 4]),
    }


def _spin_figure(r: FreeBodyResult):
    a, t = r.arrays, r.arrays["t"]
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    for i, lab in enumerate(("ω₁ (smallest I)", "ω₂ (intermediate I)", "ω₃ (largest I)")):
        ax.plot(t, a["v"][:, 3 + i], label=lab)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("body angular velocity [rad/s]")
    ax.set_title(f"free body near its intermediate axis: {_flips(a['v'][:, 4])} flips")
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def _conservation_figure(r: FreeBodyResult):
    a, t = r.arrays, r.arrays["t"]
    floor = np.finfo(float).tiny
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    E, H = a["energy"], a["momentum"]
    series = (
        ("|E − E₀| / E₀", np.abs(E - E[0]) / abs(E[0])),
        ("‖P − P₀‖∞ [kg·m/s]", np.max(np.abs(H[:, :3] - H[0, :3]), axis=1)),
        ("‖L − L₀‖∞ [kg·m²/s]", np.max(np.abs(H[:, 3:] - H[0, 3:]), axis=1)),
        ("| ‖quaternion‖ − 1 |", np.abs(a["quaternion_norm"] - 1)),
    )
    for lab, y in series:
        ax.semilogy(t[1:], np.maximum(y[1:], floor), lw=0.9, label=lab)
    ax.set_xlabel("time [s]")
    ax.set_title(f"invariants ({r.method}, dt = {r.dt:g} s, on SE(3))")
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def figures(r: FreeBodyResult, run: rbx.run.Run):
    """spin.png (the body rates: the flips) and conservation.png (drifts, log axis)."""
    run.save_figure(_spin_figure(r), "spin.png")
    run.save_figure(_conservation_figure(r), "conservation.png")
    run.save_arrays("trajectory.npz", **r.arrays)
