"""Energy-shaping swing-up gains trained by back-propagation through ``rbx.simulate``.

The controller is the switch of :func:`rbx.control.swing_up_controller`:
energy shaping τ = sat(k (E* − E) q̇_eff) outside the LQR ellipsoid
x̃ᵀ P x̃ < ρ about the upright, the LQR inside, clipped to ±u_max. The gains
g = (k, v_kick) (the energy gain and the floor on |q̇| that starts the
pumping from rest) are trained on the closed-loop cost

    L(g) = (1/B) Σ_b [ h Σ_{k<N} ℓ(x_k, τ_k) ],   ℓ = ½ (x − x*)ᵀ Q (x − x*) + ½ r τ²

(x* the upright, angles wrapped, B initial states near the hanging one) by
:func:`rbx.control.train_gains` (clipped Adam on log g). The LQR gain and ρ stay
at their design values: the switch condition has no gradient, and a gain
trained inside a fixed ρ loses the region's guarantee. Per horizon T the
experiment reports L_T, ‖∂L_T/∂g‖ and σ(T) = ‖∂x(T)/∂x(0)‖ with the
finite-time Lyapunov exponent λ = log σ / T
(:func:`rbx.control.horizon_diagnostic`): σ grows during the pumping (the
homoclinic orbit is unstable) and collapses once the LQR holds the upright.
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
from rbx.run import ConfigError, option, step_count
from rbx.systems import pendulum

from ._plotting import plt

UP = np.array([np.pi, 0.0])


@dataclasses.dataclass(frozen=True)
class Config:
    mass: float = option(0.546, gt=0, doc="m [kg]")
    length: float = option(0.5, gt=0, doc="l [m]")
    damping: float = option(0.05, ge=0, doc="viscous b [N·m·s/rad]")
    torque_limit: float = option(1.0, gt=0, doc="u_max [N·m] (m g l = 2.68 N·m: pumping)")
    gain: float = option(0.1, gt=0, doc="initial energy gain k [s/rad] (a cautious one)")
    kick_velocity: float = option(0.05, gt=0, doc="initial floor on |q̇| [rad/s]")
    lqr_q: tuple[float, float] = option((10.0, 1.0), gt=0, doc="LQR state weights")
    lqr_r: float = option(1.0, gt=0, doc="LQR input weight")
    q_weights: tuple[float, float] = option((1.0, 0.1), ge=0, doc="loss (θ, θ̇) weights Q")
    r_weight: float = option(0.1, ge=0, doc="loss input weight r")
    starts: tuple[tuple[float, float], ...] = option(
        ((0.0, 0.0), (0.2, 0.0), (-0.3, 0.5), (0.1, -0.4)), doc="initial (θ, θ̇) of the batch"
    )
    dt: float = option(0.01, gt=0, doc="RK4 step h [s]")
    horizon: float = option(6.0, gt=0, doc="training horizon T [s]")
    train_steps: int = option(100, ge=1, doc="Adam steps")
    learning_rate: float = option(0.05, gt=0, doc="Adam step on log g")
    clip_norm: float = option(2.0, gt=0, doc="global-norm clip of ∂L/∂log g")
    horizons: tuple[float, ...] = option(
        (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0), gt=0, doc="diagnostic horizons [s]"
    )

    def __post_init__(self):
        step_count(self.horizon, self.dt, keys=("horizon", "dt"))
        if any(len(s) != 2 for s in self.starts) or not self.starts:
            raise ConfigError(f"starts = {list(self.starts)}: need a list of [θ, θ̇] pairs")
        if list(self.horizons) != sorted(set(self.horizons)):
            raise ConfigError(f"horizons = {list(self.horizons)}: need increasing values")

    @property
    def steps(self) -> int:
        """The number of steps (:func:`rbx.run.step_count`)."""
        return step_count(self.horizon, self.dt, keys=("horizon", "dt"))


def _make(near, P, level, torque_limit, gains):
    """The controller of :func:`rbx.control.swing_up_controller` with the gains g."""
    far = control.energy_shaping_controller(
        pendulum.system,
        gain=gains["gain"],
        torque_limit=torque_limit,
        q_target=UP[:1],
        kick_velocity=gains["kick_velocity"],
    )
    sw = control.switching_controller(far, near, P=P, q_target=UP[:1], level=level)
    return control.torque_clipped(sw, torque_limit)


def _wrapped_rate(Q, r, x, u):
    e = jnp.concatenate([rbx.core.wrap_angle(x[:1] - jnp.pi), x[1:]])
    return 0.5 * e @ Q @ e + 0.5 * r * jnp.sum(u**2)


class Setup(NamedTuple):
    params: pendulum.Params
    make_controller: Partial  # gains -> controller
    rate: Partial  # ℓ(x, τ)
    x0: jnp.ndarray  # (B, 2)
    gains0: dict


def setup(cfg: Config) -> Setup:
    p = pendulum.Params(mass=cfg.mass, length=cfg.length, damping=cfg.damping)
    design = control.lqr_design(
        pendulum.system, p, q_eq=UP[:1], Q=jnp.asarray(cfg.lqr_q), R=jnp.array([cfg.lqr_r])
    )
    level = control.lqr_region_level(design, cfg.torque_limit)
    near = control.lqr_controller(design)
    make = Partial(_make, near, design.P, level, jnp.asarray(cfg.torque_limit))
    rate = Partial(_wrapped_rate, jnp.diag(jnp.asarray(cfg.q_weights)), jnp.asarray(cfg.r_weight))
    gains0 = {"gain": jnp.asarray(cfg.gain), "kick_velocity": jnp.asarray(cfg.kick_velocity)}
    return Setup(p, make, rate, jnp.asarray(cfg.starts, float), gains0)


def controller_cost(cfg: Config, s: Setup, steps: int | None = None):
    """controller ↦ L, the batch-mean closed-loop cost over ``steps`` (default: training)."""
    n = cfg.steps if steps is None else steps
    return lambda c: control.rollout_cost(
        pendulum.system, s.params, c, s.x0, dt=cfg.dt, steps=n, running_cost=s.rate
    )


class SwingUpGainsResult(NamedTuple):
    """What :func:`compute` returns (S training steps, H diagnostic horizons)."""

    gains0: dict
    gains: dict
    loss: np.ndarray  # (S,) L at each step's gains
    gradient_norm: np.ndarray  # (S,) unclipped ‖∂L/∂log g‖
    clip_norm: float
    loss_initial: float
    loss_trained: float
    before: control.HorizonDiagnostic
    after: control.HorizonDiagnostic
    t: np.ndarray  # closed-loop times of the first start
    q_initial: np.ndarray
    q_trained: np.ndarray
    train_s: float


def _rollout_q(cfg, s, g):
    tr = rbx.simulate(
        pendulum.system,
        s.params,
        s.x0[0, :1],
        s.x0[0, 1:],
        dt=cfg.dt,
        steps=int(round(max(cfg.horizons) / cfg.dt)),
        controller=s.make_controller(g),
    )
    return np.asarray(tr.t), np.asarray(tr.q[:, 0])


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> SwingUpGainsResult:
    ctx = rbx.run.Context() if ctx is None else ctx
    log = ctx.log
    s = setup(cfg)
    cost = controller_cost(cfg, s)
    t = time.perf_counter()
    train = jax.jit(
        lambda g: control.train_gains(
            cost,
            s.make_controller,
            g,
            steps=cfg.train_steps,
            learning_rate=cfg.learning_rate,
            clip_norm=cfg.clip_norm,
        )
    )
    out = jax.block_until_ready(train(s.gains0))
    train_s = time.perf_counter() - t
    L = jax.jit(lambda g: cost(s.make_controller(g)))
    L0, L1 = float(L(s.gains0)), float(L(out.theta))
    log(
        f"L: {L0:.4f} -> {L1:.4f} in {cfg.train_steps} steps ({train_s:.1f} s incl. compile); "
        f"gains {jax.tree.map(float, out.theta)}"
    )
    ks = tuple(int(round(T / cfg.dt)) for T in cfg.horizons)
    diag = jax.jit(
        lambda g: control.horizon_diagnostic(
            pendulum.system,
            s.params,
            s.make_controller,
            g,
            s.x0,
            dt=cfg.dt,
            horizon_steps=ks,
            running_cost=s.rate,
        )
    )
    before, after = diag(s.gains0), diag(out.theta)
    for name, d in (("initial", before), ("trained", after)):
        log(
            f"{name}: sigma(T) {np.array2string(np.asarray(d.sigma), precision=2)}, "
            f"FTLE {np.array2string(np.asarray(d.ftle), precision=2)} 1/s"
        )
    tq, q0 = _rollout_q(cfg, s, s.gains0)
    _, q1 = _rollout_q(cfg, s, out.theta)
    return SwingUpGainsResult(
        jax.tree.map(float, s.gains0),
        jax.tree.map(float, out.theta),
        np.asarray(out.loss),
        np.asarray(out.gradient_norm),
        cfg.clip_norm,
        L0,
        L1,
        jax.tree.map(np.asarray, before),
        jax.tree.map(np.asarray, after),
        tq,
        q0,
        q1,
        train_s,
    )


def _horizon_table(d: control.HorizonDiagnostic) -> list:
    return [
        {
            "horizon_s": float(T),
            "loss": float(L),
            "gradient_norm": float(g),
            "sigma": float(sg),
            "ftle_per_s": float(f),
        }
        for T, L, g, sg, f in zip(d.horizon, d.loss, d.gradient_norm, d.sigma, d.ftle, strict=True)
    ]


def summarize(r: SwingUpGainsResult) -> dict:
    """Losses and gains before/after, clipping count, and the per-horizon diagnostic."""
    return {
        "loss_initial": r.loss_initial,
        "loss_trained": r.loss_trained,
        "relative_decrease": (r.loss_initial - r.loss_trained) / r.loss_initial,
        "gains_initial": r.gains0,
        "gains_trained": r.gains,
        "clipped_steps": int(np.sum(r.gradient_norm > r.clip_norm)),
        "max_gradient_norm": float(np.max(r.gradient_norm)),
        "train_s_incl_compile": r.train_s,
        "horizons_initial": _horizon_table(r.before),
        "horizons_trained": _horizon_table(r.after),
    }


def _training_figure(r: SwingUpGainsResult):
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    ax[0].plot(r.loss, color="tab:blue")
    ax[0].set_xlabel("Adam step")
    ax[0].set_ylabel("L(g)")
    best = int(np.argmin(r.loss))
    ax[0].plot(best, r.loss[best], "o", color="tab:green", label="best (returned)")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"Loss {r.loss_initial:.2f} → {r.loss_trained:.2f}")
    ax[1].semilogy(r.gradient_norm, color="tab:red", label="‖∂L/∂log g‖ (unclipped)")
    ax[1].axhline(r.clip_norm, color="k", ls="--", lw=0.8, label="clip norm")
    ax[1].set_xlabel("Adam step")
    ax[1].legend(fontsize=8)
    ax[1].set_title("Gradient norm")
    ax[2].plot(r.t, r.q_initial, label=f"initial k = {r.gains0['gain']:.2f}")
    ax[2].plot(r.t, r.q_trained, label=f"trained k = {r.gains['gain']:.2f}")
    for up in (np.pi, -np.pi):  # both are the upright
        ax[2].axhline(up, color="k", lw=0.8, ls=":")
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("θ [rad]")
    ax[2].legend(fontsize=8)
    ax[2].set_title("Swing-up from the first start")
    return fig


def _horizon_figure(r: SwingUpGainsResult):
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for d, name in ((r.before, "initial gains"), (r.after, "trained gains")):
        ax[0].semilogy(d.horizon, d.sigma, marker="o", label=name)
        ax[1].plot(d.horizon, d.ftle, marker="o", label=name)
        ax[2].semilogy(d.horizon, d.gradient_norm, marker="o", label=name)
    ax[0].axhline(1e3, color="k", ls="--", lw=0.8, label="σ = 1e3")
    ax[0].set_ylabel("σ(T) = ‖∂x(T)/∂x(0)‖₂")
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set_ylabel("FTLE log σ / T [1/s]")
    ax[2].set_ylabel("‖∂L_T/∂g‖")
    for a in ax:
        a.set_xlabel("horizon T [s]")
        a.legend(fontsize=8)
    fig.suptitle("Exploding-gradient diagnostic per horizon")
    return fig


def figures(r: SwingUpGainsResult, run: rbx.run.Run):
    """training.png (loss, gradient norm, swing-ups) and horizons.png (σ, FTLE, ‖∂L_T/∂g‖)."""
    run.save_figure(_training_figure(r), "training.png")
    run.save_figure(_horizon_figure(r), "horizons.png")
    sigma = dict(sigma_initial=r.before.sigma, sigma_trained=r.after.sigma)
    run.save_fields(
        "swing_up_gains.npz", r, "loss", "gradient_norm", horizons=r.before.horizon, **sigma
    )
