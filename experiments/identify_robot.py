"""Identify a robot arm's base inertial parameters and joint friction from MuJoCo data.

1. Base parameters β = K θ of the robot (:func:`rbx.robots.base_parameters`).
2. A Fourier excitation maximising log det of β's information within the joint
   position, velocity and torque limits (:func:`rbx.robots.design_robot_excitation`),
   designed at a wrong prior (masses × ``prior_mass_scale``).
3. The measurement: MuJoCo tracks it with known damping, armature and Coulomb
   friction (:mod:`rbx_experiments._mujoco_robot`; needs ``mujoco``, installed by
   the ``test`` extra); Gaussian noise σ_τ is added to the recorded torque.
4. Equation-error least squares of β with 95 % intervals, and the physically
   consistent log-Cholesky refinement (:func:`rbx.robots.fit_inertial_parameters`).
5. A held-out trajectory (another Fourier series, also from MuJoCo): torque RMSE
   of both fits and of the prior.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
from rbx.identification import FourierCoefficients, fourier_trajectory
from rbx.run import option

from ._mujoco_robot import fix_joints, measure
from ._plotting import plt

DATA = Path(__file__).resolve().parents[1] / "data" / "robots"
ROBOTS = {
    "ur5": (DATA / "ur5" / "ur5_robot.urdf", ()),
    "panda_arm": (DATA / "panda" / "panda.urdf", ("panda_finger_joint1", "panda_finger_joint2")),
}
STEP = 1e-3  # MuJoCo's step [s]


@dataclasses.dataclass(frozen=True)
class Config:
    robot: str = option("ur5", choices=tuple(ROBOTS), doc="shipped arm (Panda: fingers fixed)")
    harmonics: int = option(3, ge=1, doc="Fourier harmonics K")
    base_frequency: float = option(0.2, gt=0, doc="f [Hz]; one period 1/f is measured")
    design_samples: int = option(50, ge=10, doc="samples per period in the design")
    design_steps: int = option(150, ge=0, doc="Adam iterations of the design")
    start_spread: float = option(0.1, gt=0, doc="std of the start's harmonics a, b [rad/s]")
    learning_rate: float = option(0.05, gt=0)
    velocity_fraction: float = option(0.5, gt=0, le=1, doc="|q̇| ≤ fraction · URDF limit")
    torque_fraction: float = option(0.5, gt=0, le=1, doc="|τ| ≤ fraction · URDF effort")
    position_limit: float = option(3.0, gt=0, doc="|q| also ≤ this [rad] (URDF limits too)")
    posture: tuple[float, ...] = option((), doc="mean posture q0 [rad] (empty: mid of limits)")
    sample_rate: float = option(100.0, gt=0, le=1000, doc="recorded samples per second [Hz]")
    damping: float = option(0.5, ge=0, doc="true viscous damping of every joint [N·m·s/rad]")
    friction: float = option(1.0, ge=0, doc="true Coulomb friction of every joint [N·m]")
    armature: float = option(0.05, ge=0, doc="true armature of every joint [kg·m²]")
    torque_noise: float = option(0.2, gt=0, doc="σ_τ of the torque sensor [N·m]")
    prior_mass_scale: float = option(1.3, gt=0, doc="the prior's masses = scale × URDF")
    basis_samples: int = option(200, ge=20, doc="random states for the base parameters")


class RobotIdentification(NamedTuple):
    """What :func:`compute` returns (arrays NumPy)."""

    robot: object
    basis: object
    truth_beta: np.ndarray
    fit: object
    scores: dict  # {"initial" | "optimised": (logdet, max violation)}
    design_sv: np.ndarray  # singular values of the designed trajectory's base regressor
    measured: dict
    held_out: dict
    held_out_pred: dict  # {"least squares" | "consistent" | "prior": τ (T, n)}


def _robot(cfg: Config):
    path, fixed = ROBOTS[cfg.robot]
    text = fix_joints(path.read_text(), fixed)
    return text, rr.load_urdf(text)


def _limits(cfg: Config, robot):
    lo = np.maximum(robot.limits.lower, -cfg.position_limit)
    hi = np.minimum(robot.limits.upper, cfg.position_limit)
    return dict(
        q_limits=np.stack([lo, hi], 1),
        qd_max=cfg.velocity_fraction * robot.limits.velocity,
        tau_max=cfg.torque_fraction * robot.limits.effort,
    )


def _start(cfg: Config, robot, limits, seed, spread):
    rng = np.random.default_rng(seed)
    n, K = robot.n_q, cfg.harmonics
    mid = np.asarray(cfg.posture, float) if cfg.posture else limits["q_limits"].mean(1)
    return FourierCoefficients(
        jnp.asarray(mid),
        jnp.asarray(rng.normal(0, spread, (n, K))),
        jnp.asarray(rng.normal(0, spread, (n, K))),
    )


def _measure(cfg: Config, text, robot, coeffs, noise_seed):
    every = int(round(1.0 / (cfg.sample_rate * STEP)))
    t = jnp.arange(int(round(1.0 / (cfg.base_frequency * STEP)))) * STEP
    ref = fourier_trajectory(coeffs, t, base_frequency=cfg.base_frequency)
    n = robot.n_q
    m = measure(
        text,
        robot.joint_names,
        ref,
        damping=np.full(n, cfg.damping),
        friction=np.full(n, cfg.friction),
        armature=np.full(n, cfg.armature),
        timestep=STEP,
        every=every,
    )
    rng = np.random.default_rng(noise_seed)
    m["tau_true"] = m["tau"]
    m["tau"] = m["tau"] + cfg.torque_noise * rng.normal(size=m["tau"].shape)
    return m


def _design(cfg: Config, robot, prior, basis, limits, seed, steps, spread):
    """Optimised excitation from a random start (scaled into the limits) and both scores."""
    kw = dict(base_frequency=cfg.base_frequency, n_samples=cfg.design_samples, **limits)
    c0 = _start(cfg, robot, limits, seed, spread)
    c0, _ = rr.design_robot_excitation(robot, prior, basis, c0, steps=0, **kw)  # fit limits
    c = c0
    if steps > 0:
        c, _ = rr.design_robot_excitation(
            robot, prior, basis, c0, steps=steps, learning_rate=cfg.learning_rate, **kw
        )
    scores = {}
    for name, cc in (("initial", c0), ("optimised", c)):
        s = rr.excitation_score(robot, prior, basis, cc, **kw)
        scores[name] = (float(s.logdet), float(s.max_violation))
    return c, scores


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> RobotIdentification:
    """Design, measure (MuJoCo), fit, and predict a held-out trajectory."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed = ctx.dtype, ctx.seed
    if str(np.dtype(dtype)) != "float64":
        raise rbx.run.ConfigError("precision: identify_robot needs float64 (rank decisions)")
    text, robot = _robot(cfg)
    limits = _limits(cfg, robot)
    if cfg.posture and len(cfg.posture) != robot.n_q:
        raise rbx.run.ConfigError(f"posture: needs {robot.n_q} values, got {len(cfg.posture)}")
    basis = rr.base_parameters(robot, n_samples=cfg.basis_samples, seed=seed)
    prior = robot.params.replace(mass=robot.params.mass * cfg.prior_mass_scale)
    coeffs, scores = _design(
        cfg, robot, prior, basis, limits, seed, cfg.design_steps, cfg.start_spread
    )
    # held out: a random Fourier series (larger harmonics, scaled into the limits)
    held_coeffs, _ = _design(cfg, robot, prior, basis, limits, seed + 1, 0, spread=0.4)
    meas = _measure(cfg, text, robot, coeffs, seed)
    held = _measure(cfg, text, robot, held_coeffs, seed + 1)
    n = robot.n_q
    truth = robot.params.replace(
        damping=jnp.full(n, cfg.damping),
        friction=jnp.full(n, cfg.friction),
        armature=jnp.full(n, cfg.armature),
    )
    states = [meas[k] for k in ("q", "qd", "qdd", "tau")]
    fit = rr.fit_inertial_parameters(robot, basis, *states, prior=prior)
    W = rr.stacked_regressor(robot, prior, meas["q"], meas["qd"], meas["qdd"])
    Wb = np.asarray(basis.base_regressor(W))
    design_sv = np.linalg.svd(Wb / np.linalg.norm(Wb, axis=0), compute_uv=False)
    Wh = np.asarray(rr.stacked_regressor(robot, prior, held["q"], held["qd"], held["qdd"]))
    pred = {
        "least squares": np.asarray(basis.base_regressor(Wh)) @ np.asarray(fit.estimate.theta),
        "consistent": Wh @ np.asarray(fit.theta_consistent),
        "prior": Wh @ np.asarray(rr.parameter_vector(robot, prior)),
    }
    return RobotIdentification(
        robot=robot,
        basis=basis,
        truth_beta=np.asarray(basis.base(rr.parameter_vector(robot, truth))),
        fit=fit,
        scores=scores,
        design_sv=design_sv,
        measured=meas,
        held_out=held,
        held_out_pred={k: v.reshape(-1, n) for k, v in pred.items()},
    )


def summarize(r: RobotIdentification) -> dict:
    """Rank, base parameters with intervals and truth, coverage, fit and held-out RMSEs."""
    f, bp = r.fit, r.basis
    lo, hi = np.asarray(f.lower), np.asarray(f.upper)
    inside = (lo <= r.truth_beta) & (r.truth_beta <= hi)
    rmse = lambda e: float(np.sqrt(np.mean(e**2)))
    held = r.held_out
    return {
        "robot": r.robot.name,
        "n_parameters": int(bp.K.shape[1]),
        "rank": int(bp.rank),
        "unidentifiable": list(bp.unidentifiable),
        "excitation": {k: {"logdet": v[0], "max_violation": v[1]} for k, v in r.scores.items()},
        "samples": int(r.measured["q"].shape[0]),
        "base_parameters": [
            {
                "name": nm,
                "estimate": float(b),
                "lower": float(a),
                "upper": float(c),
                "consistent": float(bc),
                "truth": float(t),
            }
            for nm, b, a, c, bc, t in zip(
                bp.base_names,
                np.asarray(f.estimate.theta),
                lo,
                hi,
                np.asarray(f.base_consistent),
                r.truth_beta,
                strict=True,
            )
        ],
        "coverage_95": float(inside.mean()),
        "torque_rms_residual": {
            "least_squares": float(f.rms_ls),
            "consistent": float(f.rms_consistent),
        },
        "held_out_torque_rmse": {
            k: {"vs_measured": rmse(v - held["tau"]), "vs_noise_free": rmse(v - held["tau_true"])}
            for k, v in r.held_out_pred.items()
        },
    }


def _singular_value_figure(r: RobotIdentification):
    sv = r.basis.singular_values
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.semilogy(
        np.arange(1, len(sv) + 1),
        np.maximum(sv / sv[0], 1e-17),
        "o",
        ms=3,
        label="all P parameters, random states",
    )
    ax.semilogy(
        np.arange(1, len(r.design_sv) + 1),
        r.design_sv / r.design_sv[0],
        "s",
        ms=3,
        label="base parameters, designed excitation",
    )
    ax.axvline(r.basis.rank + 0.5, color="k", ls=":", lw=0.8)
    ax.text(r.basis.rank + 1, 1e-3, f"rank {r.basis.rank} of {len(sv)}", fontsize=9)
    ax.set_xlabel("index")
    ax.set_ylabel("σ_i / σ_1 (column-normalised regressor)")
    ax.set_title(f"{r.robot.name}: identifiability")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _interval_figure(r: RobotIdentification):
    f = r.fit
    se = np.asarray(f.estimate.std_error)
    err = (np.asarray(f.estimate.theta) - r.truth_beta) / se
    errc = (np.asarray(f.base_consistent) - r.truth_beta) / se
    x = np.arange(len(err))
    fig, ax = plt.subplots(figsize=(max(8, 0.16 * len(x)), 4))
    ax.axhspan(-1.96, 1.96, color="0.9", label="95 % interval")
    ax.plot(x, err, "o", ms=4, label="least squares")
    ax.plot(x, errc, "x", ms=4, label="physically consistent")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("base parameter index (names in metrics.json)")
    ax.set_ylabel("(estimate − truth) / std. error")
    inside = np.mean(np.abs(err) <= 1.96)
    ax.set_title(f"{r.robot.name}: base parameters vs truth ({100 * inside:.0f} % inside)")
    ax.legend(fontsize=8, loc="upper right")
    return fig


def _held_out_figure(r: RobotIdentification):
    held, n = r.held_out, r.robot.n_q
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.5 * n + 1), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(held["t"], held["tau"][:, j], color="0.6", lw=1, label="measured")
        for k, ls in (("least squares", "-"), ("consistent", "--"), ("prior", ":")):
            ax.plot(held["t"], r.held_out_pred[k][:, j], ls, lw=1, label=k)
        ax.set_ylabel(f"τ{j + 1} [N·m]")
    axes[0].legend(fontsize=8, ncol=4, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    axes[0].set_title(f"{r.robot.name}: held-out trajectory, torque prediction", pad=20)
    axes[-1].set_xlabel("time [s]")
    return fig


def figures(r: RobotIdentification, run: rbx.run.Run):
    """singular_values.png, base_parameters.png, held_out_torque.png."""
    run.save_figure(_singular_value_figure(r), "singular_values.png")
    run.save_figure(_interval_figure(r), "base_parameters.png")
    run.save_figure(_held_out_figure(r), "held_out_torque.png")
    run.save_arrays(
        "identification.npz",
        **{f"measured_{k}": v for k, v in r.measured.items()},
        **{f"held_out_{k}": v for k, v in r.held_out.items()},
        beta=np.asarray(r.fit.estimate.theta),
        beta_truth=r.truth_beta,
        theta_consistent=np.asarray(r.fit.theta_consistent),
    )
