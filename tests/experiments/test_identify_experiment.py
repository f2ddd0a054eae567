"""The identify experiment end to end (small synthetic run) and its error handling."""

import json
from pathlib import Path

import pytest

from rbx.run._cli import main

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_synthetic_pendulum_run(tmp_path):
    cfg = REPO / "configs" / "identify_synthetic_pendulum.toml"
    rc = main(
        [
            "run",
            str(cfg),
            "--out",
            str(tmp_path),
            "--set",
            "duration=3.0",
            "--set",
            "filter_sweep=[9, 15]",
            "--set",
            "ee_steps=50",
            "--set",
            "oe_steps=10",
        ]
    )
    assert rc in (0, None)
    (run,) = (tmp_path / "identify").iterdir()
    m = json.loads((run / "metrics.json").read_text())
    assert m["mode"] == "synthetic"
    assert set(m["truth"]) == {"J", "ml", "b", "Fc", "tau0"}
    assert max(m["relative_error"][k] for k in ("J", "ml", "b")) < 0.05
    for f in ("estimates.png", "torque_decomposition.png", "filter_window_sweep.png"):
        assert (run / f).is_file()


def test_bad_recording_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    rows = [f"{0.01 * k},0,0,0" for k in range(60)]
    rows[30] = "0.1,0,0,0"  # time goes backwards
    bad.write_text("time,position,velocity,torque\n" + "\n".join(rows) + "\n")
    cfg = tmp_path / "c.toml"
    text = (REPO / "configs" / "identify_dfki_pendulum.toml").read_text()
    text = text.replace('"data/dfki_pendulum/dircol_swingup_measured.csv"', f'"{bad}"', 1)
    cfg.write_text(text)
    assert main(["run", str(cfg), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "train_files[0]" in err and "not strictly increasing at sample 30" in err


def test_missing_file_exits_2(tmp_path, capsys):
    rc = main(
        [
            "run",
            str(REPO / "configs" / "identify_dfki_pendulum.toml"),
            "--out",
            str(tmp_path),
            "--set",
            'test_files=["data/dfki_pendulum/nope.csv"]',
        ]
    )
    assert rc == 2
    assert "not found" in capsys.readouterr().err
