"""Slider-crank (1-RRPR): position, velocity ratio, torque capacity over q1, with singularities."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.viz
from rbx.run import option
from rbx.systems import slider_crank as sc

from ._plotting import plt

# Measured by benchmarks/precision.py against float64 (slider_crank).
FLOAT32_CAVEAT = (
    "float32 closed-chain errors sit at float32 rounding (position error 1.2e-7 m against "
    "3.5e-13 m in float64)"
)


@dataclasses.dataclass(frozen=True)
class Config:
    l1: float = option(1.0, gt=0, doc="distance A–C [m]")
    l2: float = option(0.5, gt=0, doc="crank length A–B [m]")
    actuator_speed_limit: float = option(0.2, gt=0, doc="max prismatic speed |q̇3| [m/s]")
    actuator_force: float = option(100.0, gt=0, doc="max prismatic force |f| [N]")
    singular_margin: float = option(0.05, gt=0, lt=1, doc="|sin q1| below this is near-singular")
    points: int = option(2001, ge=11, doc="samples of q1 over [−π, π]")


class SliderCrankResult(NamedTuple):
    """What :func:`compute` returns: arrays over q1 ``(points,)`` [rad] of q3 [m], the
    velocity ratio q̇3/q̇1 [m/rad] (closed form ``ratio`` and by autodiff of the constraint
    ``ratio_ad``), the crank torque [N·m], the crank speed at the actuator speed limit
    [rad/s] (+inf where singular), the near-singular mask and q3 by Newton projection."""

    cfg: Config
    q1: np.ndarray
    q3: np.ndarray
    ratio: np.ndarray
    ratio_ad: np.ndarray
    torque: np.ndarray
    speed: np.ndarray
    singular: np.ndarray
    q3_newton: np.ndarray
    motion: rbx.viz.Motion | None = None


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> SliderCrankResult:
    """Closed forms and the generic closed-chain tools over q1 ∈ [−π, π]."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype = ctx.dtype
    params = sc.Params(l1=cfg.l1, l2=cfg.l2)
    q1 = jnp.linspace(-jnp.pi, jnp.pi, cfg.points, dtype=dtype)

    @jax.jit
    @jax.vmap
    def evaluate(q1_):
        q3 = sc.inverse_position(params, q1_)
        # the generic closed-chain helper: Newton from a perturbed guess, autodiff ratio
        proj = sc.solve_position(params, jnp.stack([q1_, q3 * 1.2 + 0.1]), free=(1,))
        return dict(
            q3=q3,
            ratio=sc.velocity_ratio(params, q1_),
            ratio_ad=sc.velocity_ratio_autodiff(params, jnp.stack([q1_, q3])),
            torque=sc.joint_torque(params, q1_, cfg.actuator_force),
            speed=sc.max_crank_speed(
                params, q1_, cfg.actuator_speed_limit, margin=cfg.singular_margin
            ),
            singular=sc.is_singular(params, q1_, margin=cfg.singular_margin),
            q3_newton=proj.q[1],
        )

    out = {k: np.asarray(v) for k, v in evaluate(q1).items()}
    # playback: the crank turning through the swept angles at 1 rad/s
    motion = rbx.viz.points_motion(
        lambda q: sc.points(params, q[0]),
        np.abs(np.asarray(q1) - float(q1[0])),
        np.asarray(q1)[:, None],
        names=sc.POINT_NAMES,
        segments=[(0, 1), (1, 2), (0, 2)],
        marked=1,
    )
    return SliderCrankResult(cfg=cfg, q1=np.asarray(q1), **out, motion=motion)


def summarize(r: SliderCrankResult) -> dict:
    """Stroke, peak torque and where it occurs, peak ratio, slowest crank speed, the
    near-singular fraction, and the gaps between the closed forms and the generic tools.

    With l1 = l2 the actuator length reaches 0 at q1 = 0, where the autodiff ratio is +inf
    (the constraint Jacobian 2 q3 vanishes): ``closed_chain_ratio_error`` is then inf and is
    written to metrics.json as null, listed under ``non_finite``."""
    i_max = int(np.argmax(r.torque))
    finite = np.isfinite(r.speed)
    return {
        "q3_min_m": float(r.q3.min()),
        "q3_max_m": float(r.q3.max()),
        "max_torque_Nm": float(r.torque[i_max]),
        "q1_at_max_torque_deg": float(np.degrees(r.q1[i_max])),
        "max_velocity_ratio_m_per_rad": float(np.abs(r.ratio).max()),
        "min_crank_speed_rad_s": float(r.speed[finite].min()) if finite.any() else float("inf"),
        "near_singular_fraction": float(r.singular.mean()),
        "closed_chain_position_error_m": float(np.abs(r.q3_newton - r.q3).max()),
        "closed_chain_ratio_error": float(np.abs(r.ratio_ad - r.ratio).max()),
    }


def _shade(ax, r: SliderCrankResult):
    deg = np.degrees(r.q1)
    ax.fill_between(
        deg,
        0,
        1,
        where=r.singular,
        color="C3",
        alpha=0.15,
        lw=0,
        transform=ax.get_xaxis_transform(),
        label=f"|sin q1| < {r.cfg.singular_margin:g}",
    )
    for s in (-180, 0, 180):
        ax.axvline(s, color="C3", lw=0.8, ls="--")
    ax.set_xlabel("crank angle $q_1$ [deg]")
    ax.set_xlim(-180, 180)
    ax.set_xticks(np.arange(-180, 181, 90))


def figures(r: SliderCrankResult, run: rbx.run.Run):
    """slider_crank.png: q3, the velocity ratio, the torque and the crank speed over q1."""
    deg, c = np.degrees(r.q1), r.cfg
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    axes[0].plot(deg, r.q3, label=r"$q_3 = \sqrt{l_1^2 + l_2^2 - 2 l_1 l_2 \cos q_1}$")
    axes[0].plot(deg[::50], r.q3_newton[::50], "k.", ms=4, label="Newton projection")
    axes[0].set(ylabel="actuator length $q_3$ [m]", title="position")
    axes[1].plot(deg, r.ratio, label=r"$l_1 l_2 \sin q_1 / q_3$")
    ad = np.where(np.isfinite(r.ratio_ad), r.ratio_ad, np.nan)
    axes[1].plot(deg[::50], ad[::50], "k.", ms=4, label="autodiff of the constraint")
    axes[1].set(ylabel=r"$\dot q_3 / \dot q_1$ [m/rad]", title="velocity ratio")
    axes[2].plot(deg, r.torque, color="C2")
    axes[2].axhline(0, color="0.5", lw=0.5)
    axes[2].set(ylabel=r"$\tau_1$ [N·m]", title=f"crank torque for f = {c.actuator_force:g} N")
    speed = np.where(np.isfinite(r.speed), r.speed, np.nan)
    axes[3].semilogy(deg, speed, color="C1", label="reached $|\\dot q_1|$")
    axes[3].set(
        ylabel=r"$|\dot q_1|$ [rad/s]",
        title=f"crank speed at |q̇3| = {c.actuator_speed_limit:g} m/s",
    )
    for ax in axes:
        _shade(ax, r)
    for ax in (axes[0], axes[1], axes[3]):
        ax.legend(fontsize=8)
    fig.suptitle(
        f"slider-crank (1-RRPR), l1 = {c.l1:g} m, l2 = {c.l2:g} m; singular where sin q1 = 0"
    )
    fig.tight_layout()
    run.save_figure(fig, "slider_crank.png")
    run.save_motion(r.motion)
    arrays = {k: v for k, v in r._asdict().items() if k not in ("cfg", "motion")}
    run.save_arrays("slider_crank.npz", **arrays)
