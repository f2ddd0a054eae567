"""Callables as pytrees: :class:`jax.tree_util.Partial` with static leading arguments.

Controllers, references and reductions are passed to compiled rollouts as
pytrees: their bound arguments (gains, set points, motors) are leaves, traced
by ``jit``, so a new gain value reuses the compiled code. Static structure
(a :class:`~rbx.System`, a flag, a plain-function reference) must not be a
leaf; :func:`tree_partial` folds it into the function instead, through a
frozen wrapper that compares by value, so two callables built alike share
one compilation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax

Partial = jax.tree_util.Partial


@dataclasses.dataclass(frozen=True)
class _StaticBound:
    """``fn`` with static leading arguments (hashable, compares by value)."""

    fn: Callable
    static: tuple = ()

    def __call__(self, *args):
        return self.fn(*self.static, *args)


def tree_partial(fn: Callable, *args, static: tuple = ()) -> Partial:
    """``fn(*static, *args, *rest)`` as a :class:`jax.tree_util.Partial`.

    ``args`` are pytrees (traced leaves); ``static`` is a tuple of hashable
    values bound first and kept out of the pytree (part of the treedef).

        f = tree_partial(_pd_gravity, kp, kd, static=(system,))
        f(params, state, t) == _pd_gravity(system, kp, kd, params, state, t)
    """
    f = _StaticBound(fn, tuple(static)) if static else fn
    return Partial(f, *args)


def as_tree_partial(fn: Callable | None) -> Partial | None:
    """``fn`` as a :class:`jax.tree_util.Partial` (unchanged if it is one; ``None`` stays ``None``).

    A plain function becomes a Partial without arguments, so it can be passed
    to a jitted rollout as a pytree (its identity is then part of the
    compiled function's cache key).
    """
    if fn is None or isinstance(fn, Partial):
        return fn
    if not callable(fn):
        raise TypeError(f"expected a callable (or None), got {type(fn).__name__}: {fn!r}")
    return Partial(fn)
