"""Type aliases and the callable contracts shared by every layer.

Each contract is a :class:`typing.Protocol`; any function with the matching
signature satisfies it (no subclassing). Shapes: ``n`` generalized
coordinates, ``m`` inputs.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import jax

Array = jax.Array
"""A JAX array (or anything ``jnp.asarray`` accepts where an input)."""

PyTree = Any
"""A JAX pytree: nested tuples, lists, dicts, NamedTuples or registered dataclasses of arrays."""


class State(NamedTuple):
    """Mechanical state of a system.

    Attributes:
        q: generalized coordinates, shape ``(n,)``.
        qd: generalized velocities, shape ``(n,)``.
    """

    q: Array
    qd: Array


class Accel(Protocol):
    """A second-order vector field ``accel(q, qd, t) -> q̈`` (shapes ``(n,), (n,), () -> (n,)``)."""

    def __call__(self, q: Array, qd: Array, t: Array, /) -> Array: ...


class Step(Protocol):
    """One integrator step ``step(accel, state, t, dt) -> State`` from t to t + dt."""

    def __call__(self, accel: Accel, state: State, t: Array, dt: Array, /) -> State: ...


class Controller(Protocol):
    """A feedback law ``controller(params, state, t) -> τ`` (shape ``(n,)``, N·m or N).

    ``params`` are the simulated system's params (so a controller can use or
    ignore the true model); gains belong in the controller's own arguments,
    bound with :class:`jax.tree_util.Partial` so they are traced, not baked in.
    """

    def __call__(self, params: PyTree, state: State, t: Array, /) -> Array: ...


class Reference(Protocol):
    """A reference trajectory ``reference(t) -> (q_r, q̇_r, q̈_r)``, each shape ``(n,)``."""

    def __call__(self, t: Array, /) -> tuple[Array, Array, Array]: ...


class Reduction(Protocol):
    """A running reduction ``reduce(params, carry, state, t) -> carry`` along a rollout."""

    def __call__(self, params: PyTree, carry: PyTree, state: State, t: Array, /) -> PyTree: ...


class FrictionLaw(Protocol):
    """A joint friction law ``friction(fp, qd) -> τ_f`` (shape ``(n,)``), opposing motion."""

    def __call__(self, fp: PyTree, qd: Array, /) -> Array: ...
