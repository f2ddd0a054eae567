"""The identify_robot experiment, run small on the UR5: what it writes and its errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]
UR5 = ROOT / "configs" / "identify_ur5.toml"
# No design iterations (rbx.robots.design_robot_excitation is tested on its own in
# tests/robots/test_robot_identification.py); the base-parameter states are as many as
# the measured samples (2 s at 100 Hz), so one compiled regressor serves both.
SMALL = [
    "design_steps=0",
    "start_spread=0.5",
    "design_samples=20",
    "base_frequency=0.5",
    "basis_samples=200",
]


def _args(config, tmp_path, extra=()):
    args = ["run", str(config), "--out", str(tmp_path)]
    for s in [*SMALL, *extra]:
        args += ["--set", s]
    return args


@pytest.mark.slow
def test_identify_robot_runs_and_reports(tmp_path):
    assert cli.main(_args(UR5, tmp_path)) == 0
    (run_dir,) = [p for p in tmp_path.glob("*/*") if p.is_dir()]
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["rank"] == 52 and m["n_parameters"] == 78  # the UR5's base set (with joint terms)
    assert len(m["base_parameters"]) == 52
    assert m["samples"] == 200  # 2 s at 100 Hz
    exc = m["excitation"]
    assert exc["optimised"]["logdet"] == exc["initial"]["logdet"]  # no design iterations
    assert exc["optimised"]["max_violation"] == 0.0
    for b in m["base_parameters"]:
        assert b["lower"] <= b["estimate"] <= b["upper"]
    inside = np.mean([b["lower"] <= b["truth"] <= b["upper"] for b in m["base_parameters"]])
    assert m["coverage_95"] == inside
    held = m["held_out_torque_rmse"]
    # both fits predict the held-out torque far better than the (wrong) prior
    assert held["least squares"]["vs_noise_free"] < 0.2 * held["prior"]["vs_noise_free"]
    assert held["consistent"]["vs_noise_free"] < 0.2 * held["prior"]["vs_noise_free"]
    assert (
        m["torque_rms_residual"]["consistent"] <= 1.05 * m["torque_rms_residual"]["least_squares"]
    )
    pngs = {p.name for p in run_dir.glob("*.png")}
    assert pngs == {"singular_values.png", "base_parameters.png", "held_out_torque.png"}


def test_identify_robot_rejects_a_posture_of_the_wrong_length(tmp_path, capsys):
    args = _args(UR5, tmp_path, ["posture=[0.0, 1.0]"])
    assert cli.main(args) == 2 and "posture" in capsys.readouterr().err
