"""Sweeps: grids, chunking with padding, parameter crossing, reductions, sharding over 4 devices."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum, planar_2r

P0 = pendulum.Params(damping=0.3, length=0.8)
DT, STEPS = 0.02, 40


@pytest.fixture(scope="module")
def states():
    return rbx.sim.grid_states([-3.0, 3.0], [-4.0, 4.0], (9, 5))


@pytest.fixture(scope="module")
def reference(states):
    """Each rollout on its own (vmap of simulate_final), the sweep's independent reference."""
    f = jax.vmap(
        lambda q, qd: rbx.sim.simulate_final(pendulum.system, P0, q, qd, dt=DT, steps=STEPS)
    )
    return f(states.q, states.qd)


def test_grid_states_layout():
    s = rbx.sim.grid_states([[0.0, 1.0], [-1.0, 1.0]], [[2.0, 2.0], [0.0, 4.0]], (2, 3, 1, 5))
    assert s.q.shape == s.qd.shape == (30, 2)
    grid = np.concatenate([s.q, s.qd], axis=1).reshape(2, 3, 1, 5, 4)
    np.testing.assert_allclose(grid[:, 0, 0, 0, 0], [0.0, 1.0])
    np.testing.assert_allclose(grid[0, :, 0, 0, 1], [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(grid[0, 0, 0, :, 3], [0.0, 1.0, 2.0, 3.0, 4.0])
    assert np.all(grid[..., 2] == 2.0)
    with pytest.raises(ValueError, match="num"):
        rbx.sim.grid_states([0.0, 1.0], [0.0, 1.0], (3, 3, 3))


def test_random_states_in_bounds_and_dtype():
    s = rbx.sim.random_states(jax.random.key(0), [-1.0, 2.0], [0.0, 0.5], 1000, dtype=jnp.float32)
    assert s.q.dtype == jnp.float32 and s.q.shape == (1000, 1)
    assert float(s.q.min()) >= -1 and float(s.q.max()) <= 2
    assert float(s.qd.min()) >= 0 and float(s.qd.max()) <= 0.5


@pytest.mark.parametrize("chunk_size", [7, 45, 1000])
def test_sweep_equals_each_rollout_for_any_chunking(states, reference, chunk_size):
    r = rbx.sweep(
        pendulum.system, P0, states.q, states.qd, dt=DT, steps=STEPS, chunk_size=chunk_size
    )
    assert r.q.shape == (45, 1) and r.carry is None and r.trajectory is None
    np.testing.assert_allclose(r.q, reference.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.qd, reference.qd, rtol=0, atol=1e-12)
    assert r.t == pytest.approx(DT * STEPS)


def test_traced_params_give_the_same_result(states, reference):
    r = rbx.sweep(
        pendulum.system,
        P0,
        states.q,
        states.qd,
        dt=DT,
        steps=STEPS,
        chunk_size=16,
        constant_params=False,
    )
    np.testing.assert_allclose(r.q, reference.q, rtol=0, atol=1e-12)


def test_params_batch_crosses_every_value_with_every_state(states):
    b = np.array([0.0, 0.5, 2.0])
    r = rbx.sweep(
        pendulum.system,
        P0,
        states.q,
        states.qd,
        dt=DT,
        steps=STEPS,
        params_batch={"damping": b},
        chunk_size=32,
    )
    assert r.q.shape == (3, 45, 1)
    full = pendulum.Params(
        mass=np.ones(3),
        length=np.full(3, 0.8),
        damping=b,
        coulomb_friction=np.zeros(3),
        gravity=np.full(3, 9.81),
        inertia=None,
        coulomb_velocity_scale=np.zeros(3),
        **({"torque_offset": np.zeros(3)} if hasattr(P0, "torque_offset") else {}),
    )
    r_full = rbx.sweep(
        pendulum.system,
        P0,
        states.q,
        states.qd,
        dt=DT,
        steps=STEPS,
        params_batch=full,
        chunk_size=64,
    )
    for i, bi in enumerate(b):
        one = rbx.sweep(
            pendulum.system, P0.replace(damping=float(bi)), states.q, states.qd, dt=DT, steps=STEPS
        )
        np.testing.assert_allclose(r.q[i], one.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r_full.qd[i], one.qd, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="leading axis"):
        rbx.sweep(
            pendulum.system,
            P0,
            states.q,
            states.qd,
            dt=DT,
            steps=STEPS,
            params_batch={"damping": np.array(0.1)},
        )


def _max_energy(params, c, s, t):
    return jnp.maximum(c, rbx.total_energy(pendulum.system, params, s.q, s.qd))


def test_reduce_and_saved_trajectories(states):
    init = jnp.array(-jnp.inf)
    r = rbx.sweep(
        pendulum.system,
        P0,
        states.q,
        states.qd,
        dt=DT,
        steps=STEPS,
        chunk_size=10,
        reduce=_max_energy,
        init=init,
        save_every=10,
    )
    for i in (0, 17, 44):
        tr = rbx.simulate(pendulum.system, P0, states.q[i], states.qd[i], dt=DT, steps=STEPS)
        E = jax.vmap(lambda q, qd: rbx.total_energy(pendulum.system, P0, q, qd))(tr.q, tr.qd)
        np.testing.assert_allclose(r.carry[i], np.max(E), rtol=1e-13)
        np.testing.assert_allclose(r.trajectory.q[i], tr.q[::10], rtol=0, atol=1e-12)
    assert r.trajectory.q.shape == (45, STEPS // 10 + 1, 1)


def test_two_joint_sweep_and_float32():
    s = rbx.sim.grid_states(
        [[-1.0, 1.0], [0.0, 0.5]], [[0.0, 0.0], [-1.0, 1.0]], (3, 2, 1, 2), dtype=jnp.float32
    )
    p = planar_2r.Params(damping=(0.1, 0.2))
    r = rbx.sweep(planar_2r.system, p, s.q, s.qd, dt=0.01, steps=20, chunk_size=5)
    assert r.q.dtype == np.float32 and r.q.shape == (12, 2)
    ref = rbx.sim.simulate_final(planar_2r.system, p, s.q[7], s.qd[7], dt=0.01, steps=20)
    np.testing.assert_allclose(r.q[7], ref.q, rtol=1e-5, atol=1e-6)


def test_progress_reports_every_trajectory(states):
    stream = io.StringIO()
    bar = rbx.sim.Progress(45, desc="t", unit="traj", interval=0.0, stream=stream)
    rbx.sweep(
        pendulum.system, P0, states.q, states.qd, dt=DT, steps=STEPS, chunk_size=20, progress=bar
    )
    lines = stream.getvalue().strip().splitlines()
    assert [line.split()[1] for line in lines] == ["20/45", "40/45", "45/45"]


def test_bad_inputs_raise(states):
    with pytest.raises(ValueError, match="shape"):
        rbx.sweep(planar_2r.system, planar_2r.Params(), states.q, states.qd, dt=DT, steps=3)
    with pytest.raises(ValueError, match="save_every"):
        rbx.sweep(pendulum.system, P0, states.q, states.qd, dt=DT, steps=10, save_every=3)


_SHARDED = textwrap.dedent(
    """
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import rbx
    from rbx.systems import pendulum
    assert len(jax.devices()) == 4, jax.devices()
    p = pendulum.Params(damping=0.3, length=0.8)
    s = rbx.sim.grid_states([-3.0, 3.0], [-4.0, 4.0], (9, 5))
    kw = dict(dt=0.02, steps=40, params_batch={"damping": np.array([0.1, 0.7])}, chunk_size=22)
    sharded = rbx.sweep(pendulum.system, p, s.q, s.qd, **kw)
    single = rbx.sweep(pendulum.system, p, s.q, s.qd, devices=jax.devices()[:1], **kw)
    np.savez(OUT, q4=sharded.q, qd4=sharded.qd, q1=single.q, qd1=single.qd)
    """
)


@pytest.mark.slow
def test_sharded_over_four_cpu_devices_equals_unsharded(tmp_path, states):
    out = tmp_path / "sharded.npz"
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    code = f"OUT = {str(out)!r}\n" + _SHARDED
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    d = np.load(out)
    np.testing.assert_allclose(d["q4"], d["q1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(d["qd4"], d["qd1"], rtol=0, atol=1e-12)
    here = rbx.sweep(
        pendulum.system,
        P0,
        states.q,
        states.qd,
        dt=DT,
        steps=STEPS,
        params_batch={"damping": np.array([0.1, 0.7])},
    )
    np.testing.assert_allclose(d["q4"], here.q, rtol=0, atol=1e-12)
