"""Two JAX processes on localhost (jax.distributed, CPU collectives) equal one process.

Each process is a fresh interpreter with one CPU device; the one-process
reference has two CPU devices, so both shard every chunk over a mesh of two
devices. The comparison is exact.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    out, store_dir, port = sys.argv[1], sys.argv[2], sys.argv[5]
    n, pid = int(sys.argv[3]), int(sys.argv[4])
    if n > 1:
        from rbx.sim import _distributed
        _distributed.initialize(f"127.0.0.1:{port}", num_processes=n, process_id=pid)
    import jax.numpy as jnp
    import numpy as np
    import rbx
    from rbx.systems import pendulum

    s = rbx.sim.grid_states([-3.0, 3.0], [-4.0, 4.0], (9, 5))
    kw = dict(dt=0.02, steps=30, chunk_size=16, params_batch={"damping": np.array([0.1, 0.7])})
    peak = lambda p, c, x, t: jnp.maximum(c, jnp.abs(x.qd[0]))
    plain = rbx.sweep(pendulum.system, pendulum.Params(), s.q, s.qd, **kw)
    store = rbx.sim.SweepStore(store_dir, keep_chunks=True)
    written = []
    write = store.write_chunk
    store.write_chunk = lambda k, leaves: (written.append(k), write(k, leaves))[1]
    stored = rbx.sweep(pendulum.system, pendulum.Params(), s.q, s.qd, reduce=peak,
                       init=jnp.zeros(()), checkpoint=store, **kw)
    np.savez(out, q=plain.q, qd=plain.qd, sq=stored.q, sqd=stored.qd, peak=stored.carry)
    print(json.dumps({"devices": len(jax.devices()), "local": len(jax.local_devices()),
                      "written": written}))
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _start(tmp_path, name, n, pid, port, devices):
    script = tmp_path / "sweep_mp.py"
    script.write_text(SCRIPT)
    args = [str(tmp_path / f"{name}.npz"), str(tmp_path / f"store-{name.split('-')[0]}")]
    return subprocess.Popen(
        [sys.executable, str(script), *args, str(n), str(pid), str(port)],
        env=_env(devices),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc, timeout=240):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"process timed out\n{err[-3000:]}")
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_two_processes_equal_one_and_each_writes_its_share(tmp_path):
    port = _free_port()
    procs = [_start(tmp_path, f"multi-{i}", 2, i, port, 1) for i in range(2)]
    single = _start(tmp_path, "single-0", 1, 0, 0, 2)
    infos = [_finish(p) for p in procs]
    ref_info = _finish(single)
    assert ref_info["devices"] == 2 and ref_info["local"] == 2
    n_chunks = -(-90 // 16)
    for i, info in enumerate(infos):
        assert info["devices"] == 2 and info["local"] == 1
        assert info["written"] == [k for k in range(n_chunks) if k % 2 == i]
    assert ref_info["written"] == list(range(n_chunks))
    ref = np.load(tmp_path / "single-0.npz")
    for i in range(2):
        got = np.load(tmp_path / f"multi-{i}.npz")
        for key in ("q", "qd", "sq", "sqd", "peak"):
            assert np.array_equal(got[key], ref[key]), key
    assert np.array_equal(ref["q"], ref["sq"])
    names = lambda d: sorted(p.name for p in d.rglob("*") if p.is_file())  # noqa: E731
    assert names(tmp_path / "store-multi") == names(tmp_path / "store-single")
    for f in (tmp_path / "store-single" / "result").glob("leaf-*.npy"):
        assert f.read_bytes() == (tmp_path / "store-multi" / "result" / f.name).read_bytes()


CONFIG = """
experiment = "phase_portrait"
name = "mp"
damping = [0.1, 1.0]
basin_grid = [30, 20]
trajectory_grid = [2, 2]
field_grid = [6, 4]
dt = 0.02
duration = 4.0
chunk_size = 128

[system]
kind = "pendulum"
"""


def _rbx(cwd, devices, *args):
    env = {**os.environ, "RBX_CPU_DEVICES": str(devices), "JAX_PLATFORMS": "cpu"}
    env.pop("XLA_FLAGS", None)
    code = "from rbx.run import console_main; console_main()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "run", *map(str, args)],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait(proc, timeout=300):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"rbx run timed out\n{err[-3000:]}")
    assert proc.returncode == 0, err[-3000:]
    return out, err


def test_cli_two_processes_write_the_run_directory_of_one(tmp_path):
    (tmp_path / "mp.toml").write_text(CONFIG)
    port = _free_port()
    flags = ["--no-compile-cache", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    multi = [
        _rbx(tmp_path, 1, "mp.toml", "--out", "multi", *flags, "--process-id", i) for i in range(2)
    ]
    single = _rbx(tmp_path, 2, "mp.toml", "--out", "single", "--no-compile-cache")
    (out0, err0), (out1, err1) = (_wait(p) for p in multi)
    _wait(single)
    # Only process 0 prints the summary (gloo itself prints a "[Gloo] … connected" line).
    assert json.loads(out0[out0.index("{") :])["rollouts"] == 1200 and "{" not in out1
    runs = [sorted((tmp_path / d / "phase_portrait").iterdir()) for d in ("multi", "single")]
    assert [len(r) for r in runs] == [1, 1]  # the other process wrote no run directory
    a, b = runs[0][0], runs[1][0]
    files = lambda d: sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())  # noqa: E731
    assert files(a) == files(b)
    for name in ("basins.npz", "trajectories.npz"):
        with np.load(a / name) as x, np.load(b / name) as y:
            for key in x.files:
                assert np.array_equal(x[key], y[key]), f"{name}:{key}"
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    ma.pop("wall_time_s"), mb.pop("wall_time_s")
    assert ma == mb
    prov = json.loads((a / "provenance.json").read_text())
    assert len(prov["devices"]) == 2
