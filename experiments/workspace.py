"""Workspace of the RRP leg: the spherical shell between the prismatic limits."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import rrp_leg

from ._kinematics import LegLimits
from ._plotting import plt

# Measured by benchmarks/precision.py against float64 (rrp_leg_workspace).
FLOAT32_CAVEAT = (
    "float32 Monte-Carlo volume differs by 0.3 % from float64 (other samples; the volume gap is "
    "2.3 standard errors against 1.5) and FK checks sit at float32 rounding (1.2e-7)"
)


@dataclasses.dataclass(frozen=True)
class Config:
    limits: LegLimits = option(LegLimits(), doc="[limits] joint limits")
    samples: int = option(20000, ge=10, doc="joint-space samples drawn in the figure")
    monte_carlo: int = option(200000, ge=100, doc="box samples for the volume estimate")
    slice_halfwidth: float = option(0.03, gt=0, doc="half thickness of the y = 0 slice [m]")


class WorkspaceResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        q ``(S, 3)``, p = fk(q) ``(S, 3)`` [m]: joint samples and foot positions;
        box ``(N, 3)`` [m], reach ``(N,)`` bool: Monte Carlo points of the cube
        [−q3,max, q3,max]³ and whether the analytic IK has a solution within the limits;
        lower, upper ``(3,)``; volume_exact, volume_mc, volume_se [m³].
    """

    q: np.ndarray
    p: np.ndarray
    box: np.ndarray
    reach: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    volume_exact: float
    volume_mc: float
    volume_se: float
    slice_halfwidth: float = 0.03


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> WorkspaceResult:
    """Sample fk over the limits; estimate the reachable volume by Monte Carlo (analytic IK)
    and compare it with the closed form (r³/3 · Δq1 · Δsin q2)."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed, log = ctx.dtype, ctx.seed, ctx.log
    lo, hi = cfg.limits.lower.astype(dtype), cfg.limits.upper.astype(dtype)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    Q = rrp_leg.sample_joints(k1, cfg.samples, lower=lo, upper=hi, dtype=dtype)
    P = np.asarray(jax.vmap(rrp_leg.fk)(Q))
    rmax = float(hi[2])
    box = jax.random.uniform(k2, (cfg.monte_carlo, 3), dtype, -rmax, rmax)
    _, valid = jax.jit(jax.vmap(lambda p: rrp_leg.ik_analytic(p, lower=lo, upper=hi)))(box)
    reach = np.asarray(valid).any(axis=1)
    frac = reach.mean()
    vol_mc = frac * (2 * rmax) ** 3
    vol_se = np.sqrt(frac * (1 - frac) / cfg.monte_carlo) * (2 * rmax) ** 3
    vol_exact = cfg.limits.shell_volume()
    if log:
        log(f"volume {vol_exact:.4f} m³ (closed form), {vol_mc:.4f} ± {vol_se:.4f} (Monte Carlo)")
    return WorkspaceResult(
        np.asarray(Q),
        P,
        np.asarray(box),
        reach,
        lo,
        hi,
        vol_exact,
        vol_mc,
        vol_se,
        cfg.slice_halfwidth,
    )


def summarize(r: WorkspaceResult) -> dict:
    """Radii of the samples (within [q3,min, q3,max]), ‖fk(q)‖ = |q3|, and the two volumes
    with the Monte Carlo standard error and their gap in standard errors."""
    rad = np.linalg.norm(r.p, axis=1)
    return {
        "radius_min_m": float(rad.min()),
        "radius_max_m": float(rad.max()),
        "volume_closed_form_m3": float(r.volume_exact),
        "volume_monte_carlo_m3": float(r.volume_mc),
        "volume_monte_carlo_stderr_m3": float(r.volume_se),
        "volume_gap_in_stderr": float(abs(r.volume_mc - r.volume_exact) / max(r.volume_se, 1e-300)),
        "max_fk_norm_minus_q3": float(np.abs(rad - np.abs(r.q[:, 2])).max()),
    }


def _slice_axes(ax, r: WorkspaceResult, halfwidth: float):
    sl = np.abs(r.box[:, 1]) < halfwidth
    b, reach = r.box[sl], r.reach[sl]
    ax.scatter(b[~reach, 0], b[~reach, 2], s=1, c="0.85", label="unreachable")
    ax.scatter(b[reach, 0], b[reach, 2], s=1, c="C0", label="reachable (analytic IK)")
    t = np.linspace(0, 2 * np.pi, 400)
    for rad, name in ((r.lower[2], r"$q_{3,\min}$"), (r.upper[2], r"$q_{3,\max}$")):
        ax.plot(rad * np.sin(t), rad * np.cos(t), "k--", lw=0.8)
        ax.annotate(name, (rad * np.sin(0.6), rad * np.cos(0.6)), fontsize=9)
    ax.set_aspect("equal")
    ax.set(xlabel="x [m]", ylabel="z [m]", title=f"slice |y| < {halfwidth:g} m")
    ax.legend(loc="lower right", markerscale=6, fontsize=8)


def figures(r: WorkspaceResult, run: rbx.run.Run):
    """workspace.png: the sampled shell (3-D), the y = 0 slice (|y| < slice_halfwidth),
    the radius histogram; workspace.npz."""
    fig = plt.figure(figsize=(15, 4.8))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    sc = ax.scatter(r.p[:, 0], r.p[:, 2], r.p[:, 1], c=r.q[:, 2], s=1, cmap="viridis")
    ax.set(xlabel="x [m]", ylabel="z [m]", zlabel="y [m]")
    ax.set_title("foot positions fk(q), q uniform in the limits")
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.18, label="$q_3$ [m]")
    _slice_axes(fig.add_subplot(1, 3, 2), r, r.slice_halfwidth)
    ax = fig.add_subplot(1, 3, 3)
    ax.hist(np.linalg.norm(r.p, axis=1), bins=60, density=True, color="C1", alpha=0.8)
    for v in (r.lower[2], r.upper[2]):
        ax.axvline(v, color="k", ls="--", lw=0.8)
    ax.set(xlabel="‖p‖ [m]", ylabel="density")
    ax.set_title(
        f"radius = $q_3$ ∈ [{r.lower[2]:g}, {r.upper[2]:g}] m\n"
        f"volume {r.volume_exact:.3f} m³ (closed form), {r.volume_mc:.3f} m³ (MC)"
    )
    deg = np.degrees
    fig.suptitle(
        f"RRP leg workspace: q1 ∈ {np.round(deg([r.lower[0], r.upper[0]]), 1).tolist()}°, "
        f"q2 ∈ {np.round(deg([r.lower[1], r.upper[1]]), 1).tolist()}°, "
        f"q3 ∈ {[float(r.lower[2]), float(r.upper[2])]} m"
    )
    fig.tight_layout()
    run.save_figure(fig, "workspace.png")
    run.save_arrays("workspace.npz", q=r.q, p=r.p)
