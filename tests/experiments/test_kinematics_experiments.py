"""Smoke tests: the kinematics experiments run from their configs through the CLI."""

import json
from pathlib import Path

import pytest

from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]

CASES = {
    "rrp_leg_workspace.toml": (
        ["samples=500", "monte_carlo=2000"],
        ["workspace.png", "workspace.npz"],
    ),
    "rrp_leg_ik_sweep.toml": (["targets=200", "unreachable=20"], ["ik_sweep.png", "ik_sweep.npz"]),
    "slider_crank.toml": (["points=101"], ["slider_crank.png", "slider_crank.npz"]),
}


@pytest.mark.parametrize("config", sorted(CASES))
def test_config_runs(config, tmp_path):
    overrides, files = CASES[config]
    args = ["run", str(ROOT / "configs" / config), "--out", str(tmp_path)]
    for s in overrides:
        args += ["--set", s]
    assert cli.main(args) == 0
    (run_dir,) = [p for p in tmp_path.glob("*/*") if p.is_dir()]
    for name in [*files, "metrics.json", "config.toml", "provenance.json"]:
        assert (run_dir / name).is_file(), name
    metrics = json.loads((run_dir / "metrics.json").read_text())
    if config == "rrp_leg_ik_sweep.toml":
        assert metrics["success_rate_reachable"] >= 0.99
        assert metrics["unreachable_flagged_rate"] == 1.0
    if config == "slider_crank.toml":
        assert metrics["closed_chain_position_error_m"] < 1e-10
    if config == "rrp_leg_workspace.toml":
        assert metrics["radius_max_m"] <= 1.0 + 1e-12


def test_bad_limits_exit_2(tmp_path, capsys):
    args = ["run", str(ROOT / "configs/rrp_leg_workspace.toml"), "--out", str(tmp_path)]
    assert cli.main([*args, "--set", "limits.q3=[1.0, 0.5]"]) == 2
    assert "limits.q3" in capsys.readouterr().err
