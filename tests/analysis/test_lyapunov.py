"""Lyapunov rates against closed forms, counterexample search, and the lyapunov_sweep experiment."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum, planar_2r

ROOT = Path(__file__).resolve().parents[2]
P = pendulum.Params(mass=1.2, length=0.6, damping=0.5, inertia=0.7)
MGL = 1.2 * 9.81 * 0.6


def energy(params, q, qd):
    return 0.5 * params.inertia * jnp.sum(qd**2) + MGL * jnp.sum(1 - jnp.cos(q))


def kinetic(params, q, qd):
    return 0.5 * params.inertia * jnp.sum(qd**2)


RNG = np.random.default_rng(0)
Q = jnp.asarray(RNG.uniform(-4, 4, (50, 1)))
QD = jnp.asarray(RNG.uniform(-6, 6, (50, 1)))


def test_energy_rate_is_minus_b_thetadot_squared():
    rate = jax.vmap(lambda q, qd: rbx.analysis.lyapunov_rate(pendulum.system, P, energy, q, qd))(
        Q, QD
    )
    np.testing.assert_allclose(rate, -0.5 * QD[:, 0] ** 2, rtol=1e-12, atol=1e-12)
    tau = 0.8
    rate = jax.vmap(
        lambda q, qd: rbx.analysis.lyapunov_rate(pendulum.system, P, energy, q, qd, tau=tau)
    )(Q, QD)
    np.testing.assert_allclose(rate, QD[:, 0] * (tau - 0.5 * QD[:, 0]), rtol=1e-12, atol=1e-12)


def test_rate_with_a_controller_and_on_the_2r_arm():
    ctrl = jax.tree_util.Partial(lambda params, s, t, k: -k * s.q, k=jnp.asarray(3.0))
    rate = rbx.analysis.lyapunov_rate(pendulum.system, P, energy, Q[0], QD[0], controller=ctrl)
    np.testing.assert_allclose(rate, QD[0, 0] * (-3.0 * Q[0, 0] - 0.5 * QD[0, 0]), rtol=1e-12)
    arm = planar_2r.Params(damping=(0.3, 0.7))
    E = lambda p, q, qd: rbx.total_energy(planar_2r.system, p, q, qd)
    q, qd = jnp.array([0.4, -1.1]), jnp.array([1.5, -0.6])
    rate = rbx.analysis.lyapunov_rate(planar_2r.system, arm, E, q, qd)
    np.testing.assert_allclose(rate, -(0.3 * 1.5**2 + 0.7 * 0.6**2), rtol=1e-12)
    with pytest.raises(ValueError, match="not both"):
        rbx.analysis.lyapunov_rate(
            pendulum.system, P, energy, Q[0], QD[0], tau=1.0, controller=ctrl
        )


BOX_Q, BOX_QD = (-math.pi, math.pi), (-20.0, 20.0)


def _grid(n):
    return rbx.sim.grid_states(list(BOX_Q), list(BOX_QD), (n, n))


def test_bad_candidate_has_counterexamples_refined_to_the_true_maximum():
    # V = ½Jθ̇²: V̇ = θ̇(−bθ̇ − mgl sin θ) > 0 where θ̇ sin θ < 0 and |θ̇| small enough;
    # its maximum over θ̇ ∈ [−20, 20] is mgl²/(4b) at θ = ∓π/2, θ̇ = ±mgl/(2b) (interior).
    s = _grid(7)
    cex = rbx.analysis.find_lyapunov_counterexamples(
        pendulum.system,
        P,
        kinetic,
        s.q,
        s.qd,
        tol=1e-9,
        ascent_steps=200,
        max_candidates=8,
        learning_rate=0.05,
        q_bounds=BOX_Q,
        qd_bounds=BOX_QD,
    )
    assert cex.n_checked == 49 and cex.n_positive_samples > 0 and cex.vdot.size > 0
    th, w = cex.q[:, 0], cex.qd[:, 0]
    np.testing.assert_allclose(cex.vdot, w * (-0.5 * w - MGL * np.sin(th)), rtol=1e-10)
    assert np.all(cex.vdot > 0) and np.all(np.diff(cex.vdot) <= 0)
    assert np.all(cex.vdot >= cex.vdot_start - 1e-12)
    true_max = MGL**2 / (4 * 0.5)
    assert cex.vdot[0] > 0.999 * true_max and cex.vdot[0] <= true_max * (1 + 1e-12)
    assert cex.vdot[0] > 1.05 * np.max(cex.vdot_start)  # the ascent improved on the grid
    assert abs(abs(th[0]) - math.pi / 2) < 0.02 and abs(abs(w[0]) - MGL / (2 * 0.5)) < 0.1
    assert np.all((th >= BOX_Q[0]) & (th <= BOX_Q[1]))


def test_good_candidate_has_no_counterexamples():
    s = _grid(41)
    cex = rbx.analysis.find_lyapunov_counterexamples(
        pendulum.system, P, energy, s.q, s.qd, tol=1e-9, ascent_steps=50
    )
    assert cex.vdot.size == 0 and cex.n_positive_samples == 0 and cex.n_checked == 41 * 41


@pytest.mark.slow
def test_lyapunov_sweep_experiment(tmp_path):
    from rbx.run._cli import run_config

    sets = [
        "grid=[41, 31]",
        "duration=20.0",
        "damping=[0.5, 1.5]",
        "candidate_grid=[31, 25]",
        "ascent_steps=20",
        "samples=2",
        "converged_energy=1e-2",
    ]
    out = run_config(ROOT / "configs/pendulum_lyapunov_sweep.toml", sets, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    assert m["vdot_le_0_holds"] and m["worst_vdot_violation_W"] <= m["vdot_tolerance_W"]
    assert m["worst_V_increase_per_step_J"] < 1e-8
    assert m["upright_is_stable"] is False
    assert m["upright_probe_converging_to_hanging"] == m["upright_probe_starts"] == 32
    assert m["upright_probe_still_near_upright"] == 0
    for b in ("b=0.5", "b=1.5"):
        per = m["per_damping"][b]
        assert per["max_vdot_error_vs_analytic_W"] < 1e-10
        # Almost all converge; what does not sits at the upright (the grid holds [±π, 0]).
        assert 0.99 < per["converged_fraction"] < 1.0
        assert per["not_converged_count"] == per["final_near_upright_count"] == 2
    assert m["candidates"]["energy"]["valid_lyapunov_on_box"] is True
    assert m["candidates"]["kinetic"]["valid_lyapunov_on_box"] is False
    assert m["candidates"]["quadratic"]["valid_lyapunov_on_box"] is False
    for f in ("lasalle.png", "convergence_time.png", "lyapunov_V.png", "candidates.png"):
        assert (out / f).stat().st_size > 10_000
    d = np.load(out / "lasalle.npz")
    # Independent check of the convergence law for small oscillations at b = 1.5:
    # V(t) ≈ V0 exp(−b t / J) on average ⇒ t(ε) ≈ (J/b) ln(V0/ε).
    small = (d["V0"] < 0.05 * 2 * 9.81) & (d["V0"] > 0.03 * 2 * 9.81)
    t_pred = (1.0 / 1.5) * np.log(d["V0"][small] / (1e-2 * 2 * 9.81))
    assert np.median(np.abs(d["t_conv"][1][small] - t_pred)) < 0.6


def test_counterexamples_empty_batch_and_integer_states():
    """B = 0 gives an empty result (nothing checked), not an error inside argsort/top-k; integer
    states are converted to floats (V̇ of the damped pendulum's energy is −bθ̇² ≤ 0: none)."""
    out = rbx.analysis.find_lyapunov_counterexamples(
        pendulum.system, P, energy, np.zeros((0, 1)), np.zeros((0, 1))
    )
    assert out.n_checked == 0 and out.n_positive_samples == 0
    assert out.q.shape == (0, 1) and out.vdot.shape == (0,)
    q = np.arange(-3, 4).reshape(-1, 1)
    out = rbx.analysis.find_lyapunov_counterexamples(
        pendulum.system, P, energy, q, np.ones_like(q), tol=1e-12, ascent_steps=2
    )
    assert out.n_checked == 7 and out.q.shape == (0, 1)
    with pytest.raises(ValueError, match="shape"):
        rbx.analysis.find_lyapunov_counterexamples(
            pendulum.system, P, energy, np.zeros((0,)), np.zeros((0,))
        )
