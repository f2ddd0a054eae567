"""Optimise a Fourier excitation trajectory for identification (log det Fisher) within limits."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import option

from ._plotting import plt
from ._systems import SystemConfig

# Measured by benchmarks/precision.py against float64 (configs/excitation_design.toml).
FLOAT32_CAVEAT = (
    "float32 parameter standard deviations are off by up to 20 % of the float64 ones "
    "(14 of 27 metrics beyond 1e-3)"
)


@dataclasses.dataclass(frozen=True)
class Config:
    system: SystemConfig = option(SystemConfig(), doc="system and nominal params (prior guess)")
    harmonics: int = option(5, ge=1, doc="Fourier harmonics K")
    base_frequency: float = option(0.1, gt=0, doc="f [Hz]; the period is 1/f")
    n_samples: int = option(400, ge=20, doc="samples per period")
    q_limit: tuple[float, ...] = option((2.0,), gt=0, doc="|q| limit per joint [rad]")
    qd_limit: tuple[float, ...] = option((6.0,), gt=0, doc="|q̇| limit per joint [rad/s]")
    tau_limit: tuple[float, ...] = option((2.5,), gt=0, doc="|τ| limit per joint [N·m]")
    sine_amplitude: float = option(1.0, gt=0, doc="hand-picked sine amplitude [rad]")
    sine_frequency: float = option(0.5, gt=0, doc="hand-picked sine frequency [Hz]")
    criterion: str = option("logdet", choices=("logdet", "cond"))
    steps: int = option(400, ge=1, doc="Adam iterations")
    learning_rate: float = option(0.03, gt=0)
    torque_noise: float = option(0.05, gt=0, doc="σ_τ for the Monte-Carlo check [N·m]")
    monte_carlo: int = option(200, ge=10, doc="noise draws for the empirical std check")

    def __post_init__(self):
        self.system.require("excitation_design", "parameterization")


class ExcitationResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        names: parameter names (P,); theta: the prior guess θ (P,).
        t: sample times over one period (S,) [s].
        limits: (|q|, |q̇|, |τ|) limits per joint, each (n,).
        loss: Adam loss history (steps,).
        trajectories: ``{"sine" | "optimised": (q, q̇, τ)}``, each (S, n).
        scores: ``{"sine" | "optimised": metrics dict}`` (log det, condition
            number, worst limit violation, predicted and Monte-Carlo stds).
        torque_noise: σ_τ [N·m].
    """

    names: tuple[str, ...]
    theta: np.ndarray
    t: np.ndarray
    limits: tuple[np.ndarray, np.ndarray, np.ndarray]
    loss: np.ndarray
    trajectories: dict
    scores: dict
    torque_noise: float


def _sine(cfg: Config, n: int):
    """The hand-picked q = A sin(2π f t), a Fourier series with one harmonic."""
    k_sine = cfg.sine_frequency / cfg.base_frequency
    if abs(k_sine - round(k_sine)) > 1e-9 or round(k_sine) > cfg.harmonics:
        raise rbx.run.ConfigError(
            "sine_frequency must be an integer multiple (≤ harmonics) of base_frequency"
        )
    a = np.zeros((n, cfg.harmonics))
    a[:, int(round(k_sine)) - 1] = cfg.sine_amplitude * 2 * np.pi * cfg.sine_frequency
    return rbx.identification.FourierCoefficients(
        jnp.zeros(n), jnp.asarray(a), jnp.zeros((n, cfg.harmonics))
    )


def _score(cfg: Config, system, param, theta, c, t, q_limits, qdmax, taumax, seed):
    """Fisher metrics, predicted std and Monte-Carlo LS std of one excitation ``c``."""
    q, qd, qdd = rbx.identification.fourier_trajectory(c, t, base_frequency=cfg.base_frequency)
    m = rbx.identification.excitation_metrics(
        system, param, theta, q, qd, qdd, q_limits=q_limits, qd_max=qdmax, tau_max=taumax
    )
    F = rbx.identification.information_matrix(
        system, param, theta, q, qd, qdd, sigma=cfg.torque_noise
    )
    se = np.sqrt(np.diag(np.linalg.pinv(np.asarray(F))))
    # Monte Carlo: linear LS on noisy torques, empirical std per parameter
    Y = np.asarray(rbx.identification.regressor(system, param, theta, q, qd, qdd)).reshape(
        -1, len(theta)
    )
    tau = np.asarray(rbx.identification.predicted_torque(system, param, theta, q, qd, qdd)).reshape(
        -1
    )
    t0 = tau - Y @ np.asarray(theta)
    rng = np.random.default_rng(seed)
    est = np.array(
        [
            np.linalg.lstsq(
                Y, tau + cfg.torque_noise * rng.normal(size=tau.shape) - t0, rcond=None
            )[0]
            for _ in range(cfg.monte_carlo)
        ]
    )
    score = dict(
        logdet=float(m.logdet),
        condition_number=float(m.condition_number),
        max_violation=float(m.max_violation),
        predicted_std=dict(zip(param.names, map(float, se), strict=False)),
        empirical_std=dict(zip(param.names, map(float, est.std(0)), strict=False)),
    )
    return score, (np.asarray(q), np.asarray(qd), tau.reshape(-1, system.n_q))


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> ExcitationResult:
    """Optimise the excitation from a perturbed sine and score both against the sine."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed = ctx.dtype, ctx.seed
    system = cfg.system.system
    base = cfg.system.build_params()
    n = system.n_q
    param = cfg.system.module.parameterization(base)
    theta = jnp.asarray(param.initial, dtype)
    lim = lambda v: np.broadcast_to(np.asarray(v, float), (n,))
    qmax, qdmax, taumax = lim(cfg.q_limit), lim(cfg.qd_limit), lim(cfg.tau_limit)
    q_limits = np.stack([-qmax, qmax], 1)
    t = jnp.arange(cfg.n_samples, dtype=dtype) / (cfg.n_samples * cfg.base_frequency)
    sine = _sine(cfg, n)
    key = jax.random.PRNGKey(seed)
    init = sine._replace(b=0.3 * jax.random.normal(key, (n, cfg.harmonics)), a=sine.a * 0.8)
    best, hist = rbx.identification.design_excitation(
        system,
        param,
        theta,
        init,
        base_frequency=cfg.base_frequency,
        n_samples=cfg.n_samples,
        q_limits=q_limits,
        qd_max=qdmax,
        tau_max=taumax,
        criterion=cfg.criterion,
        steps=cfg.steps,
        learning_rate=cfg.learning_rate,
    )
    scores, trajs = {}, {}
    for name, c in (("sine", sine), ("optimised", best)):
        scores[name], trajs[name] = _score(
            cfg, system, param, theta, c, t, q_limits, qdmax, taumax, seed
        )
    return ExcitationResult(
        names=tuple(param.names),
        theta=np.asarray(theta),
        t=np.asarray(t),
        limits=(qmax, qdmax, taumax),
        loss=np.asarray(hist),
        trajectories=trajs,
        scores=scores,
        torque_noise=cfg.torque_noise,
    )


def summarize(r: ExcitationResult) -> dict:
    """Per excitation: log det, condition number, violation, stds; and the log det gain."""
    out = {name: dict(score) for name, score in r.scores.items()}
    out["logdet_gain"] = out["optimised"]["logdet"] - out["sine"]["logdet"]
    return out


def _trajectory_figure(r: ExcitationResult):
    n = r.trajectories["sine"][0].shape[1]
    gain = r.scores["optimised"]["logdet"] - r.scores["sine"]["logdet"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for name, (q, qd, tau) in r.trajectories.items():
        for ax, x, lab in zip(
            axes, (q, qd, tau), ("q [rad]", "q̇ [rad/s]", "τ [N·m]"), strict=False
        ):
            ax.plot(r.t, x[:, 0], label=name)
            ax.set_ylabel(lab + ("" if n == 1 else ", joint 1"))
    for ax, L in zip(axes, (lim[0] for lim in r.limits), strict=False):
        ax.axhline(L, color="k", ls=":", lw=0.8)
        ax.axhline(-L, color="k", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title(
        f"excitation: log det gain {gain:.2f}, cond "
        f"{r.scores['sine']['condition_number']:.3g} → "
        f"{r.scores['optimised']['condition_number']:.3g}"
    )
    axes[-1].set_xlabel("time [s]")
    return fig


def _uncertainty_figure(r: ExcitationResult):
    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(len(r.names))
    for j, name in enumerate(("sine", "optimised")):
        ax.bar(
            x + 0.4 * j,
            [
                r.scores[name]["empirical_std"][p] / abs(float(th))
                for p, th in zip(r.names, r.theta, strict=False)
            ],
            0.4,
            label=f"{name} (Monte Carlo)",
        )
    ax.set_yscale("log")
    ax.set_xticks(x + 0.2, r.names)
    ax.set_ylabel("relative std of LS estimate")
    ax.set_title(f"parameter uncertainty, σ_τ = {r.torque_noise} N·m")
    ax.legend()
    return fig


def figures(r: ExcitationResult, run: rbx.run.Run):
    """excitation.png (q, q̇, τ against the limits) and uncertainty.png (LS std per parameter)."""
    run.save_figure(_trajectory_figure(r), "excitation.png")
    run.save_figure(_uncertainty_figure(r), "uncertainty.png")
    designs = {f"{k}_q": v[0] for k, v in r.trajectories.items()}
    run.save_fields("trajectories.npz", r, "t", "loss", **designs)
