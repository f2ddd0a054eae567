"""Systems extended by an extra term: the base system's callables on the base params.

A combinator such as :func:`rbx.actuation.with_friction` builds a new
:class:`~rbx.System` whose params are a named pair ``(base, extra)`` (a
NamedTuple with a ``base`` field). The base system's energies and forces
still take the base params; :func:`on_base` lifts them, and
:func:`with_generalized_force` adds a non-conservative force (friction, contact)
keeping the base system's own routes and configuration manifold.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from ._system import System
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


@dataclasses.dataclass(frozen=True)
class _NonConservative:
    """Q_nc'(extended, q, q̇) = Q_nc(base, q, q̇) + extra(extended, q, q̇)."""

    base: Callable | None
    extra: Callable

    def __call__(self, params, q, qd):
        Q = self.extra(params, q, qd)
        return Q if self.base is None else self.base(base_params(params), q, qd) + Q


@dataclasses.dataclass(frozen=True)
class _ForwardWithForce:
    """The base route's q̈ with the extra force applied: FD(base, q, q̇, τ + extra)."""

    base: Callable
    extra: Callable

    def __call__(self, params, q, qd, tau):
        return self.base(base_params(params), q, qd, tau + self.extra(params, q, qd))


@dataclasses.dataclass(frozen=True)
class _InverseWithForce:
    """The base route's τ less the extra force: ID(base, q, q̇, q̈) − extra."""

    base: Callable
    extra: Callable

    def __call__(self, params, q, qd, qdd):
        return self.base(base_params(params), q, qd, qdd) - self.extra(params, q, qd)


def with_generalized_force(system: System, extra: Callable, *, name: str) -> System:
    """The system with an extra non-conservative generalized force,

        Q_nc'(q, q̇) = Q_nc(q, q̇) + extra(params, q, q̇),

    ``extra`` taking the extended params (a structure with a ``base`` field for the base
    system's). T, V, M and the bias are the base system's; its own forward and inverse
    dynamics, when it has them (a robot's recursive route), take the extra force as an
    applied one, and its configuration manifold (a floating base) is kept. ``extra``
    must be hashable by value (a frozen dataclass) for two systems built alike to share
    compiled code.
    """
    lift = lambda f: None if f is None else on_base(f)  # noqa: E731
    fd, inv = system.forward_dynamics, system.inverse_dynamics
    return System(
        kinetic_energy=on_base(system.kinetic_energy),
        potential_energy=on_base(system.potential_energy),
        n_q=system.n_q,
        coordinate_names=system.coordinate_names,
        generalized_force=_NonConservative(system.generalized_force, extra),
        name=name,
        forward_dynamics=None if fd is None else _ForwardWithForce(fd, extra),
        inverse_dynamics=None if inv is None else _InverseWithForce(inv, extra),
        mass_matrix=lift(system.mass_matrix),
        bias_force=lift(system.bias_force),
        configuration_space=system.configuration_space,
    )
