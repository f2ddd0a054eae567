"""phase_portrait: basins against scipy (seed-free), the small-energy claim, and end-to-end runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments import phase_portrait
from scipy.integrate import solve_ivp

from rbx.run import _cli as cli
from rbx.run._cli import run_config

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs/pendulum_phase_portrait.toml"
SMALL = [
    "basin_grid=[13, 9]",
    "trajectory_grid=[2, 2]",
    "field_grid=[6, 4]",
    "damping=[0.4, 1.0]",
    "duration=12.0",
    "energy_samples=1",
]
G = 9.81  # the shipped config: m = l = 1, so J = 1 and m g l = g


def _scipy_basins(th0, w0, b, *, horizon):
    """Basin k of each start (None if E ≥ 2mgl at the horizon), by one vectorised DOP853 solve."""
    n = th0.size

    def rhs(t, x):
        th, w = x[:n], x[n:]
        return np.concatenate([w, -b * w - G * np.sin(th)])

    x0 = np.concatenate([th0, w0])
    sol = solve_ivp(rhs, (0, horizon), x0, method="DOP853", rtol=1e-10, atol=1e-10)
    th, w = sol.y[:n, -1], sol.y[n:, -1]
    energy = 0.5 * w**2 + G * (1 - np.cos(th))
    k = np.rint(th / (2 * math.pi)).astype(int)
    return [int(kk) if e < 2 * G else None for kk, e in zip(k, energy, strict=True)]


@pytest.fixture(scope="module")
def portrait():
    _, _, cfg = cli.resolve(CONFIG, SMALL)
    return cfg, phase_portrait.compute(cfg)


def test_basins_match_scipy_away_from_boundaries(portrait):
    """Every settled start whose scipy basin is the same for θ̇₀ ± 0.05 gets that basin.

    Seed-free: all grid starts are checked; a start within 0.05 rad/s of a basin
    boundary (where any integrator may disagree) is left out, and at least 70 %
    of the starts must be checked.
    """
    cfg, r = portrait
    Q, W = np.meshgrid(r.qs, r.vs, indexing="ij")
    th0, w0 = Q.ravel(), W.ravel()
    checked = 0
    for p_i, b in enumerate(cfg.damping):
        runs = [_scipy_basins(th0, w0 + d, b, horizon=cfg.duration) for d in (0.0, 0.05, -0.05)]
        ours = r.basin[p_i].ravel()
        for i, (k0, k1, k2) in enumerate(zip(*runs, strict=True)):
            if k0 is None or not (k0 == k1 == k2) or ours[i] == phase_portrait.UNSETTLED:
                continue
            assert ours[i] == k0, (th0[i], w0[i], b)
            checked += 1
    assert checked >= 0.7 * r.basin.size


def test_small_energies_converge_to_the_bottom(portrait):
    """Below the barrier 2mgl, starts in the hanging well (|θ| < π) are in basin k = 0."""
    _, r = portrait
    Q, W = np.meshgrid(r.qs, r.vs, indexing="ij")
    E0 = 0.5 * W**2 + G * (1 - np.cos(Q))
    low = (E0 < 2 * G) & (np.abs(Q) < math.pi)
    assert low.sum() > 10
    for p_i in range(len(r.damping)):
        assert np.all(r.basin[p_i][low] == 0)
        # and they really reach it: final energy far below the barrier
        e = r.e_final[p_i].reshape(Q.shape)[low]
        assert np.all(e < 2 * G)


def test_metrics_claims(portrait):
    _, r = portrait
    m = phase_portrait.summarize(r)
    assert m["energy_barrier_J"] == pytest.approx(2 * G, rel=1e-12)
    assert m["stable_equilibrium"] == pytest.approx([0.0], abs=1e-12)
    for frac in m["basins"].values():
        total = sum(frac["fraction_per_k"].values()) + frac["unsettled_fraction"]
        assert total == pytest.approx(1.0, abs=1e-12)
    # more damping leaves fewer revolutions: the k = 0 basin grows with b
    f = [m["basins"][f"b={b:g}"]["fraction_per_k"]["0"] for b in (0.4, 1.0)]
    assert f[1] > f[0]
    # RK4 at dt = 0.02 s conserves the undamped energy to ~1e-4 J over 12 s at these energies
    assert m["undamped_energy_drift_max_J"] < 1e-3


def test_torque_offset_is_rejected(capsys, tmp_path):
    args = ["run", str(CONFIG), "--set", "system.params.torque_offset=0.5", "--out", str(tmp_path)]
    assert cli.main(args) == 2
    assert "system.params.torque_offset" in capsys.readouterr().err


@pytest.mark.slow
def test_pendulum_portrait_run_writes_its_outputs(tmp_path):
    out = run_config(CONFIG, SMALL, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    d = np.load(out / "basins.npz")
    assert d["basin"].shape == (2, 13, 9)
    assert m["rollouts"] == 2 * 13 * 9
    for f in ("phase_portrait.png", "energy.png"):
        assert (out / f).stat().st_size > 10_000


@pytest.mark.slow
def test_2r_portrait_runs_wrapped(tmp_path):
    sets = [
        "basin_grid=[9, 7]",
        "trajectory_grid=[2, 2]",
        "field_grid=[8, 6]",
        "damping=[1.0]",
        "duration=3.0",
        "energy_samples=1",
        "wrap=true",
    ]
    out = run_config(ROOT / "configs/planar_2r_phase_portrait.toml", sets, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    np.testing.assert_allclose(m["stable_equilibrium"], [-math.pi / 2, 0.0], atol=1e-9)
    assert m["energy_barrier_J"] == pytest.approx(2 * 9.81 * 0.5)
    assert m["undamped_energy_drift_max_J"] < 1e-3
    d = np.load(out / "basins.npz")
    assert d["q"].min() == pytest.approx(-1.5 * math.pi) and d["q"].max() == pytest.approx(
        0.5 * math.pi
    )
