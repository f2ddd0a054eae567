"""The kinematics experiments: compute() checked against what each claims, and CLI smoke runs."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments import ik_sweep, slider_crank, workspace

from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]


def test_ik_sweep_solves_every_reachable_target_and_flags_the_rest():
    cfg = ik_sweep.Config(targets=256, unreachable=16, batch_size=16)
    r = ik_sweep.compute(cfg)
    m = ik_sweep.summarize(r)
    # reachable targets (fk of q within the limits): all converge, to the tolerance
    assert m["success_rate_reachable"] == 1.0
    assert m["max_error_converged_m"] <= cfg.tol
    assert np.all((r.q >= cfg.limits.lower - 1e-15) & (r.q <= cfg.limits.upper + 1e-15))
    # beyond the outer sphere: proven UNREACHABLE, at the radial projection (closest point)
    assert m["unreachable_flagged_rate"] == 1.0
    assert m["closest_point_gap_max_m"] < 1e-7
    assert m["status_unreachable_reachable"] == 0


def test_workspace_volume_matches_the_closed_form():
    cfg = workspace.Config(samples=2000, monte_carlo=40000)
    m = workspace.summarize(workspace.compute(cfg))
    # closed form ∫∫∫ r² cos q2 = (1 − 0.2³)/3 · π · 2 for the default limits
    exact = (1 - 0.2**3) / 3 * math.pi * 2
    assert m["volume_closed_form_m3"] == pytest.approx(exact, rel=1e-14)
    assert m["volume_gap_in_stderr"] < 4  # seed 0; the Monte Carlo error is ~ N(0, 1)
    assert 0.2 <= m["radius_min_m"] and m["radius_max_m"] <= 1.0
    assert m["max_fk_norm_minus_q3"] < 1e-15


def test_slider_crank_peaks_and_closed_chain_agreement():
    cfg = slider_crank.Config(l1=1.0, l2=0.5, points=2001)
    m = slider_crank.summarize(slider_crank.compute(cfg))
    assert m["q3_min_m"] == pytest.approx(0.5, abs=1e-15)  # |l1 − l2| at q1 = 0
    assert m["q3_max_m"] == pytest.approx(1.5, abs=1e-15)  # l1 + l2 at q1 = ±π
    # q̇3/q̇1 = l1 l2 sin q1 / q3 peaks at cos q1 = l2/l1 (q1 = 60°) with value min(l1, l2)
    assert m["max_velocity_ratio_m_per_rad"] == pytest.approx(0.5, abs=1e-6)
    assert m["max_torque_Nm"] == pytest.approx(100.0 * 0.5, abs=1e-4)
    assert m["q1_at_max_torque_deg"] == pytest.approx(60.0, abs=0.2)
    assert m["closed_chain_position_error_m"] < 1e-10
    assert m["closed_chain_ratio_error"] < 1e-12


CASES = {
    "rrp_leg_workspace.toml": (
        ["samples=500", "monte_carlo=2000"],
        ["workspace.png", "workspace.npz"],
    ),
    "rrp_leg_ik_sweep.toml": (["targets=64", "unreachable=8"], ["ik_sweep.png", "ik_sweep.npz"]),
    "slider_crank.toml": (["points=101"], ["slider_crank.png", "slider_crank.npz"]),
}


def _run(tmp_path, config, overrides):
    args = ["run", str(ROOT / "configs" / config), "--out", str(tmp_path)]
    for s in overrides:
        args += ["--set", s]
    code = cli.main(args)
    (run_dir,) = [p for p in tmp_path.glob("*/*") if p.is_dir()]
    return code, run_dir


@pytest.mark.parametrize("config", sorted(CASES))
def test_config_runs(config, tmp_path):
    overrides, files = CASES[config]
    code, run_dir = _run(tmp_path, config, overrides)
    assert code == 0
    for name in [*files, "metrics.json", "config.toml", "provenance.json"]:
        assert (run_dir / name).is_file(), name
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert "non_finite" not in metrics


def test_slider_crank_with_equal_links_writes_its_non_finite_metrics(tmp_path):
    """l1 = l2 is valid: q3 = 0 at q1 = 0 (a grid point for 17 samples), where ∂φ/∂q3 = 2 q3
    vanishes and the autodiff velocity ratio is +inf. The run is written; the inf is null in
    metrics.json and named under non_finite."""
    code, run_dir = _run(tmp_path, "slider_crank.toml", ["l1=0.5", "l2=0.5", "points=17"])
    assert code == 0
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["closed_chain_ratio_error"] is None
    assert metrics["non_finite"] == {"closed_chain_ratio_error": "inf"}
    assert metrics["q3_min_m"] == 0.0
    assert (run_dir / "slider_crank.png").is_file()


def test_bad_limits_exit_2(tmp_path, capsys):
    args = ["run", str(ROOT / "configs/rrp_leg_workspace.toml"), "--out", str(tmp_path)]
    assert cli.main([*args, "--set", "limits.q3=[1.0, 0.5]"]) == 2
    assert "limits.q3" in capsys.readouterr().err
