"""Runs that survive faults: SIGKILL, Ctrl-C, corrupt chunks, a full disk, name clashes.

Every interrupted run is resumed with ``rbx run --resume`` and compared with an
uninterrupted run of the same config: the arrays are identical (exact
equality) and so are the metrics (wall time aside).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rbx.run import _cli as cli
from rbx.run import _longrun, _rundir
from rbx.sim import _checkpoint

CONFIG = """
experiment = "phase_portrait"
name = "faults"
damping = [0.1, 1.0]
basin_grid = [120, 80]
trajectory_grid = [2, 2]
field_grid = [6, 4]
dt = 0.02
duration = 10.0
chunk_size = 256

[system]
kind = "pendulum"
"""
N_CHUNKS = 75  # 2 × 120 × 80 rollouts in chunks of 256


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("faults")
    (d / "faults.toml").write_text(CONFIG)
    return d


def _rbx(workdir, *args) -> subprocess.Popen:
    """``rbx run …`` in a fresh interpreter (two CPU devices, a shared compile cache)."""
    env = {**os.environ, "RBX_CPU_DEVICES": "2", "PYTHONUNBUFFERED": "1"}
    env.pop("XLA_FLAGS", None)
    code = "from rbx.run import console_main; console_main()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "run", *map(str, args)],
        cwd=workdir,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _done(proc, timeout=300):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"rbx run timed out:\n{err[-3000:]}")
    return proc.returncode, out, err


def _chunk_files(out: Path) -> list[Path]:
    """The chunk files of the basin sweep (pathlib's ``*`` also matches hidden directories)."""
    return sorted(out.glob("phase_portrait/*/sweeps/basins/chunks/chunk-*.npz"))


def _start_and_signal(workdir, out, sig, k):
    """Start a run, send ``sig`` once at least ``k`` chunks are on disk; return the process."""
    proc = _rbx(workdir, "faults.toml", "--out", out, "--compile-cache", workdir / "cache")
    deadline = time.monotonic() + 300
    while len(_chunk_files(out)) < k:
        if proc.poll() is not None or time.monotonic() > deadline:
            _, err = proc.communicate()
            pytest.fail(f"the run ended (or hung) before {k} chunks were written:\n{err[-3000:]}")
        time.sleep(0.002)
    proc.send_signal(sig)
    return proc


def _only_dir(parent: Path) -> Path:
    dirs = [p for p in parent.iterdir() if p.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def _assert_same_run(a: Path, b: Path):
    files = lambda d: sorted(  # noqa: E731
        str(p.relative_to(d)) for p in d.rglob("*") if p.is_file() and "chunks" not in p.parts
    )
    assert files(a) == files(b)
    for name in ("basins.npz", "trajectories.npz"):
        with np.load(a / name) as x, np.load(b / name) as y:
            assert sorted(x.files) == sorted(y.files)
            for key in x.files:
                assert np.array_equal(x[key], y[key]), f"{name}:{key}"
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    ma.pop("wall_time_s"), mb.pop("wall_time_s")
    assert ma == mb
    for leaf in (a / "sweeps" / "basins" / "result").glob("leaf-*.npy"):
        assert leaf.read_bytes() == (b / "sweeps" / "basins" / "result" / leaf.name).read_bytes()


@pytest.fixture(scope="module")
def reference(workdir):
    """The uninterrupted run (fills the compile cache the other runs share)."""
    code, _, err = _done(
        _rbx(workdir, "faults.toml", "--out", workdir / "ref", "--compile-cache", workdir / "cache")
    )
    assert code == 0, err[-3000:]
    assert any((workdir / "cache").iterdir()), "the compile cache stayed empty"
    return _only_dir(workdir / "ref" / "phase_portrait")


@pytest.mark.slow
def test_sigkill_after_k_chunks_then_resume_is_identical(workdir, reference):
    seed = int.from_bytes(os.urandom(4), "little")
    k = int(np.random.default_rng(seed).integers(2, 20))
    print(f"seed {seed}: SIGKILL after {k} chunks")
    out = workdir / f"kill-{seed}"
    proc = _start_and_signal(workdir, out, signal.SIGKILL, k)
    code, _, _ = _done(proc)
    assert code == -signal.SIGKILL
    partial = _only_dir(out / "phase_portrait")
    assert partial.name.startswith(".") and ".partial-" in partial.name
    chunks = _chunk_files(out)
    assert k <= len(chunks) < N_CHUNKS
    chunks[0].write_bytes(chunks[0].read_bytes()[:-7])  # a torn write: truncated chunk
    code, _, err = _done(_rbx(workdir, "--resume", partial, "--compile-cache", workdir / "cache"))
    assert code == 0, err[-3000:]
    assert "failed its checksum" in err
    said = [line for line in err.splitlines() if "chunks on disk" in line]
    assert said and f"{len(chunks) - 1}/{N_CHUNKS} chunks on disk" in said[0], said
    final = _only_dir(out / "phase_portrait")
    assert final.name == partial.name[1:].split(".partial-")[0]
    _assert_same_run(final, reference)


@pytest.mark.slow
def test_ctrl_c_finishes_the_chunk_exits_130_and_resumes(workdir, reference):
    out = workdir / "sigint"
    proc = _start_and_signal(workdir, out, signal.SIGINT, 3)
    code, _, err = _done(proc)
    assert code == 130, err[-3000:]
    assert "finishing the chunks in flight" in err
    assert "interrupted after writing" in err and "rbx run --resume" in err
    assert "Traceback" not in err
    kept = _only_dir(out / "phase_portrait")
    assert kept.name.endswith("-failed") and not (kept / "metrics.json").exists()
    assert "<td>status</td><td>failed</td>" in (kept / "index.html").read_text()
    assert 3 <= len(_chunk_files(out)) < N_CHUNKS
    code, _, err = _done(_rbx(workdir, "--resume", kept, "--compile-cache", workdir / "cache"))
    assert code == 0, err[-3000:]
    _assert_same_run(_only_dir(out / "phase_portrait"), reference)


def _main(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_disk_full_is_a_clear_error_and_the_run_resumes(workdir, tmp_path, capsys, monkeypatch):
    small = tmp_path / "small.toml"
    small.write_text(CONFIG.replace("[120, 80]", "[30, 20]").replace("256", "64"))
    code, _, err = _main(capsys, "run", small, "--out", tmp_path / "ref")
    assert code == 0, err
    real, calls = _checkpoint.write_atomic, []

    def full_after(path, data):
        calls.append(path)
        if len(calls) > 4:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(_checkpoint, "write_atomic", full_after)
    code, out, err = _main(capsys, "run", small, "--out", tmp_path / "full")
    assert code == 1
    assert "rbx: error:" in err and "No space left on device" in err and "Traceback" not in err
    failed = _only_dir(tmp_path / "full" / "phase_portrait")
    assert failed.name.endswith("-failed")  # never renamed to a complete run
    assert not (failed / "metrics.json").exists() and not list(failed.rglob("*.tmp"))
    monkeypatch.setattr(_checkpoint, "write_atomic", real)

    code, _, err = _main(capsys, "run", small, "--set", "dt=0.01", "--resume", failed)
    assert code == 2 and "dt: 0.02 in the run, 0.01 now" in err
    code, _, err = _main(capsys, "run", "--resume", tmp_path / "ref" / "nothing")
    assert code == 2 and "no such run directory" in err
    done = _only_dir(tmp_path / "ref" / "phase_portrait")
    code, _, err = _main(capsys, "run", "--resume", done)
    assert code == 2 and "not an unfinished run directory" in err

    code, _, err = _main(capsys, "run", small, "--resume", failed)
    assert code == 0, err
    assert "3/19 chunks on disk, computing 16" in err
    _assert_same_run(_only_dir(tmp_path / "full" / "phase_portrait"), done)


def test_two_runs_in_the_same_second_with_the_same_name_are_both_kept(tmp_path):
    for _ in range(20):
        a = _rundir.Run(tmp_path, "exp", "same")
        b = _rundir.Run(tmp_path, "exp", "same")
        if a._final_stem == b._final_stem:
            break
        a.fail(), b.fail()
    assert a._final_stem == b._final_stem
    a.save_text("which.txt", "a")
    b.save_text("which.txt", "b")
    fa, fb = a.finish(), b.finish()
    assert fa != fb and fa.parent == fb.parent
    assert {(fa / "which.txt").read_text(), (fb / "which.txt").read_text()} == {"a", "b"}
    assert fb.name == fa.name + "-2"


def test_float32_caveat_is_logged_and_flagged_only_in_float32():
    class Module:
        FLOAT32_CAVEAT = "energy drift 1e-3 J instead of 1e-9 J"

    lines = []
    got = _longrun.float32_caveat(Module, "float32", {"a": 1.0}, lines.append)
    assert got == {"a": 1.0, "float32_warning": Module.FLOAT32_CAVEAT}
    assert lines and "warning: float32" in lines[0] and Module.FLOAT32_CAVEAT in lines[0]
    assert _longrun.float32_caveat(Module, "float64", {"a": 1.0}, lines.append) == {"a": 1.0}
    assert _longrun.float32_caveat(object(), "float32", {"a": 1.0}, lines.append) == {"a": 1.0}
    assert len(lines) == 1


def test_float32_run_of_a_caveated_experiment_warns_in_log_and_metrics(capsys, tmp_path):
    cfg = Path(__file__).resolve().parents[2] / "configs" / "pendulum_simulate.toml"
    fast = ["--set", "duration=0.2", "--set", "dt=0.01", "--set", "save_every=1"]
    try:
        code, _, err = _main(
            capsys, "run", cfg, *fast, "--set", "precision=float32", "--out", tmp_path
        )
    finally:
        import jax

        jax.config.update("jax_enable_x64", True)  # the runner switched x64 off
    assert code == 0, err
    assert "warning: float32: float32 energy-drift metrics" in err
    (metrics,) = tmp_path.rglob("metrics.json")
    assert "float32 rounding" in json.loads(metrics.read_text())["float32_warning"]
