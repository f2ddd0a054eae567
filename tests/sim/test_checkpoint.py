"""Checkpointed sweeps: resume computes only missing chunks, bit-for-bit; bad chunks recomputed.

The reference of every comparison is the same sweep without a store (the
chunk computation itself is checked against independent references in
test_sweep.py); here equality is exact (``np.array_equal``), not a tolerance.
"""

from __future__ import annotations

import errno
import json

import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.sim import _checkpoint
from rbx.systems import pendulum

P0 = pendulum.Params(damping=0.3, length=0.8)
KW = dict(dt=0.02, steps=30, chunk_size=8, params_batch={"damping": np.array([0.1, 0.5, 2.0])})
N_CHUNKS = 8  # 3 damping values × 21 states = 63 rollouts in chunks of 8


def _states():
    return rbx.sim.grid_states([-3.0, 3.0], [-4.0, 4.0], (7, 3))


def _peak_speed(params, carry, state, t):
    """Running reduction: the largest |q̇| seen along the rollout [rad/s]."""
    return jnp.maximum(carry, jnp.abs(state.qd[0]))


def _sweep(store=None, **options):
    s = _states()
    kw = {**KW, **options}
    return rbx.sweep(
        pendulum.system,
        P0,
        s.q,
        s.qd,
        reduce=_peak_speed,
        init=jnp.zeros(()),
        checkpoint=store,
        **kw,
    )


@pytest.fixture(scope="module")
def reference():
    return _sweep()


def _assert_identical(a, b):
    assert a.t == b.t
    for x, y in [(a.q, b.q), (a.qd, b.qd), (a.carry, b.carry)]:
        assert x.shape == y.shape and x.dtype == y.dtype
        assert np.array_equal(np.asarray(x), np.asarray(y))


class StopAfter:
    """A stop flag that turns on once ``k`` chunk files exist in the store."""

    def __init__(self, store_path, k):
        self.dir, self.k = store_path / "chunks", k

    def is_set(self):
        return self.dir.is_dir() and len(list(self.dir.glob("chunk-*.npz"))) >= self.k


def _chunks(store):
    return sorted((store.path / "chunks").glob("chunk-*.npz"))


def test_store_result_equals_plain_sweep_and_is_memory_mapped(tmp_path, reference):
    store = rbx.sim.SweepStore(tmp_path / "s")
    r = _sweep(store)
    _assert_identical(r, reference)
    assert isinstance(r.q, np.memmap)
    meta = json.loads((tmp_path / "s" / "store.json").read_text())
    assert meta["num_chunks"] == N_CHUNKS and meta["total"] == 63
    assert not _chunks(store)  # assembled into result/, chunk files removed
    lines = []
    again = _sweep(rbx.sim.SweepStore(tmp_path / "s", log=lines.append))
    _assert_identical(again, reference)
    assert any("nothing to compute" in s for s in lines)


def test_interrupted_then_resumed_computes_only_missing_chunks(tmp_path, reference):
    path = tmp_path / "s"
    store = rbx.sim.SweepStore(path, stop=StopAfter(path, 3), keep_chunks=True)
    with pytest.raises(rbx.sim.SweepInterrupted) as info:
        _sweep(store)
    written = len(_chunks(store))
    assert 3 <= written < N_CHUNKS and info.value.done == written  # chunks in flight finished
    assert not (path / "result").exists()
    lines = []
    r = _sweep(rbx.sim.SweepStore(path, log=lines.append))
    _assert_identical(r, reference)
    assert any(
        f"{written}/{N_CHUNKS} chunks on disk, computing {N_CHUNKS - written}" in s for s in lines
    )


def test_corrupt_and_truncated_chunks_are_detected_and_recomputed(tmp_path, reference):
    path = tmp_path / "s"
    with pytest.raises(rbx.sim.SweepInterrupted):
        _sweep(rbx.sim.SweepStore(path, stop=StopAfter(path, 4)))
    files = _chunks(rbx.sim.SweepStore(path))
    raw = bytearray(files[0].read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte in the middle of the file (array data)
    files[0].write_bytes(bytes(raw))
    files[1].write_bytes(files[1].read_bytes()[:100])  # truncated
    lines = []
    with pytest.warns(rbx.sim.CorruptChunkWarning) as warned:
        r = _sweep(rbx.sim.SweepStore(path, log=lines.append))
    assert len(warned) == 2
    _assert_identical(r, reference)
    assert any(f"{len(files) - 2}/{N_CHUNKS} chunks on disk" in s for s in lines)


def test_corrupt_assembled_result_is_not_used(tmp_path, reference):
    path = tmp_path / "s"
    _sweep(rbx.sim.SweepStore(path))
    leaf = path / "result" / "leaf-0.npy"
    raw = bytearray(leaf.read_bytes())
    raw[-1] ^= 0x01
    leaf.write_bytes(bytes(raw))
    _assert_identical(_sweep(rbx.sim.SweepStore(path)), reference)  # recomputed from scratch


def test_disk_full_is_a_clear_error_and_leaves_no_result(tmp_path, monkeypatch, reference):
    path = tmp_path / "s"
    real, calls = _checkpoint.write_atomic, []

    def full_after_three(p, data):
        calls.append(p)
        if len(calls) > 3:  # store.json and two chunks fit, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(p, data)

    monkeypatch.setattr(_checkpoint, "write_atomic", full_after_three)
    with pytest.raises(OSError, match="No space left on device") as info:
        _sweep(rbx.sim.SweepStore(path))
    assert info.value.errno == errno.ENOSPC
    assert "chunk" in str(info.value) and str(path) in str(info.value)
    assert len(_chunks(rbx.sim.SweepStore(path))) == 2
    assert not (path / "result").exists()
    assert not list(path.rglob("*.tmp"))
    monkeypatch.setattr(_checkpoint, "write_atomic", real)
    _assert_identical(_sweep(rbx.sim.SweepStore(path)), reference)


def test_a_store_refuses_a_different_sweep_naming_the_key(tmp_path):
    path = tmp_path / "s"
    with pytest.raises(rbx.sim.SweepInterrupted):
        _sweep(rbx.sim.SweepStore(path, stop=StopAfter(path, 1)))
    with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.steps was 30, now 31"):
        _sweep(rbx.sim.SweepStore(path), steps=31)
    with pytest.raises(rbx.sim.CheckpointMismatch, match="chunk_size"):
        _sweep(rbx.sim.SweepStore(path), chunk_size=16)
    with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.params_batch"):
        _sweep(rbx.sim.SweepStore(path), params_batch={"damping": np.array([0.1, 0.5, 2.5])})


def _gain_sweep(store, controller, reduce=None):
    s = rbx.sim.grid_states([-1.0, 1.0], [0.0, 0.0], (4, 1))
    return rbx.sweep(
        pendulum.system,
        P0,
        s.q,
        s.qd,
        dt=0.01,
        steps=100,
        chunk_size=4,
        controller=controller,
        reduce=reduce,
        init=None if reduce is None else jnp.zeros(()),
        checkpoint=store,
    )


def _pd(kp):
    return rbx.control.pd_controller(kp=kp, kd=0.1, q_ref=np.zeros(1))


def test_a_store_tells_controllers_apart_by_their_numbers(tmp_path):
    """Controllers built by the same function with other gains are other sweeps: the store
    refuses them (naming the controller) instead of returning the first one's result; a
    controller built alike (a new object, the same numbers) reuses it without computing."""
    path = tmp_path / "s"
    soft = _gain_sweep(rbx.sim.SweepStore(path), _pd(1.0))
    stiff = _gain_sweep(None, _pd(50.0))
    assert np.abs(np.asarray(soft.qd) - stiff.qd).max() > 0.5  # the gains matter
    with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.controller was 'Partial"):
        _gain_sweep(rbx.sim.SweepStore(path), _pd(50.0))
    lines = []
    again = _gain_sweep(rbx.sim.SweepStore(path, log=lines.append), _pd(1.0))
    assert any("nothing to compute" in s for s in lines)
    assert np.array_equal(np.asarray(again.q), np.asarray(soft.q))
    # a gain of the system-bound PD + gravity controller and one of its bound states
    gravity = lambda kp, q_ref: rbx.control.pd_gravity_controller(  # noqa: E731
        pendulum.system, kp=kp, kd=0.2, q_ref=q_ref
    )
    _gain_sweep(rbx.sim.SweepStore(tmp_path / "g"), gravity(3.0, np.zeros(1)))
    for changed in (gravity(3.5, np.zeros(1)), gravity(3.0, np.full(1, 1e-9))):
        with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.controller"):
            _gain_sweep(rbx.sim.SweepStore(tmp_path / "g"), changed)


def _closure_controller(kp):
    gain = np.asarray(kp)
    return lambda params, state, t: -gain * state.q


def _peak_above(level):
    def reduce(params, carry, state, t):
        return jnp.maximum(carry, jnp.abs(state.qd[0]) - level)

    return reduce


def test_a_store_tells_closures_apart_by_their_values_and_refuses_opaque_ones(tmp_path):
    """Plain functions are told apart by their code and by the numbers and arrays in their
    closures (a controller's gain, a reduction's level); a closure over an object whose
    state cannot be hashed is refused before anything is computed."""
    _gain_sweep(rbx.sim.SweepStore(tmp_path / "c"), _closure_controller(1.0))
    with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.controller"):
        _gain_sweep(rbx.sim.SweepStore(tmp_path / "c"), _closure_controller(50.0))
    _gain_sweep(rbx.sim.SweepStore(tmp_path / "r"), None, _peak_above(0.1))
    with pytest.raises(rbx.sim.CheckpointMismatch, match="inputs.reduce"):
        _gain_sweep(rbx.sim.SweepStore(tmp_path / "r"), None, _peak_above(0.2))
    lines = []
    _gain_sweep(rbx.sim.SweepStore(tmp_path / "r", log=lines.append), None, _peak_above(0.1))
    assert any("nothing to compute" in s for s in lines)

    class Gains:  # an object rbx cannot look into (no dataclass, no pytree)
        __slots__ = ("kp",)

        def __init__(self, kp):
            self.kp = kp

    opaque = Gains(2.0)
    with pytest.raises(rbx.sim.UnfingerprintableInput, match="controller.*'opaque'.*Gains"):
        _gain_sweep(
            rbx.sim.SweepStore(tmp_path / "o"),
            lambda params, state, t: -opaque.kp * state.q,
        )
    assert not (tmp_path / "o").exists()
