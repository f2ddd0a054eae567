"""rbx.core helpers: wrap_angle, tree_partial / as_tree_partial, on_base / base_params, sincos."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.core import as_tree_partial, base_params, on_base, tree_partial, wrap_angle


def test_wrap_angle_interval_and_centre():
    x = np.linspace(-20, 20, 4001)
    for centre in (0.0, math.pi, -2.5):
        w = np.asarray(wrap_angle(x, centre=centre))
        assert np.all(w >= centre - math.pi - 1e-12) and np.all(w < centre + math.pi)
        k = (w - x) / (2 * math.pi)
        np.testing.assert_allclose(k, np.round(k), atol=1e-12)  # differs by a multiple of 2π
    # the half-open convention [c − π, c + π)
    assert float(wrap_angle(math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(-math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(0.0, centre=math.pi)) == pytest.approx(0.0)
    assert float(wrap_angle(2 * math.pi, centre=math.pi)) == pytest.approx(0.0)


def test_wrap_angle_dtype_and_gradient():
    assert wrap_angle(jnp.float32(7.0)).dtype == jnp.float32
    assert wrap_angle(jnp.arange(3)).dtype == jnp.result_type(float)  # integers become float
    g = jax.grad(lambda x: wrap_angle(x, centre=1.0))(jnp.array([0.3, 5.0, -9.0]).sum())
    assert float(g) == 1.0


def _affine(a, b, x):
    return a * x + b


def _scaled(power, a, x):  # ``power`` static, ``a`` traced
    return a * x**power


def test_tree_partial_traces_arguments_and_folds_static_ones():
    f = tree_partial(_affine, 2.0, 1.0)
    assert isinstance(f, jax.tree_util.Partial)
    assert float(f(3.0)) == 7.0
    g = tree_partial(_scaled, jnp.float64(2.0), static=(3,))
    assert float(g(2.0)) == 16.0
    assert len(jax.tree_util.tree_leaves(g)) == 1  # only ``a`` is a leaf
    traces = []

    @jax.jit
    def run(fn, x):
        traces.append(1)
        return fn(x)

    run(g, 2.0)
    run(tree_partial(_scaled, jnp.float64(5.0), static=(3,)), 2.0)  # new leaf, same code
    assert len(traces) == 1
    run(tree_partial(_scaled, jnp.float64(5.0), static=(2,)), 2.0)  # new static: recompiles
    assert len(traces) == 2


def test_as_tree_partial():
    assert as_tree_partial(None) is None
    f = tree_partial(_affine, 1.0, 0.0)
    assert as_tree_partial(f) is f
    g = as_tree_partial(math.sin)
    assert isinstance(g, jax.tree_util.Partial) and g(0.0) == 0.0
    with pytest.raises(TypeError, match="expected a callable"):
        as_tree_partial(3.0)


class _Extended(NamedTuple):
    base: float
    extra: float


def test_on_base_and_base_params():
    lifted = on_base(_affine)
    assert lifted == on_base(_affine) and hash(lifted) == hash(on_base(_affine))
    assert lifted(_Extended(2.0, 99.0), 3.0, 1.0) == 2.0 * 1.0 + 3.0
    assert base_params(_Extended(2.0, 99.0)) == 2.0
    with pytest.raises(TypeError, match=r"named params structure with a \.base field, got tuple"):
        lifted((2.0, 99.0), 3.0, 1.0)


def test_sincos_is_sin_and_cos():
    x = jnp.linspace(-50.0, 50.0, 1001)
    s, c = rbx.core.sincos(x)
    np.testing.assert_allclose(s, np.sin(np.asarray(x)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(c, np.cos(np.asarray(x)), rtol=0, atol=1e-15)
