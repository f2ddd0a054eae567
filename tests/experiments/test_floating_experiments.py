"""free_body and floating_fall: the shipped configs run small, their claims checked.

References: conservation of energy and momentum for a free body (closed form: constant),
the intermediate-axis flip of Euler's equations, and the momentum balance Ṗ = m g,
L̇_G = 0 of a robot with no contact.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rbx.run._cli import main, run_config

ROOT = Path(__file__).resolve().parents[2]


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


def test_free_body_conserves_and_flips(tmp_path):
    out = run_config(ROOT / "configs/free_body_tumble.toml", ["save_every=20"], tmp_path)
    m = _metrics(out)
    assert m["energy_drift_relative"] < 1e-12
    assert m["linear_momentum_drift"] < 1e-12 and m["angular_momentum_drift"] < 1e-12
    assert m["quaternion_norm_error"] < 1e-14
    assert m["intermediate_axis_flips"] >= 1
    d = np.load(out / "trajectory.npz")
    assert d["v"][0, 4] > 1.9 and d["v"][:, 4].min() < -1.9  # ω₂: +2 → −2 rad/s
    for f in ("spin.png", "conservation.png"):
        assert (out / f).stat().st_size > 10_000


def test_free_body_refuses_a_non_physical_inertia(capsys, tmp_path):
    config = str(ROOT / "configs/free_body_tumble.toml")
    code = main(["run", config, "--set", "inertia=[0.1, 0.1, 0.3]", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "inertia = [0.1, 0.1, 0.3]" in err and "triangle" in err


def test_floating_fall_momentum_balance(tmp_path):
    out = run_config(ROOT / "configs/solo12_fall.toml", ["duration=0.3"], tmp_path)
    m = _metrics(out)
    assert m["linear_momentum_residual_max"] < 1e-10 * m["momentum_scale"]
    assert m["angular_momentum_residual_max"] < 1e-10 * m["momentum_scale"]
    d = np.load(out / "trajectory.npz")
    assert np.abs(d["q"][:, 7:] - d["q"][0, 7:]).max() > 1e-3  # the limbs really move
    for f in ("momentum_balance.png", "joints.png"):
        assert (out / f).stat().st_size > 10_000
