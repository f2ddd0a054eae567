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

from typing import NamedTuple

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
            ``value``, ``gradient_norm``, ``history`` and ``gradient_norms`` are
            diagnostics and carry no derivative; ``x`` does.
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

    ``descend`` takes the loss and the optimiser as Python callables and is not cached:
    called eagerly it traces and compiles on every call, so a repeated minimisation
    belongs inside ``jax.jit`` with the loss and optimiser fixed, as rbx's own callers
    do (first-call and per-call figures: docs/results.md, "First answers").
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

    dtype = jnp.result_type(*jax.tree.leaves(x0))
    inf = jnp.asarray(jnp.inf, dtype)
    nan = jnp.full((steps,), jnp.nan, dtype)

    # Pass k applies the update computed from the evaluation of pass k − 1 (none on pass
    # 0) and evaluates L and ∇L at the new iterate: steps + 1 passes make the steps
    # updates and the evaluation of the returned iterate, with L traced once.
    def do_update(x, state, f, g, best_x):
        u, state_new = update(g, state, x, f)
        x_new = optax.apply_updates(x, u)
        x_new = x_new if project is None else project(x_new)
        if keep_best:  # a step to a non-finite x, or from a non-finite L, is undone
            finite = _all_finite(x_new) & jnp.isfinite(f)
            x_new = _where(finite, x_new, best_x)
            state_new = _where(finite, state_new, state)
        return x_new, state_new

    def one_pass(c):
        x, state, f, g, best, k, hist, norms = c
        x, state = jax.lax.cond(
            k == 0, lambda: (x, state), lambda: do_update(x, state, f, g, best[0])
        )
        f, g = evaluate(x, state)
        # the diagnostics carry no derivative: x's does not pass through them
        f_, g_ = jax.lax.stop_gradient((f, g))
        gmax = _max_abs(g_).astype(dtype)
        if keep_best:
            better = jnp.isfinite(f_) & (f_ <= best[1])
            best = (
                _where(better, x, best[0]),
                jnp.where(better, f_, best[1]),
                jnp.where(better, gmax, best[2]),
            )
        else:
            best = (best[0], f_, gmax)
        if steps > 0:
            i = jnp.minimum(k, steps - 1)
            keep = k < steps  # the last pass evaluates the returned iterate only
            hist = hist.at[i].set(jnp.where(keep, f_, hist[i]))
            norms = norms.at[i].set(jnp.where(keep, optax.tree.norm(g_).astype(dtype), norms[i]))
        return x, state, f, g, best, k + 1, hist, norms

    g0 = jax.tree.map(jnp.zeros_like, x0)
    best0 = (x0, inf, inf)
    carry = (x0, state0, jnp.zeros((), dtype), g0, best0, jnp.asarray(0), nan, nan)
    if tolerance is None:
        carry, _ = jax.lax.scan(lambda c, _: (one_pass(c), None), carry, None, length=steps + 1)
    else:
        gtol = jnp.asarray(tolerance, dtype)

        def more(c):
            first = c[5] == 0
            return first | ((c[4][2] > gtol) & (c[5] <= steps))

        carry = jax.lax.while_loop(more, one_pass, carry)
    x, _, _, _, best, k, hist, norms = carry
    if tolerance is not None:  # the pass that stopped evaluated the returned iterate only
        taken = jnp.arange(steps) < k - 1
        hist, norms = jnp.where(taken, hist, jnp.nan), jnp.where(taken, norms, jnp.nan)
    x = best[0] if keep_best else x
    return Descent(x, best[1], best[2], k - 1, hist, norms)
