"""Slider-crank (1-RRPR): position, velocity ratio, torque capacity over q1, with singularities."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import slider_crank as sc

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Config:
    l1: float = option(1.0, gt=0, doc="distance A–C [m]")
    l2: float = option(0.5, gt=0, doc="crank length A–B [m]")
    actuator_speed_limit: float = option(0.2, gt=0, doc="max prismatic speed |q̇3| [m/s]")
    actuator_force: float = option(100.0, gt=0, doc="max prismatic force |f| [N]")
    singular_margin: float = option(0.05, gt=0, lt=1, doc="|sin q1| below this is near-singular")
    points: int = option(2001, ge=11, doc="samples of q1 over [−π, π]")


def run(cfg: Config, run: rbx.run.Run) -> dict:
    params = sc.Params(l1=cfg.l1, l2=cfg.l2)
    q1 = jnp.linspace(-jnp.pi, jnp.pi, cfg.points, dtype=run.dtype)

    @jax.jit
    @jax.vmap
    def evaluate(q1_):
        q3 = sc.inverse_position(params, q1_)
        q = jnp.stack([q1_, q3])
        # the generic closed-chain helper: Newton from a perturbed guess, autodiff ratio
        proj = sc.solve_position(params, jnp.stack([q1_, q3 * 1.2 + 0.1]), free=(1,))
        return dict(
            q3=q3,
            ratio=sc.velocity_ratio(params, q1_),
            ratio_ad=sc.velocity_ratio_autodiff(params, q),
            torque=sc.joint_torque(params, q1_, cfg.actuator_force),
            speed=sc.max_crank_speed(
                params, q1_, cfg.actuator_speed_limit, margin=cfg.singular_margin
            ),
            singular=sc.is_singular(params, q1_, margin=cfg.singular_margin),
            q3_newton=proj.q[1],
        )

    out = {k: np.asarray(v) for k, v in evaluate(q1).items()}
    q1n = np.asarray(q1)
    sing = out["singular"]
    exact_sing = np.array([-np.pi, 0.0, np.pi])
    dev_pos = float(np.abs(out["q3_newton"] - out["q3"]).max())
    dev_ratio = float(np.abs(out["ratio_ad"] - out["ratio"]).max())
    run.log(f"closed chain vs closed form: |Δq3| ≤ {dev_pos:.1e} m, |Δratio| ≤ {dev_ratio:.1e}")

    deg = np.degrees(q1n)
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))

    def shade(ax):
        ax.fill_between(
            deg,
            0,
            1,
            where=sing,
            color="C3",
            alpha=0.15,
            lw=0,
            transform=ax.get_xaxis_transform(),
            label=f"|sin q1| < {cfg.singular_margin:g}",
        )
        for s in exact_sing:
            ax.axvline(np.degrees(s), color="C3", lw=0.8, ls="--")
        ax.set_xlabel("crank angle $q_1$ [deg]")
        ax.set_xlim(-180, 180)
        ax.set_xticks(np.arange(-180, 181, 90))

    ax = axes[0]
    ax.plot(deg, out["q3"], label=r"$q_3 = \sqrt{l_1^2 + l_2^2 - 2 l_1 l_2 \cos q_1}$")
    ax.plot(deg[::50], out["q3_newton"][::50], "k.", ms=4, label="Newton projection")
    shade(ax)
    ax.set_ylabel("actuator length $q_3$ [m]")
    ax.set_title("position")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.plot(deg, out["ratio"], label=r"$l_1 l_2 \sin q_1 / q_3$")
    ax.plot(deg[::50], out["ratio_ad"][::50], "k.", ms=4, label="autodiff of the constraint")
    shade(ax)
    ax.set_ylabel(r"$\dot q_3 / \dot q_1$ [m/rad]")
    ax.set_title("velocity ratio")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.plot(deg, out["torque"], color="C2")
    shade(ax)
    ax.set_ylabel(r"$\tau_1$ [N·m]")
    ax.set_title(f"crank torque for f = {cfg.actuator_force:g} N (virtual work)")
    ax.axhline(0, color="0.5", lw=0.5)
    ax = axes[3]
    finite = np.isfinite(out["speed"])
    ax.semilogy(
        deg, np.where(finite, out["speed"], np.nan), color="C1", label="reached $|\\dot q_1|$"
    )
    shade(ax)
    ax.set_ylabel(r"$|\dot q_1|$ [rad/s]")
    ax.set_title(f"crank speed at |q̇3| = {cfg.actuator_speed_limit:g} m/s")
    ax.legend(fontsize=8, loc="upper center")
    fig.suptitle(
        f"slider-crank (1-RRPR), l1 = {cfg.l1:g} m, l2 = {cfg.l2:g} m; singular where sin q1 = 0"
    )
    fig.tight_layout()
    run.save_figure(fig, "slider_crank.png")
    run.save_arrays("slider_crank.npz", q1=q1n, **out)

    i_max = int(np.argmax(out["torque"]))
    return {
        "q3_min_m": float(out["q3"].min()),
        "q3_max_m": float(out["q3"].max()),
        "max_torque_Nm": float(out["torque"][i_max]),
        "q1_at_max_torque_deg": float(deg[i_max]),
        "max_velocity_ratio_m_per_rad": float(np.abs(out["ratio"]).max()),
        "min_crank_speed_rad_s": float(out["speed"][finite].min()),
        "near_singular_fraction": float(sing.mean()),
        "closed_chain_position_error_m": dev_pos,
        "closed_chain_ratio_error": dev_ratio,
    }
