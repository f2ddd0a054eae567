"""Batched gradient-based IK of the RRP leg over random targets: success, iterations, speed."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.viz
from rbx.kinematics import IKStatus
from rbx.run import option
from rbx.systems import rrp_leg

from ._kinematics import LegLimits
from ._plotting import plt
from ._timing import first_and_second_call

# Measured by benchmarks/precision.py against float64 (rrp_leg_ik_sweep).
FLOAT32_CAVEAT = (
    "float32 IK converges only to 1.2e-5 m (1e-10 m in float64), needs up to 22 iterations "
    "instead of 14, and the closest-point gap for unreachable targets is 5.8e-4 m (1e-12 m)"
)


@dataclasses.dataclass(frozen=True)
class Config:
    limits: LegLimits = option(LegLimits(), doc="[limits] joint limits")
    targets: int = option(20000, ge=1, doc="random reachable targets (fk of uniform q)")
    unreachable: int = option(
        500, ge=0, doc="extra targets beyond the outer sphere (in directions the limits allow)"
    )
    tol: float = option(1e-10, gt=0, doc="IK tolerance on ‖p − fk(q)‖ [m]")
    max_iters: int = option(30, ge=1, doc="iteration cap per start")
    restarts: int = option(4, ge=0, doc="restarts from random seeds of a start that fails")
    batch_size: int = option(32, ge=1, doc="targets per vmapped chunk")
    initial_guess: tuple[float, float, float] | None = option(
        None, doc="q0 [rad, rad, m]; none: the middle of the limits"
    )


class IKSweepResult(NamedTuple):
    """What :func:`compute` returns.

    Attributes:
        targets ``(B, 3)`` [m]; reachable ``(B,)`` bool (the first ``cfg.targets``);
        q ``(B, 3)``; status ``(B,)`` (:class:`rbx.kinematics.IKStatus`);
        iterations ``(B,)``; error ``(B,)`` ‖fk(q) − p*‖ [m];
        q0 ``(3,)``; q3_max [m]; tol [m]; first_call_s, steady_state_s [s].
    """

    targets: np.ndarray
    reachable: np.ndarray
    q: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    error: np.ndarray
    q0: np.ndarray
    q3_max: float
    tol: float
    first_call_s: float
    steady_state_s: float


def _targets(cfg: Config, key, lo, hi, dtype):
    """Reachable fk(q) targets, then targets at radius 1.05–1.5 q3,max in directions the
    revolute limits allow (so that the closest point is the radial projection)."""
    k1, k2, k3 = jax.random.split(key, 3)
    P_ok = rrp_leg.sample_workspace(k1, cfg.targets, lower=lo, upper=hi, dtype=dtype)
    unit, one = jnp.asarray([1.0, 1.0, 0.0], dtype), jnp.asarray([0, 0, 1], dtype)
    d = rrp_leg.sample_workspace(
        k2, cfg.unreachable, lower=lo * unit + one, upper=hi * unit + one, dtype=dtype
    )
    rad = jax.random.uniform(k3, (cfg.unreachable, 1), dtype, 1.05 * hi[2], 1.5 * hi[2])
    return jnp.concatenate([P_ok, d * rad])


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> IKSweepResult:
    """Solve every target with :func:`rbx.kinematics.ik_dls_batch`; time the first and a
    second (steady-state) call."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed, log = ctx.dtype, ctx.seed, ctx.log
    lo, hi = cfg.limits.lower.astype(dtype), cfg.limits.upper.astype(dtype)
    q0 = 0.5 * (lo + hi) if cfg.initial_guess is None else np.asarray(cfg.initial_guess, dtype)
    P = _targets(cfg, jax.random.PRNGKey(seed), lo, hi, dtype)
    tol = cfg.tol if np.dtype(dtype) == np.float64 else max(cfg.tol, 1.2e-5)
    solve = jax.jit(
        lambda P_: rbx.kinematics.ik_dls_batch(
            rrp_leg.screws,
            rrp_leg.M_home,
            P_,
            q0,
            lower=lo,
            upper=hi,
            tol=tol,
            max_iters=cfg.max_iters,
            restarts=cfg.restarts,
            batch_size=cfg.batch_size,
        )
    )
    res, t_first, t_steady = first_and_second_call(lambda: solve(P))
    if log:
        log(f"first call {t_first:.2f} s, steady {t_steady:.3f} s for {P.shape[0]} targets")
    err = np.linalg.norm(np.asarray(jax.vmap(rrp_leg.fk)(res.q)) - np.asarray(P), axis=1)
    return IKSweepResult(
        targets=np.asarray(P),
        reachable=np.arange(P.shape[0]) < cfg.targets,
        q=np.asarray(res.q),
        status=np.asarray(res.status),
        iterations=np.asarray(res.iterations),
        error=err,
        q0=np.asarray(q0),
        q3_max=float(hi[2]),
        tol=float(tol),
        first_call_s=t_first,
        steady_state_s=t_steady,
    )


def summarize(r: IKSweepResult) -> dict:
    """Success rate on reachable targets, statuses of the out-of-reach ones (all must be
    UNREACHABLE, at the radial projection onto the outer sphere), iterations and speed."""
    ok, out = r.reachable, ~r.reachable
    conv = r.status == IKStatus.CONVERGED
    # for out-of-reach targets the closest point is the radial projection onto the shell
    gap = np.abs(r.error - (np.linalg.norm(r.targets, axis=1) - r.q3_max))
    counts = {
        f"status_{s.name.lower()}_reachable": int(np.sum(r.status[ok] == s)) for s in IKStatus
    }
    return {
        "targets_reachable": int(ok.sum()),
        "targets_out_of_reach": int(out.sum()),
        "success_rate_reachable": float(conv[ok].mean()),
        **counts,
        "max_error_converged_m": float(r.error[conv].max()) if conv.any() else 0.0,
        "iterations_mean_reachable": float(r.iterations[ok].mean()),
        "iterations_max_reachable": int(r.iterations[ok].max()),
        "unreachable_flagged_rate": float(np.mean(r.status[out] == IKStatus.UNREACHABLE))
        if out.any()
        else 1.0,
        "closest_point_gap_max_m": float(gap[out].max()) if out.any() else 0.0,
        "first_call_s": r.first_call_s,
        "steady_state_s": r.steady_state_s,
        "solves_per_s": r.targets.shape[0] / r.steady_state_s,
    }


def _status_bars(ax, r: IKSweepResult):
    names = [s.name.lower().replace("_", " ") for s in IKStatus]
    x = np.arange(len(names))
    for sel, dx, lab in ((r.reachable, -0.2, "reachable"), (~r.reachable, 0.2, "out of reach")):
        ax.bar(x + dx, [np.sum(r.status[sel] == s) for s in IKStatus], 0.4, label=lab)
    ax.set_xticks(x, names, rotation=20)
    ax.set_yscale("symlog")
    ax.set_ylabel("targets")
    ax.set_title(f"status; {r.targets.shape[0] / r.steady_state_s:,.0f} solves/s (steady state)")
    ax.legend()


def figures(r: IKSweepResult, run: rbx.run.Run):
    """ik_sweep.png: iterations, final error of the reachable targets, statuses."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    bins = np.arange(0.5, r.iterations.max() + 1.5)
    axes[0].hist(r.iterations[r.reachable], bins=bins, color="C0", alpha=0.8, label="reachable")
    if (~r.reachable).any():
        axes[0].hist(
            r.iterations[~r.reachable], bins=bins, color="C3", alpha=0.6, label="out of reach"
        )
    axes[0].set(
        xlabel="iterations (residual + Jacobian evaluations, all starts)",
        ylabel="targets",
        yscale="log",
        title="iterations to stop",
    )
    axes[0].legend()
    conv = r.status[r.reachable] == IKStatus.CONVERGED
    floor = np.finfo(r.error.dtype).eps * 1e-2
    axes[1].hist(np.log10(np.maximum(r.error[r.reachable], floor)), bins=60, color="C0")
    axes[1].axvline(np.log10(r.tol), color="k", ls="--", label=f"tol = {r.tol:g} m")
    axes[1].set(
        xlabel=r"$\log_{10}\,\|fk(q) - p^*\|$ [m]",
        ylabel="targets",
        title=f"final error, reachable targets ({conv.mean():.4%} converged)",
    )
    axes[1].legend()
    _status_bars(axes[2], r)
    fig.suptitle(
        f"RRP leg, Levenberg–Marquardt IK with restarts, q0 = {np.round(r.q0, 3).tolist()}"
    )
    fig.tight_layout()
    run.save_figure(fig, "ik_sweep.png")
    fields = ("targets", "q", "status", "iterations", "error", "reachable")
    run.save_fields("ik_sweep.npz", r, *fields)
    run.save_motion(_motion(r))


def _motion(r: IKSweepResult) -> rbx.viz.Motion:
    """The leg moving from the start q0 to each target's solution (instants 0 and 1 s), the
    target a point of its own; the report and ``rbx view`` keep 16 of the targets."""
    B = r.q.shape[0]
    path = np.stack([np.broadcast_to(r.q0, r.q.shape), r.q], axis=1)  # (B, 2, 3)
    leg = rbx.viz.points_motion(
        rrp_leg.points, [0.0, 1.0], path, names=rrp_leg.POINT_NAMES, segments=[(0, 1)], up="z"
    )
    target = np.broadcast_to(r.targets[:, None, None, :], (B, 2, 1, 3))
    labels = [
        f"target {i} ({'reachable' if ok else 'out of reach'}, {IKStatus(int(s)).name})"
        for i, (ok, s) in enumerate(zip(r.reachable, r.status, strict=True))
    ]
    return rbx.viz.Motion(
        leg.t,
        np.concatenate([leg.points, target], axis=2),
        leg.segments,
        (*leg.names, "target"),
        labels,
        up="z",
        marked=1,
    )
