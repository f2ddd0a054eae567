"""Rollout time stamps t₀ + k·h, and bad arguments of simulate / simulate_final / sweep."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum

P = pendulum.Params(damping=0.2)


def _last_time(params, carry, state, t):
    del params, carry, state
    return t


# ---------------------------------------------------------------- time


def test_float32_time_is_t0_plus_k_dt_after_1e5_steps():
    """10⁵ steps of 1 ms in float32 end at 100 s exactly (accumulating t + h gives 99.957 s)."""
    q0, qd0 = jnp.array([0.5], jnp.float32), jnp.zeros(1, jnp.float32)
    kw = dict(dt=1e-3, steps=100_000, method="euler")
    tr = rbx.simulate(pendulum.system, P, q0, qd0, save_every=50_000, **kw)
    assert tr.t.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(tr.t), np.float32([0.0, 50.0, 100.0]))
    fin = rbx.sim.simulate_final(
        pendulum.system, P, q0, qd0, reduce=_last_time, init=jnp.float32(0.0), **kw
    )
    assert float(fin.t) == 100.0 and float(fin.carry) == 100.0
    res = rbx.sweep(
        pendulum.system,
        P,
        np.float32([[0.5], [1.0]]),
        np.zeros((2, 1), np.float32),
        reduce=_last_time,
        init=jnp.float32(0.0),
        **kw,
    )
    np.testing.assert_array_equal(res.carry, np.float32([100.0, 100.0]))
    assert res.t == 100.0


def test_time_starts_at_t0():
    q0, qd0 = jnp.array([0.5], jnp.float32), jnp.zeros(1, jnp.float32)
    tr = rbx.simulate(
        pendulum.system, P, q0, qd0, dt=1e-3, steps=10_000, save_every=10_000, t0=1000.0
    )
    np.testing.assert_array_equal(np.asarray(tr.t), np.float32([1000.0, 1010.0]))


# ---------------------------------------------------------------- bad arguments


def _simulate(**kw):
    args = dict(q0=[0.1], qd0=[0.0], dt=0.01, steps=5) | kw
    q0, qd0 = args.pop("q0"), args.pop("qd0")
    return rbx.simulate(pendulum.system, P, q0, qd0, **args)


def _simulate_final(**kw):
    args = dict(q0=[0.1], qd0=[0.0], dt=0.01, steps=5) | kw
    q0, qd0 = args.pop("q0"), args.pop("qd0")
    return rbx.sim.simulate_final(pendulum.system, P, q0, qd0, **args)


def _sweep(**kw):
    args = dict(q0=[[0.1], [0.2]], qd0=[[0.0], [0.0]], dt=0.01, steps=5) | kw
    q0, qd0 = args.pop("q0"), args.pop("qd0")
    return rbx.sweep(pendulum.system, P, q0, qd0, **args)


ENTRY_POINTS = {"simulate": _simulate, "simulate_final": _simulate_final, "sweep": _sweep}

BAD = [
    (dict(dt=math.inf), r"dt must be a finite number > 0 \[s\], got inf"),
    (dict(dt=math.nan), r"dt must be a finite number > 0 \[s\], got nan"),
    (dict(dt=0.0), r"dt must be .* > 0 .*got 0\.0"),
    (dict(dt=-0.01), r"dt must be .* > 0 .*got -0\.01"),
    (dict(dt="fast"), r"dt must be .*got 'fast'"),
    (dict(steps=0), r"steps must be an int >= 1, got 0"),
    (dict(steps=-3), r"steps must be an int >= 1, got -3"),
    (dict(steps=2.5), r"steps must be an int >= 1, got 2\.5"),
    (dict(steps=True), r"steps must be an int >= 1, got True"),
    (dict(t0=math.nan), r"t0 must be a finite number \[s\], got nan"),
    (dict(method="leapfrog"), r"method='leapfrog'; allowed: \['euler'"),
]


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
@pytest.mark.parametrize("kwargs,match", BAD, ids=[m for _, m in BAD])
def test_bad_scalar_arguments_name_the_argument_and_value(entry, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ENTRY_POINTS[entry](**kwargs)


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_non_finite_initial_states_are_refused(entry):
    batched = entry == "sweep"
    nan_q = [[0.1], [math.nan]] if batched else [math.nan]
    inf_qd = [[0.0], [math.inf]] if batched else [math.inf]
    name = "q0s" if batched else "q0"
    with pytest.raises(ValueError, match=rf"{name} must be finite, got nan at index"):
        ENTRY_POINTS[entry](q0=nan_q)
    with pytest.raises(ValueError, match=rf"{name.replace('q', 'qd', 1)} must be finite, got inf"):
        ENTRY_POINTS[entry](qd0=inf_qd)


def test_integer_initial_states_are_cast_to_float():
    """Integer q0/q̇0 give the same rollout as the equal float values (default float dtype)."""
    tr_i = _simulate(q0=np.array([1]), qd0=np.array([0]))
    tr_f = _simulate(q0=np.array([1.0]), qd0=np.array([0.0]))
    assert tr_i.q.dtype == jnp.float64
    np.testing.assert_array_equal(tr_i.q, tr_f.q)
    fin = _simulate_final(q0=1, qd0=0)
    np.testing.assert_array_equal(fin.q, tr_f.q[-1])
    sw_i = _sweep(q0=np.array([[1], [2]]), qd0=np.zeros((2, 1), int))
    sw_f = _sweep(q0=np.array([[1.0], [2.0]]), qd0=np.zeros((2, 1)))
    assert sw_i.q.dtype == np.float64
    np.testing.assert_array_equal(sw_i.q, sw_f.q)
    np.testing.assert_array_equal(sw_i.q[0], tr_f.q[-1])


def test_sweep_empty_batches_are_refused():
    with pytest.raises(
        ValueError, match=r"no initial state \(shape \(0, 1\)\); a sweep needs B >= 1"
    ):
        _sweep(q0=np.zeros((0, 1)), qd0=np.zeros((0, 1)))
    with pytest.raises(ValueError, match=r"params_batch holds no parameter value \(P = 0"):
        _sweep(params_batch={"damping": np.zeros(0)})
    with pytest.raises(ValueError, match=r"chunk_size must be an int >= 1, got 0"):
        _sweep(chunk_size=0)


def test_complex_initial_states_are_refused():
    with pytest.raises(ValueError, match="q0 must be real"):
        _simulate(q0=np.array([1.0 + 1j]))
