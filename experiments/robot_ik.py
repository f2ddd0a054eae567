"""Pose IK of URDF robots over random reachable targets: success, statuses, iterations, errors.

For every (robot, link) case the targets are T* = T_link(q*) with q* drawn
uniformly within the joint limits ([−π, π] where a joint has none), so every
target is reachable. :func:`rbx.robots.solve_ik` solves them all in one call:
each target tries the ``nearest`` table configurations nearest its pose first,
then ``n_starts`` shared starts (:func:`rbx.robots.default_starts`). A
solve is a **success** when the returned q puts the link within
``success_position_m`` of p* and ``success_rotation_rad`` of R*, both
re-measured here from :func:`rbx.robots.link_poses` (rotation angle
θ = 2 arcsin(‖R − R*‖_F / 2√2), accurate near 0).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.robots as rr
from rbx.kinematics import IKStatus
from rbx.run import ConfigError, option

from ._plotting import plt
from ._robots import end_effector, load_robot
from ._timing import first_and_second_call


@dataclasses.dataclass(frozen=True)
class Config:
    robots: tuple[str, ...] = option(("ur5",), doc="shipped robot names or URDF paths")
    links: dict = option({}, doc="robot → list of links; a robot not listed: its end effector")
    targets: int = option(256, ge=1, doc="random reachable targets per (robot, link)")
    n_starts: int = option(
        63, ge=1, doc="shared starts after the nearest ones (the middle of the limits, then random)"
    )
    nearest: int = option(1, ge=0, doc="table configurations nearest each target, tried first")
    max_iters: int = option(30, ge=1, doc="Levenberg–Marquardt iteration cap per start")
    position_tol: float = option(1e-10, gt=0, doc="solver tolerance on the position [m]")
    rotation_tol: float = option(1e-10, gt=0, doc="solver tolerance on the rotation [rad]")
    success_position_m: float = option(1e-9, gt=0, doc="success: position error ≤ this [m]")
    success_rotation_rad: float = option(1e-9, gt=0, doc="success: rotation error ≤ this [rad]")
    slots: int = option(64, ge=1, doc="targets iterated side by side (throughput only)")

    def __post_init__(self):
        if not self.robots:
            raise ConfigError("robots: give at least one robot")
        if len(set(self.robots)) != len(self.robots):
            raise ConfigError(f"robots = {list(self.robots)}: a robot is listed twice")
        for spec, links in self.links.items():
            if spec not in self.robots:
                raise ConfigError(f"links.{spec}: not in robots = {list(self.robots)}")
            if (
                not isinstance(links, list)
                or not links
                or not all(isinstance(x, str) for x in links)
            ):
                raise ConfigError(f"links.{spec} = {links!r}: expected a list of link names")
        for spec, link in self.cases:
            robot = load_robot(spec, key="robots")
            try:
                robot.link_index(link)
            except ValueError as e:
                raise ConfigError(f"links.{spec}: {e}") from None

    @property
    def cases(self) -> list[tuple[str, str]]:
        """(robot spec, link) pairs, in config order."""
        out = []
        for spec in self.robots:
            default = [end_effector(spec, load_robot(spec, key="robots"))]
            out += [(spec, link) for link in self.links.get(spec, default)]
        return out


class IKCase(NamedTuple):
    """One (robot, link): targets (B, 4, 4), their q* (B, n), the solutions and timings."""

    robot: str
    link: str
    q_target: np.ndarray
    q: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    first_call_s: float
    steady_state_s: float


class RobotIKResult(NamedTuple):
    """What :func:`compute` returns: the cases and the success thresholds [m], [rad]."""

    cases: list
    success_position_m: float
    success_rotation_rad: float


def random_configurations(robot: rr.Robot, count: int, rng) -> np.ndarray:
    """``count`` configurations uniform within the limits ([−π, π] where unbounded), (B, n)."""
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    return rng.uniform(lo, hi, (count, robot.n_q))


def pose_errors(robot: rr.Robot, params, link: int, q, target):
    """‖p(q) − p*‖ [m] and θ = 2 arcsin(‖R(q) − R*‖_F / 2√2) [rad], each (B,)."""
    T = np.asarray(jax.vmap(lambda x: rr.link_poses(robot, params, x)[link])(jnp.asarray(q)))
    dp = np.linalg.norm(T[:, :3, 3] - target[:, :3, 3], axis=1)
    dR = np.linalg.norm(T[:, :3, :3] - target[:, :3, :3], axis=(1, 2))
    return dp, 2.0 * np.arcsin(np.minimum(dR / (2.0 * np.sqrt(2.0)), 1.0))


def _solve_case(cfg: Config, spec: str, link: str, rng, dtype, log) -> IKCase:
    robot = load_robot(spec, key="robots")
    li = robot.link_index(link)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), robot.params)
    q_star = random_configurations(robot, cfg.targets, rng).astype(dtype)
    poses = jax.jit(jax.vmap(lambda x: rr.link_pose(robot, params, x, li)))
    target = np.asarray(poses(jnp.asarray(q_star)))
    starts = rr.default_starts(robot, cfg.n_starts, seed=int(rng.integers(2**31)), dtype=dtype)
    solve = jax.jit(
        lambda T: rr.solve_ik(
            robot,
            T,
            li,
            starts=starts,
            nearest=cfg.nearest,
            max_iters=cfg.max_iters,
            position_tol=cfg.position_tol,
            rotation_tol=cfg.rotation_tol,
            slots=cfg.slots,
        )
    )
    T = jnp.asarray(target)
    res, first, steady = first_and_second_call(lambda: solve(T))
    res = jax.tree_util.tree_map(np.asarray, res)
    dp, dr = pose_errors(robot, params, li, res.q, target)
    if log:
        log(
            f"{robot.name}/{link}: {cfg.targets} targets, first call {first:.1f} s "
            f"(with compile), again {steady:.2f} s"
        )
    return IKCase(spec, link, q_star, res.q, res.status, res.iterations, dp, dr, first, steady)


def compute(cfg: Config, ctx: rbx.run.Context | None = None) -> RobotIKResult:
    """Draw targets and solve every (robot, link) case of ``cfg``."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed, log = ctx.dtype, ctx.seed, ctx.log
    rng = np.random.default_rng(seed)
    cases = [_solve_case(cfg, spec, link, rng, dtype, log) for spec, link in cfg.cases]
    return RobotIKResult(cases, cfg.success_position_m, cfg.success_rotation_rad)


def _success(r: RobotIKResult, c: IKCase) -> np.ndarray:
    return (c.position_error <= r.success_position_m) & (c.rotation_error <= r.success_rotation_rad)


def summarize(r: RobotIKResult) -> dict:
    """Per case: success rate, status counts, iterations, worst errors, solves/s; overall rate."""
    per = {}
    for c in r.cases:
        ok = _success(r, c)
        per[f"{c.robot}/{c.link}"] = {
            "targets": int(ok.size),
            "success_rate": float(ok.mean()),
            **{f"status_{s.name.lower()}": int(np.sum(c.status == s)) for s in IKStatus},
            "converged_but_not_success": int(np.sum((c.status == IKStatus.CONVERGED) & ~ok)),
            "iterations_mean": float(c.iterations.mean()),
            "iterations_max": int(c.iterations.max()),
            "position_error_max_success_m": float(c.position_error[ok].max()) if ok.any() else 0.0,
            "rotation_error_max_success_rad": float(c.rotation_error[ok].max())
            if ok.any()
            else 0.0,
            "first_call_s": c.first_call_s,
            "solves_per_s": ok.size / c.steady_state_s,
        }
    ok_all = np.concatenate([_success(r, c) for c in r.cases])
    return {
        "success_rate": float(ok_all.mean()),
        "success_position_m": r.success_position_m,
        "success_rotation_rad": r.success_rotation_rad,
        "cases": per,
    }


_STATUS_COLOURS = {"CONVERGED": "C2", "MAX_ITERS": "C1", "LOCAL_MINIMUM": "C3"}


def _success_figure(r: RobotIKResult):
    labels = [f"{c.robot}\n{c.link}" for c in r.cases]
    x = np.arange(len(r.cases))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.8 * len(r.cases) + 2), 5.0), layout="constrained")
    bottom = np.zeros(len(r.cases))
    for s in IKStatus:
        frac = np.array([np.mean(c.status == s) for c in r.cases])
        if frac.any():
            col = _STATUS_COLOURS.get(s.name, "0.4")
            ax.bar(x, frac, 0.55, bottom=bottom, color=col, alpha=0.35, label=f"status {s.name}")
            bottom += frac
    rate = np.array([_success(r, c).mean() for c in r.cases])
    ax.bar(x, rate, 0.25, color="C0", label="success (both errors ≤ thresholds)")
    for xi, v in zip(x, rate, strict=True):
        ax.text(xi, 1.03, f"success {v:.1%}", ha="center", fontsize=9)
    ax.set_xticks(x, labels)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("fraction of targets")
    fig.legend(loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    ax.set_title(
        f"IK success per link (position ≤ {r.success_position_m:g} m, "
        f"rotation ≤ {r.success_rotation_rad:g} rad)",
        fontsize=10,
    )
    return fig


def _iterations_figure(r: RobotIKResult):
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    top = max(int(c.iterations.max()) for c in r.cases)
    bins = np.arange(0.5, top + 1.5)
    for c in r.cases:
        ax.hist(c.iterations, bins=bins, histtype="step", lw=1.5, label=f"{c.robot}/{c.link}")
    ax.set_yscale("log")
    ax.set_xlabel("iterations of the starts up to the returned one")
    ax.set_ylabel("targets")
    ax.set_title("Levenberg–Marquardt iterations to stop")
    ax.legend(fontsize=8.5)
    ax.grid(alpha=0.3)
    return fig


def _errors_figure(r: RobotIKResult):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    floor = 1e-18
    for ax, key, thr, unit in (
        (axes[0], "position_error", r.success_position_m, "m"),
        (axes[1], "rotation_error", r.success_rotation_rad, "rad"),
    ):
        vals = [np.maximum(getattr(c, key), floor) for c in r.cases]
        lo, hi = np.log10(min(v.min() for v in vals)), np.log10(max(v.max() for v in vals))
        bins = np.logspace(lo - 0.1, max(hi, lo + 1) + 0.1, 50)
        for c, v in zip(r.cases, vals, strict=True):
            ax.hist(v, bins=bins, histtype="step", lw=1.5, label=f"{c.robot}/{c.link}")
        ax.axvline(thr, color="k", ls="--", lw=1, label=f"success threshold {thr:g} {unit}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"{key.replace('_', ' ')} [{unit}] (values below {floor:g} drawn at it)")
        ax.set_ylabel("targets")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("final pose error of every solve (re-measured from the link pose)")
    return fig


def figures(r: RobotIKResult, run: rbx.run.Run):
    """ik_success.png, ik_iterations.png and ik_errors.png."""
    run.save_figure(_success_figure(r), "ik_success.png")
    run.save_figure(_iterations_figure(r), "ik_iterations.png")
    run.save_figure(_errors_figure(r), "ik_errors.png")
    arrays = {}
    for i, c in enumerate(r.cases):
        for f in ("q_target", "q", "status", "iterations", "position_error", "rotation_error"):
            arrays[f"case{i}_{f}"] = getattr(c, f)
    run.save_arrays("robot_ik.npz", **arrays)
