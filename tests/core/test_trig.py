"""rbx.core.sin / rbx.core.cos: accuracy against NumPy's libm, exact derivatives, dtypes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx

FUNCS = [(rbx.core.sin, np.sin, np.cos), (rbx.core.cos, np.cos, lambda x: -np.sin(x))]


@pytest.mark.parametrize("f, ref, _", FUNCS)
@pytest.mark.parametrize("limit", [1.0, 10.0, 1e3, 1e6, 1e8])
def test_float64_within_two_ulp(f, ref, _, limit):
    x = np.random.default_rng(0).uniform(-limit, limit, 200_000)
    x = np.concatenate([x, np.arange(-64, 65) * np.pi / 4, [0.0, -0.0, 1e-300, 5e-324]])
    y = np.asarray(jax.jit(f)(x))
    r = ref(x)
    err_ulp = np.abs(y - r) / np.spacing(np.maximum(np.abs(r), np.finfo(float).tiny))
    # Near zeros of the function an absolute bound is the meaningful one.
    assert np.all((err_ulp <= 2.0) | (np.abs(y - r) <= 2.3e-16))
    assert y.dtype == np.float64


@pytest.mark.parametrize("f, ref, _", FUNCS)
def test_float32_accuracy_and_dtype(f, ref, _):
    x = np.random.default_rng(1).uniform(-8192, 8192, 200_000).astype(np.float32)
    y = jax.jit(f)(x)
    assert y.dtype == jnp.float32
    r = ref(x.astype(np.float64))
    assert np.max(np.abs(np.asarray(y, np.float64) - r)) < 2.5 * np.finfo(np.float32).eps


@pytest.mark.parametrize("f, _, dref", FUNCS)
def test_derivatives_exact_any_order(f, _, dref):
    x = np.linspace(-20, 20, 1001)
    np.testing.assert_allclose(jax.vmap(jax.grad(f))(x), dref(x), rtol=0, atol=3e-16)
    # second derivative = −f, by forward over reverse
    d2 = jax.vmap(jax.jacfwd(jax.grad(f)))(x)
    np.testing.assert_allclose(d2, -np.asarray(f(x)), rtol=0, atol=3e-16)


def test_integer_input_and_shapes():
    assert rbx.core.sin(jnp.arange(3)).shape == (3,)
    np.testing.assert_allclose(rbx.core.cos(jnp.zeros((2, 2))), np.ones((2, 2)))
