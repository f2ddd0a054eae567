"""Smoke tests: the control experiments run from their configs through the CLI."""

import json
from pathlib import Path

import numpy as np
import pytest

from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]

CASES = {
    "motor_curves.toml": [
        "ak80_6_gear_ratios=[6.0]",
        "duration=3.0",
        "dt=0.01",
    ],
    "pendulum_swing_up.toml": [
        "n_torque=2",
        "n_damping=2",
        "torque_limits=[1.0, 2.0]",
        "dampings=[0.0, 0.05]",
        "duration=6.0",
        "dt=0.01",
    ],
    "planar_2r_tracking.toml": ["duration=0.5", "dt=0.005"],
}


@pytest.mark.parametrize(
    "config",
    [
        pytest.param(c, marks=pytest.mark.slow) if c == "planar_2r_tracking.toml" else c
        for c in sorted(CASES)
    ],
)
def test_config_runs(config, tmp_path):
    args = ["run", str(ROOT / "configs" / config), "--out", str(tmp_path)]
    for s in CASES[config]:
        args += ["--set", s]
    assert cli.main(args) == 0
    (run_dir,) = [p for p in tmp_path.glob("*/*") if p.is_dir()]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    pngs = sorted(p.name for p in run_dir.glob("*.png"))
    assert len(pngs) >= 2
    if config == "pendulum_swing_up.toml":
        assert metrics["nominal_success"] is True
        assert 0 < metrics["nominal_swing_up_time_s"] < 6.0
        data = np.load(run_dir / "swing_up.npz")
        assert data["t_up"].shape == (2, 2)
    elif config == "motor_curves.toml":
        ak = metrics["actuators"]["AK80-6, N = 6"]
        assert ak["output_peak_torque"] == pytest.approx(12.0)
        assert ak["demand_feasible_fraction"] == 1.0
    else:
        ct = metrics["computed torque / no limits"]
        assert ct["peak_torque"][0] > 0


def test_wrong_system_kind_is_a_config_error(tmp_path, capsys):
    args = ["run", str(ROOT / "configs" / "pendulum_swing_up.toml"), "--out", str(tmp_path)]
    args += ["--set", "system.kind=planar_2r", "--set", "system.params={}"]
    assert cli.main(args) == 2
    assert "system.kind" in capsys.readouterr().err
