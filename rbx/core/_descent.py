"""One driver for every optax loop in rbx: fixed steps or a gradient stopping rule,
an optional projection, and the best finite iterate kept.

Each step, from the iterate x_k and optimiser state s_k,

    f_k, g_k = L(x_k), ∇L(x_k)
    u_k, s_{k+1} = optimizer.update(g_k, s_k, x_k)
    x_{k+1} = P(x_k + u_k)                                  (P: ``project``, else identity)

for ``steps`` steps (one ``lax.scan``: reverse-mode differentiable through the
updates), or while ‖g_k‖∞ > ``tolerance`` (one ``lax.while_loop``). Optimisers with
a line search that store the value and gradient in their state (``optax.lbfgs``)
get them from there, as optax intends, and receive ``value``, ``grad`` and
``value_fn``; other optimisers are called with the gradient alone.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array, PyTree


class Descent(NamedTuple):
    """Result of :func:`descend`.

    Attributes:
        x: the returned iterate (the last one, or with ``keep_best`` the finite one of
            lowest loss among all evaluated, the last included).
        value: L(x), shape ``()``.
        gradient_norm: ‖∇L(x)‖∞ at the returned x, shape ``()``.
        iterations: steps taken, shape ``()`` (``steps`` unless ``tolerance`` stopped
            the loop early).
        history: L(x_k) before each step, shape ``(steps,)``; NaN after an early stop.
        gradient_norms: ‖∇L(x_k)‖₂ (the global norm over the pytree, before any
            clipping the optimiser does), shape ``(steps,)``; NaN after an early stop.
    """

    x: PyTree
    value: Array
    gradient_norm: Array
    iterations: Array
    history: Array
    gradient_norms: Array


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _max_abs(tree) -> Array:
    return jnp.max(jnp.stack([jnp.max(jnp.abs(leaf)) for leaf in jax.tree.leaves(tree)]))


def _all_finite(tree) -> Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(tree)]))


def descend(
    loss,
    x0: PyTree,
    optimizer,
    *,
    steps: int,
    project=None,
    keep_best: bool = False,
    tolerance: float | None = None,
) -> Descent:
    """Minimise the scalar ``loss(x)`` (any pytree x) from ``x0`` with an optax optimiser.

    Args:
        loss: differentiable ``loss(x) -> scalar``.
        x0: the first iterate (projected first when ``project`` is given).
        optimizer: an ``optax.GradientTransformation`` (``optax.adam(1e-2)``,
            ``optax.lbfgs()``, a ``optax.chain``, …).
        steps: number of steps (static), or the most steps when ``tolerance`` is set.
        project: ``P(x) -> x`` applied after every update (e.g. a clip to bounds).
        keep_best: return the finite iterate of lowest loss instead of the last; a
            step that makes x or L non-finite is undone (x and the optimiser state go
            back, the next step retries from the best point), so one overflow does
            not end the run in NaN.
        tolerance: stop once ‖∇L(x_k)‖∞ ≤ tolerance (a ``while_loop``: not
            reverse-differentiable; without it the steps run in a ``scan``).

    Returns:
        :class:`Descent`.
    """
    import optax  # imported where used: `import rbx` stays light

    steps = int(steps)
    x0 = x0 if project is None else project(x0)
    state0 = optimizer.init(x0)
    stores_value = optax.tree.get(state0, "value") is not None
    if stores_value:
        value_and_grad_from_state = optax.value_and_grad_from_state(loss)

        def evaluate(x, state):
            return value_and_grad_from_state(x, state=state)

        def update(g, state, x, f):
            return optimizer.update(g, state, x, value=f, grad=g, value_fn=loss)
    else:
        value_and_grad = jax.value_and_grad(loss)

        def evaluate(x, state):
            return value_and_grad(x)

        def update(g, state, x, f):
            return optimizer.update(g, state, x)

    dtype = jnp.result_type(jax.eval_shape(loss, x0).dtype)
    inf = jnp.asarray(jnp.inf, dtype)

    def step(carry: tuple[Any, ...]):
        """One update; returns the new carry and (f_k, ‖g_k‖₂)."""
        x, state, best_x, best_f, k, _ = carry
        f, g = evaluate(x, state)
        u, state_new = update(g, state, x, f)
        x_new = optax.apply_updates(x, u)
        x_new = x_new if project is None else project(x_new)
        if keep_best:
            better = jnp.isfinite(f) & (f < best_f)
            best_x, best_f = _where(better, x, best_x), jnp.where(better, f, best_f)
            finite = _all_finite(x_new) & jnp.isfinite(f)
            x_new = _where(finite, x_new, best_x)
            state_new = _where(finite, state_new, state)
        out = (x_new, state_new, best_x, best_f, k + 1, _max_abs(g).astype(dtype))
        return out, (f, optax.tree.norm(g).astype(dtype))

    carry = (x0, state0, x0, inf, jnp.asarray(0), inf)
    if steps == 0:
        hist = norms = jnp.zeros((0,), dtype)
    elif tolerance is None:
        carry, (hist, norms) = jax.lax.scan(lambda c, _: step(c), carry, None, length=steps)
    else:
        gtol = jnp.asarray(tolerance, dtype)

        def body(c):
            inner, hist, norms = c
            inner, (f, n) = step(inner)
            k = inner[4] - 1
            return inner, hist.at[k].set(f), norms.at[k].set(n)

        nan = jnp.full((steps,), jnp.nan, dtype)
        carry, hist, norms = jax.lax.while_loop(
            lambda c: (c[0][5] > gtol) & (c[0][4] < steps), body, (carry, nan, nan)
        )
    x, state, best_x, best_f, k, _ = carry
    f, g = evaluate(x, state)
    if keep_best:
        last = jnp.isfinite(f) & (f <= best_f)
        x = _where(last, x, best_x)
        f, g = jax.lax.cond(last, lambda: (f, g), lambda: jax.value_and_grad(loss)(best_x))
    return Descent(x, f, _max_abs(g), k, hist, norms)
