"""Workspace of the RRP leg: the spherical shell between the prismatic limits."""

from __future__ import annotations

import dataclasses

import jax
import matplotlib
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import rrp_leg

from ._kinematics import LegLimits

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Config:
    limits: LegLimits = option(LegLimits(), doc="[limits] joint limits")
    samples: int = option(20000, ge=10, doc="joint-space samples drawn in the figure")
    monte_carlo: int = option(200000, ge=100, doc="box samples for the volume estimate")
    slice_halfwidth: float = option(0.03, gt=0, doc="half thickness of the y = 0 slice [m]")


def run(cfg: Config, run: rbx.run.Run) -> dict:
    dtype = run.dtype
    lo, hi = cfg.limits.lower.astype(dtype), cfg.limits.upper.astype(dtype)
    k1, k2 = jax.random.split(jax.random.PRNGKey(run.seed))
    Q = rrp_leg.sample_joints(k1, cfg.samples, lower=lo, upper=hi, dtype=dtype)
    P = np.asarray(jax.vmap(rrp_leg.fk)(Q))
    r = np.linalg.norm(P, axis=1)

    # Monte Carlo volume: box points that the analytic IK reaches within the limits
    rmax = float(hi[2])
    box = jax.random.uniform(k2, (cfg.monte_carlo, 3), dtype, -rmax, rmax)
    _, valid = jax.jit(jax.vmap(lambda p: rrp_leg.ik_analytic(p, lower=lo, upper=hi)))(box)
    reach = np.asarray(valid).any(axis=1)
    vol_mc = reach.mean() * (2 * rmax) ** 3
    vol_exact = cfg.limits.shell_volume()
    vol_se = np.sqrt(reach.mean() * (1 - reach.mean()) / cfg.monte_carlo) * (2 * rmax) ** 3
    run.log(f"volume {vol_exact:.4f} m³ (closed form), {vol_mc:.4f} ± {vol_se:.4f} (Monte Carlo)")

    fig = plt.figure(figsize=(15, 4.8))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    sc = ax.scatter(P[:, 0], P[:, 2], P[:, 1], c=np.asarray(Q[:, 2]), s=1, cmap="viridis")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_zlabel("y [m]")
    ax.set_title("foot positions fk(q), q uniform in the limits")
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.18, label="$q_3$ [m]")

    ax = fig.add_subplot(1, 3, 2)
    sl = np.abs(box[:, 1]) < cfg.slice_halfwidth
    b = np.asarray(box)[sl]
    ax.scatter(b[~reach[sl], 0], b[~reach[sl], 2], s=1, c="0.85", label="unreachable")
    ax.scatter(b[reach[sl], 0], b[reach[sl], 2], s=1, c="C0", label="reachable (analytic IK)")
    t = np.linspace(0, 2 * np.pi, 400)
    for rad, name in ((lo[2], r"$q_{3,\min}$"), (hi[2], r"$q_{3,\max}$")):
        ax.plot(rad * np.sin(t), rad * np.cos(t), "k--", lw=0.8)
        ax.annotate(name, (rad * np.sin(0.6), rad * np.cos(0.6)), fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"slice |y| < {cfg.slice_halfwidth:g} m")
    ax.legend(loc="lower right", markerscale=6, fontsize=8)

    ax = fig.add_subplot(1, 3, 3)
    ax.hist(r, bins=60, density=True, color="C1", alpha=0.8, label="samples")
    ax.axvline(lo[2], color="k", ls="--", lw=0.8)
    ax.axvline(hi[2], color="k", ls="--", lw=0.8)
    ax.set_xlabel("‖p‖ [m]")
    ax.set_ylabel("density")
    ax.set_title(
        f"radius = $q_3$ ∈ [{lo[2]:g}, {hi[2]:g}] m\n"
        f"volume {vol_exact:.3f} m³ (closed form), {vol_mc:.3f} m³ (MC)"
    )
    fig.suptitle(
        f"RRP leg workspace: q1 ∈ {list(cfg.limits.q1_deg)}°, q2 ∈ {list(cfg.limits.q2_deg)}°, "
        f"q3 ∈ {list(cfg.limits.q3)} m"
    )
    fig.tight_layout()
    run.save_figure(fig, "workspace.png")
    run.save_arrays("workspace.npz", q=np.asarray(Q), p=P)
    return {
        "radius_min_m": float(r.min()),
        "radius_max_m": float(r.max()),
        "volume_closed_form_m3": float(vol_exact),
        "volume_monte_carlo_m3": float(vol_mc),
        "volume_monte_carlo_stderr_m3": float(vol_se),
        "max_fk_norm_minus_q3": float(np.abs(r - np.abs(np.asarray(Q[:, 2]))).max()),
    }
