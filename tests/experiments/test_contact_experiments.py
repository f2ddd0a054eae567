"""contact_stand and contact_throw: the shipped configs run small, their claims checked.

References: static equilibrium (at rest the feet carry the weight, Σ λ_z = m g), the
energy balance (T + V + U_contact minus the PD torques' work never grows: the contact
only dissipates), and central differences of the rollout for the throw's Jacobian.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rbx.run._cli import main, run_config

ROOT = Path(__file__).resolve().parents[2]


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


def test_solo12_lands_and_stands_on_its_four_feet(tmp_path):
    # the shipped config at a 0.5 ms step (the friction's slip speed raised to 5 cm/s so
    # that its time constant ε m/(μ λ_n) stays above the step)
    overrides = ["dt=5e-4", "slip_speed=0.05", "save_every=10"]
    out = run_config(ROOT / "configs/solo12_stand.toml", overrides, tmp_path)
    m = _metrics(out)
    assert m["feet_in_contact_at_end"] == 4
    assert m["force_balance_error_relative"] < 1e-3, m  # measured 1.3e-4 (3.6e-5 as shipped)
    assert m["final_speed_max"] < 0.05 and 0.1 < m["final_base_height_m"] < 0.3
    assert m["peak_vertical_force_N"] > 2 * m["weight_N"]  # it did land
    d = np.load(out / "trajectory.npz")
    passive = d["energy"] - d["pd_work"]
    # contact and PD damping only take energy out (to the quadrature of the saved samples)
    assert np.all(np.diff(passive) <= 1e-3 * passive[0]), np.diff(passive).max()
    assert (out / "stand.png").stat().st_size > 10_000
    # the playback's force arrows: standing still, their vertical lengths add up to the
    # robot's weight at 0.3 m per weight, and each starts at its foot sphere's lowest point
    import rbx.viz

    motion = rbx.viz.load_motion(out / "motion.npz")
    arrows = motion.arrows[0, -1]  # (feet, 2, 3) at the last instant
    np.testing.assert_allclose(np.sum(arrows[:, 1, 2] - arrows[:, 0, 2]), 0.3, rtol=2e-3)
    np.testing.assert_allclose(arrows[:, 0, 2], 0.0, atol=2e-3)  # on the ground (z = 0)


def test_stand_refuses_an_unknown_foot(capsys, tmp_path):
    config = str(ROOT / "configs/solo12_stand.toml")
    code = main(["run", config, "--set", 'feet=["FL_FOOT", "paw"]', "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "feet = ['FL_FOOT', 'paw']" in err and "'paw'" in err


def test_throw_through_a_bounce_hits_the_target(tmp_path):
    out = run_config(ROOT / "configs/contact_throw.toml", ["dt=5e-4", "iterations=6"], tmp_path)
    m = _metrics(out)
    assert m["cost_before_m2"] > 0.1 and m["cost_after_m2"] < 1e-20, m
    assert m["bounces"] == 1
    assert m["jacobian_vs_central_differences_relative"] < 1e-5, m
    assert (out / "throw.png").stat().st_size > 10_000
