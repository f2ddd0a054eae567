"""The control experiments: what they claim, checked independently, and their CLI runs."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments import motor_curves, swing_up
from rbx_experiments._control_common import dwell_success

import rbx
from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]
SWING = ROOT / "configs" / "pendulum_swing_up.toml"
MOTORS = ROOT / "configs" / "motor_curves.toml"
SWING_SMALL = [
    "n_torque=2",
    "n_damping=2",
    "torque_limits=[1.0, 2.0]",
    "dampings=[0.0, 0.05]",
    "duration=6.0",
    "dt=0.01",
]


def _in_box(q, qd, cfg):
    err = np.mod(q - math.pi + math.pi, 2 * math.pi) - math.pi
    return (np.abs(err) < cfg.tol_angle) & (np.abs(qd) < cfg.tol_velocity)


def _dwells(t, q, qd, cfg, dwell):
    """Independent dwell check: in the box at every sample with t ≥ t_end − dwell."""
    final = t >= t[-1] - dwell - 1e-9
    return bool(np.all(_in_box(q, qd, cfg)[final]))


@pytest.fixture(scope="module")
def swing():
    _, _, cfg = cli.resolve(SWING, SWING_SMALL)
    return cfg, swing_up.compute(cfg)


def test_swing_up_success_map_is_the_dwell_criterion(swing):
    cfg, r = swing
    assert r.success.shape == (2, 2)
    for i in range(2):
        for j in range(2):
            expected = _dwells(r.t, r.q[i, j], r.qd[i, j], cfg, cfg.dwell)
            assert bool(r.success[i, j]) == expected
    assert r.success.any()  # u_max = 2 N·m swings the 0.546 kg pendulum up well within 6 s
    nom = r.nominal
    assert bool(nom["success"]) == _dwells(nom["t"], nom["q"], nom["qd"], cfg, cfg.dwell)
    m = swing_up.summarize(r)
    assert m["dwell_s"] == 1.0 and m["nominal_success"] is True
    assert 0 < m["nominal_swing_up_time_s"] < cfg.duration - cfg.dwell


def test_dwell_criterion_needs_the_whole_final_window(swing):
    """The last sample in the box is not enough: the box must hold for the final dwell."""
    cfg, r = swing
    nom = r.nominal
    t, inside = nom["t"], _in_box(nom["q"], nom["qd"], cfg)
    assert inside[-1]
    t_up = float(nom["t_up"])
    for dwell in (0.0, 0.5, cfg.duration - t_up - 0.05, cfg.duration - t_up + 0.05, 5.5):
        assert bool(dwell_success(t, inside, dwell)) == _dwells(t, nom["q"], nom["qd"], cfg, dwell)
    assert not dwell_success(t, inside, cfg.duration - t_up + 0.05)


def test_swing_up_cli_reports_failure_when_the_upright_is_held_too_briefly(tmp_path, swing):
    cfg, r = swing
    long = cfg.duration - float(r.nominal["t_up"]) + 0.5  # longer than it stays up
    args = ["run", str(SWING), "--out", str(tmp_path), "--set", f"dwell={long}"]
    for s in SWING_SMALL:
        args += ["--set", s]
    assert cli.main(args) == 0
    (run_dir,) = [p for p in tmp_path.glob("*/*") if p.is_dir()]
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["nominal_success"] is False and m["nominal_swing_up_time_s"] is None
    assert m["dwell_s"] == pytest.approx(long)
    assert len(list(run_dir.glob("*.png"))) == 3


def test_dwell_must_be_shorter_than_the_horizon(capsys, tmp_path):
    args = ["run", str(SWING), "--set", "dwell=20", "--out", str(tmp_path)]
    assert cli.main(args) == 2 and "dwell" in capsys.readouterr().err


@pytest.fixture(scope="module")
def motors():
    _, _, cfg = cli.resolve(MOTORS, ["ak80_6_gear_ratios=[6.0, 32.0]", "duration=3.0", "dt=0.01"])
    return cfg, motor_curves.compute(cfg)


def test_each_actuator_demand_includes_its_own_reflected_inertia(motors):
    """Fit J_eff in τ = J_eff θ̈ + b θ̇ + m g l sin θ to each actuator's own demand.

    θ̈ by central differences of the saved θ̇ (O(dt²)); the fit must give J + I_m N²,
    the actuator's reflected inertia included (1.6 % more than J at N = 6, 46 % at N = 32).
    """
    cfg, r = motors
    p = r.base
    dt = cfg.dt
    for i, m in enumerate(r.motors):
        q, qd, tau = r.demand_q[i], r.demand_qd[i], r.demand_tau[i]
        acc = (qd[2:] - qd[:-2]) / (2 * dt)
        y = tau[1:-1] - p.damping * qd[1:-1] - p.mass * p.gravity * p.length * np.sin(q[1:-1])
        J_fit = np.sum(y * acc) / np.sum(acc * acc)
        J_own = r.J + float(rbx.actuation.reflected_inertia(m))
        assert J_fit == pytest.approx(J_own, rel=2e-3), r.names[i]
    n32 = r.names.index("AK80-6, N = 32")
    assert float(rbx.actuation.reflected_inertia(r.motors[n32])) / r.J > 0.4


def test_feasibility_is_judged_on_each_actuators_own_demand(motors):
    _, r = motors
    m = motor_curves.summarize(r)
    for i, (name, motor) in enumerate(zip(r.names, r.motors, strict=True)):
        lo, hi = (np.asarray(x) for x in rbx.actuation.torque_limits(motor, r.demand_qd[i]))
        inside = (r.demand_tau[i] >= lo - 1e-9) & (r.demand_tau[i] <= hi + 1e-9)
        per = m["actuators"][name]
        assert per["demand_feasible_fraction"] == pytest.approx(inside.mean(), abs=1e-12)
        assert per["demand_peak_torque"] == pytest.approx(np.abs(r.demand_tau[i]).max())
        peak = per["output_peak_torque"]
        if peak is not None and per["demand_peak_torque"] > peak + 1e-9:
            assert per["demand_feasible_fraction"] < 1.0  # above its peak torque somewhere
    assert m["actuators"]["ideal actuator (demand)"]["demand_feasible_fraction"] == 1.0
    # the AK80-6 at N = 6 (12 N·m peak) covers the whole demand of a 2.4 N·m swing-up
    ak6 = m["actuators"]["AK80-6, N = 6"]
    assert ak6["output_peak_torque"] == pytest.approx(12.0)
    assert ak6["demand_feasible_fraction"] == 1.0


@pytest.mark.slow
def test_motor_curves_and_tracking_runs_write_their_outputs(tmp_path):
    for config, sets in (
        ("motor_curves.toml", ["ak80_6_gear_ratios=[6.0]", "duration=3.0", "dt=0.01"]),
        ("planar_2r_tracking.toml", ["duration=0.5", "dt=0.005"]),
    ):
        args = ["run", str(ROOT / "configs" / config), "--out", str(tmp_path / config)]
        for s in sets:
            args += ["--set", s]
        assert cli.main(args) == 0
        (run_dir,) = [p for p in (tmp_path / config).glob("*/*") if p.is_dir()]
        assert len(list(run_dir.glob("*.png"))) == 2
        metrics = json.loads((run_dir / "metrics.json").read_text())
        if config == "planar_2r_tracking.toml":
            ct = metrics["computed torque / no limits"]
            # computed torque with the exact model: ë + 20 ė + 100 e = 0, e(0) = 0.2, ė(0) = 0,
            # so e(t) = 0.2 (1 + 10 t) e^{−10 t}, decreasing; its max after the transient
            # cut-off t_s is e(t_s)
            t = np.load(run_dir / "tracking.npz")["t"]
            t_s = t[t >= min(1.0, t[-1] / 2)][0]
            e_s = 0.2 * (1 + 10 * t_s) * np.exp(-10 * t_s)
            assert ct["max_error_after_1s_rad"] == pytest.approx(e_s, rel=1e-4)
            lim = metrics["computed torque / torque-speed limits"]
            assert 0 <= lim["fraction_at_limit"] <= 1


def test_wrong_system_kind_is_a_config_error(tmp_path, capsys):
    args = ["run", str(SWING), "--out", str(tmp_path)]
    args += ["--set", "system.kind=planar_2r", "--set", "system.params={}"]
    assert cli.main(args) == 2
    assert "system.kind" in capsys.readouterr().err
