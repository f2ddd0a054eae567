"""phase_portrait: equilibria, energy barriers, basins against scipy, and small end-to-end runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments.phase_portrait import energy_barrier, stable_equilibrium, wrap_angle
from scipy.integrate import solve_ivp

from rbx.run._cli import run_config
from rbx.systems import pendulum, planar_2r

ROOT = Path(__file__).resolve().parents[2]


def test_equilibria_and_barriers_against_closed_forms():
    p = pendulum.Params(mass=2.0, length=0.5, gravity=9.0)
    q = stable_equilibrium(pendulum.system, p)
    assert abs(wrap_angle(q[0])) < 1e-12
    assert energy_barrier(pendulum.system, p, q) == pytest.approx(2 * 2.0 * 9.0 * 0.5)
    a = planar_2r.Params(mx1=0.7, mx2=0.3, m2=1.5, l1=0.8)
    q = stable_equilibrium(planar_2r.system, a)
    np.testing.assert_allclose(wrap_angle(q), [-math.pi / 2, 0.0], atol=1e-10)
    # V = g[(mx1 + m2 l1) sin q1 + mx2 sin(q1 + q2)]: lowest saddle is link 2 up, barrier 2 g mx2.
    V_min = -9.81 * (0.7 + 1.5 * 0.8 + 0.3)
    assert energy_barrier(planar_2r.system, a, q) - V_min == pytest.approx(2 * 9.81 * 0.3)


def _basin_by_scipy(th0, w0, b):
    def rhs(t, x):
        return [x[1], -b * x[1] - 9.81 * math.sin(x[0])]

    sol = solve_ivp(rhs, (0, 12.0), [th0, w0], method="DOP853", rtol=1e-11, atol=1e-11)
    return round(sol.y[0, -1] / (2 * math.pi))


@pytest.mark.slow
def test_pendulum_portrait_basins_match_scipy(tmp_path):
    sets = [
        "basin_grid=[25, 17]",
        "trajectory_grid=[3, 2]",
        "field_grid=[12, 8]",
        "damping=[0.4, 1.0]",
        "duration=12.0",
        "energy_samples=2",
    ]
    out = run_config(ROOT / "configs/pendulum_phase_portrait.toml", sets, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    d = np.load(out / "basins.npz")
    assert d["basin"].shape == (2, 25, 17)
    assert m["rollouts"] == 2 * 25 * 17
    assert m["energy_barrier_J"] == pytest.approx(2 * 9.81)
    rng = np.random.default_rng(1)
    for p_i, b in enumerate((0.4, 1.0)):
        frac = m["basins"][f"b={b:g}"]
        assert sum(frac["fraction_per_k"].values()) + frac["unsettled_fraction"] == pytest.approx(1)
        settled = np.argwhere(d["basin"][p_i] > np.iinfo(np.int32).min)
        for i, j in settled[rng.choice(len(settled), 6, replace=False)]:
            # Skip starts within a hair of a basin boundary (sensitive to any integrator).
            assert d["basin"][p_i, i, j] == _basin_by_scipy(d["q"][i], d["qd"][j], b)
        # The hanging equilibria's neighbourhoods are in their own basin.
        i0 = np.argmin(np.abs(d["q"])), np.argmin(np.abs(d["qd"]))
        assert d["basin"][p_i][i0] == 0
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
