"""Batched gradient-based IK of the RRP leg over random targets: success, iterations, speed."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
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
    targets: int = option(20000, ge=1, doc="random reachable targets (fk of uniform q)")
    unreachable: int = option(
        500, ge=0, doc="extra targets beyond the outer sphere (in directions the limits allow)"
    )
    tol: float = option(1e-10, gt=0, doc="IK tolerance on ‖p − fk(q)‖ [m]")
    max_iters: int = option(30, ge=1, doc="iteration cap")
    batch_size: int = option(32, ge=1, doc="targets per vmapped chunk")
    initial_guess: tuple[float, float, float] | None = option(
        None, doc="q0 [rad, rad, m]; none: the middle of the limits"
    )


def run(cfg: Config, run: rbx.run.Run) -> dict:
    dtype = run.dtype
    lo, hi = cfg.limits.lower.astype(dtype), cfg.limits.upper.astype(dtype)
    q0 = 0.5 * (lo + hi) if cfg.initial_guess is None else np.asarray(cfg.initial_guess, dtype)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(run.seed), 3)
    P_ok = rrp_leg.sample_workspace(k1, cfg.targets, lower=lo, upper=hi, dtype=dtype)
    # out-of-reach targets: directions inside the revolute limits, radius 1.05–1.5 q3,max,
    # so that the closest reachable point is the radial projection onto the outer sphere
    unit = jnp.asarray([1.0, 1.0, 0.0], dtype)
    d = rrp_leg.sample_workspace(
        k2,
        cfg.unreachable,
        lower=lo * unit + jnp.asarray([0, 0, 1], dtype),
        upper=hi * unit + jnp.asarray([0, 0, 1], dtype),
        dtype=dtype,
    )
    rad = jax.random.uniform(k3, (cfg.unreachable, 1), dtype, 1.05 * hi[2], 1.5 * hi[2])
    P = jnp.concatenate([P_ok, d * rad])
    reachable = np.arange(P.shape[0]) < cfg.targets

    tol = cfg.tol if dtype == np.float64 else max(cfg.tol, 1.2e-5)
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
            batch_size=cfg.batch_size,
        )
    )
    t0 = time.perf_counter()
    res = jax.block_until_ready(solve(P))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = jax.block_until_ready(solve(P))
    t_steady = time.perf_counter() - t0
    run.log(f"first call {t_first:.2f} s, steady {t_steady:.3f} s for {P.shape[0]} targets")

    status = np.asarray(res.status)
    iters = np.asarray(res.iterations)
    err = np.linalg.norm(np.asarray(jax.vmap(rrp_leg.fk)(res.q)) - np.asarray(P), axis=1)
    conv = status == rbx.kinematics.IKStatus.CONVERGED
    # for out-of-reach targets the closest point is the radial projection onto the shell
    closest_gap = np.abs(err - (np.linalg.norm(np.asarray(P), axis=1) - hi[2]))

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    ax = axes[0]
    bins = np.arange(0.5, cfg.max_iters + 1.5)
    ax.hist(iters[reachable], bins=bins, color="C0", alpha=0.8, label="reachable")
    if cfg.unreachable:
        ax.hist(iters[~reachable], bins=bins, color="C3", alpha=0.6, label="out of reach")
    ax.set_xlabel("iterations (residual + Jacobian evaluations)")
    ax.set_ylabel("targets")
    ax.set_yscale("log")
    ax.set_title("iterations to stop")
    ax.legend()
    ax = axes[1]
    floor = np.finfo(dtype).eps * 1e-2
    le = np.log10(np.maximum(err[reachable], floor))
    ax.hist(le, bins=60, color="C0")
    ax.axvline(np.log10(tol), color="k", ls="--", label=f"tol = {tol:g} m")
    ax.set_xlabel(r"$\log_{10}\,\|fk(q) - p^*\|$ [m]")
    ax.set_ylabel("targets")
    ax.set_title(f"final error, reachable targets ({conv[reachable].mean():.4%} converged)")
    ax.legend()
    ax = axes[2]
    names = [s.name.lower().replace("_", " ") for s in rbx.kinematics.IKStatus]
    x = np.arange(len(names))
    ax.bar(
        x - 0.2,
        [np.sum(status[reachable] == s) for s in rbx.kinematics.IKStatus],
        0.4,
        label="reachable",
    )
    ax.bar(
        x + 0.2,
        [np.sum(status[~reachable] == s) for s in rbx.kinematics.IKStatus],
        0.4,
        label="out of reach",
    )
    ax.set_xticks(x, names)
    ax.set_yscale("symlog")
    ax.set_ylabel("targets")
    ax.set_title(f"status; {P.shape[0] / t_steady:,.0f} solves/s (steady state)")
    ax.legend()
    fig.suptitle(
        f"RRP leg, Levenberg–Marquardt IK ({run.precision}), q0 = {np.round(q0, 3).tolist()}, "
        f"cap {cfg.max_iters}"
    )
    fig.tight_layout()
    run.save_figure(fig, "ik_sweep.png")
    run.save_arrays(
        "ik_sweep.npz",
        targets=np.asarray(P),
        q=np.asarray(res.q),
        status=status,
        iterations=iters,
        error=err,
        reachable=reachable,
    )
    out_ok = status[~reachable] == rbx.kinematics.IKStatus.UNREACHABLE
    return {
        "targets_reachable": int(reachable.sum()),
        "targets_out_of_reach": int((~reachable).sum()),
        "success_rate_reachable": float(conv[reachable].mean()),
        "max_error_converged_m": float(err[conv].max()) if conv.any() else 0.0,
        "iterations_mean_reachable": float(iters[reachable].mean()),
        "iterations_max_reachable": int(iters[reachable].max()),
        "unreachable_flagged_rate": float(out_ok.mean()) if cfg.unreachable else 1.0,
        "closest_point_gap_max_m": float(closest_gap[~reachable].max()) if cfg.unreachable else 0.0,
        "first_call_s": t_first,
        "steady_state_s": t_steady,
        "solves_per_s": P.shape[0] / t_steady,
    }
