"""eager_jit: one trace per static structure and abstract signature, the same values as the
plain function eagerly and under every transformation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbx.core._compiled import eager_jit

TRACES: list = []


def _plain(a, b, *, k=2, name="x", fn=None):
    TRACES.append(name)
    out = a * k + jnp.sum(jnp.asarray(b)) * jnp.sin(a)
    return out if fn is None else fn(out)


f = eager_jit(_plain, static_argnames=("k",))


def _count(call):
    before = len(TRACES)
    out = call()
    return out, len(TRACES) - before


def test_repeated_eager_calls_with_new_values_trace_once():
    a = jnp.linspace(0.1, 0.3, 3)
    _, first = _count(lambda: f(a, [1.0, 2.0], name="once"))
    outs = []
    for s in (1.0, 2.0, 3.0):
        out, n = _count(lambda s=s: f(s * a, [s, 2.0], name="once"))
        assert n == 0
        outs.append(out)
    assert first == 1
    np.testing.assert_allclose(outs[1], _plain(2.0 * a, [2.0, 2.0]), rtol=1e-15)


def test_static_values_shapes_and_dtypes_are_part_of_the_key():
    a = jnp.ones(3)
    f(a, [1.0], k=2, name="key")
    assert _count(lambda: f(a, [1.0], k=3, name="key"))[1] == 1  # a static argument
    assert _count(lambda: f(a, [1.0], k=3, name="key2"))[1] == 1  # a static leaf
    assert _count(lambda: f(jnp.ones(4), [1.0], k=3, name="key2"))[1] == 1  # a shape
    b32 = np.ones(1, np.float32)
    out, n = _count(lambda: f(jnp.ones(4, jnp.float32), b32, k=3, name="key2"))
    assert n == 1 and out.dtype == jnp.float32  # a dtype, and it is kept


def test_values_equal_the_plain_function_under_every_transformation():
    a = jnp.asarray([0.3, -0.2, 1.1])
    batch = jnp.stack([a, 2 * a])
    b = np.asarray([0.5, 2.0])
    sq = lambda x: x**2
    g = lambda x: f(x, b, k=3, fn=sq)
    ref = lambda x: _plain(x, b, k=3, fn=sq)
    np.testing.assert_allclose(g(a), ref(a), rtol=1e-15)
    for name, transform, x in (
        ("jit", jax.jit, a),
        ("jacfwd", jax.jacfwd, a),
        ("jacrev", jax.jacrev, a),
        ("vmap", jax.vmap, batch),
        ("jit vmap jacfwd", lambda h: jax.jit(jax.vmap(jax.jacfwd(h))), batch),
        ("grad", lambda h: jax.grad(lambda y: jnp.sum(h(y))), a),
    ):
        np.testing.assert_allclose(transform(g)(x), transform(ref)(x), rtol=1e-14, err_msg=name)


def test_an_eager_jacfwd_is_compiled_once():
    a = jnp.asarray([0.3, -0.2, 1.1])
    jac = lambda x: jax.jacfwd(lambda y: f(y, [1.0], name="jac"))(x)
    jac(a)
    _, n = _count(lambda: jac(2 * a))
    assert n == 0


def test_a_caller_jit_traces_repeated_calls_once():
    a = jnp.asarray([0.3, -0.2, 1.1])

    def four(x):
        return sum(f(x + i, [1.0], name="nested") for i in range(4))

    _, n = _count(lambda: jax.jit(four)(a))
    assert n == 1
    np.testing.assert_allclose(
        jax.jit(four)(a), sum(_plain(a + i, [1.0]) for i in range(4)), rtol=1e-15
    )


def test_an_unhashable_static_argument_falls_back_to_the_plain_call():
    a = jnp.ones(2)
    unhashable = {"a": 1, "b": 2}

    def g(x, *, opts):
        return x * len(opts)

    h = eager_jit(g, static_argnames=("opts",))
    np.testing.assert_allclose(h(a, opts=unhashable), 2 * a)


def test_a_misnamed_static_argument_is_refused():
    with pytest.raises(ValueError, match="no parameter"):
        eager_jit(_plain, static_argnames=("kk",))


def test_the_wrapper_keeps_name_doc_and_signature():
    import inspect

    assert f.__name__ == "_plain"
    assert inspect.signature(f) == inspect.signature(_plain)
    assert f.__wrapped__ is _plain


def test_concrete_arguments_inside_a_callers_trace_join_its_program():
    """Constants passed inside a caller's jit or scan body make a nested call (no
    compiler options of its own, which JAX refuses on a nested jit); the values agree."""
    a = np.array([0.1, 0.2])
    want = _plain(a, [1.0])
    under_jit = jax.jit(lambda y: f(a, [1.0], name="nested") + y)(0.0)
    np.testing.assert_allclose(under_jit, want, rtol=1e-15)

    def body(c, _):
        return c + f(a, [1.0], name="nested"), None

    summed, _ = jax.lax.scan(body, jnp.zeros(2), None, length=2)
    np.testing.assert_allclose(summed, 2 * want, rtol=1e-15)


def test_a_content_fingerprint_sees_through_the_wrapper():
    """A sweep store fingerprints an eager_jit function by the function it compiles (its
    executable cache is not part of what it computes)."""
    from rbx.sim._fingerprint import describe

    f(jnp.ones(2), [1.0])  # the cache now holds an executable
    assert describe(f) == describe(eager_jit(_plain, static_argnames=("k",)))
    assert describe(f) != describe(eager_jit(lambda a, b: a))
