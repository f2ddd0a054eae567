"""Systems extended by an extra term: the base system's callables on the base params.

A combinator such as :func:`rbx.actuation.with_friction` builds a new
:class:`~rbx.System` whose params are a named pair ``(base, extra)`` (a
NamedTuple with a ``base`` field). The base system's energies and forces
still take the base params; :func:`on_base` lifts them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from ._types import PyTree


def base_params(params: PyTree) -> PyTree:
    """``params.base`` of an extended system's params, with a clear error if there is none."""
    try:
        return params.base
    except AttributeError:
        raise TypeError(
            "params of an extended system (with_friction, with_rotor_inertia, ...) must be its "
            f"named params structure with a .base field, got {type(params).__name__}"
        ) from None


@dataclasses.dataclass(frozen=True)
class _OnBase:
    fn: Callable

    def __call__(self, params, *args):
        return self.fn(base_params(params), *args)


def on_base(fn: Callable) -> Callable:
    """``fn(params, *args)`` lifted to ``g(extended, *args) = fn(extended.base, *args)``.

    The result is frozen and compares by ``fn``, so systems built twice from
    the same base compare (and hash) equal and share compiled code.
    """
    return _OnBase(fn)
