"""Costs of trajectory optimisation as pure, composable functions.

A running cost is ``cost(x, u) -> scalar`` and a terminal cost is
``cost(x) -> scalar``, with x = (q, q̇) of shape ``(n_q + n_v,)`` (``(2n,)`` when flat)
and u the inputs of shape ``(m,)``. The total cost of a discrete trajectory is

    J(X, U) = Σ_{k=0}^{N-1} ℓ(x_k, u_k) + ℓ_f(x_N)

(weights carry the step h where ℓ approximates ∫ · dt). Every builder returns
a :class:`jax.tree_util.Partial`, so its numbers (targets, weights) are
traced pytree leaves: a cost can be passed into ``jit`` and ``vmap`` over
its targets without recompiling. Costs add with :func:`sum_costs`.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from jax.tree_util import Partial

from ..core import Array


def _as_matrix(W, size: int) -> Array:
    W = jnp.asarray(W)
    if W.ndim == 0:
        return W * jnp.eye(size, dtype=jnp.result_type(W, float))
    if W.ndim == 1:
        return jnp.diag(W)
    return W


@dataclasses.dataclass(frozen=True)
class _QuadraticRunning:
    """½ eᵀ Q e + ½ (u − u_r)ᵀ R (u − u_r) with e = x − x_r, or x ⊖ x_r on a state manifold
    (``space``); hashable by value, so two costs on the same space share a compiled solver."""

    space: object = None

    def __call__(self, x_ref, u_ref, Q, R, x, u):
        dx = _state_error(self.space, x_ref, x)
        du = u - u_ref
        return 0.5 * (dx @ Q @ dx) + 0.5 * (du @ R @ du)


@dataclasses.dataclass(frozen=True)
class _QuadraticTerminal:
    """½ eᵀ Q e with e as in :class:`_QuadraticRunning`."""

    space: object = None

    def __call__(self, x_ref, Q, x):
        dx = _state_error(self.space, x_ref, x)
        return 0.5 * (dx @ Q @ dx)


def _state_error(space, x_ref, x):
    return x - x_ref if space is None else space.difference(x_ref, x)


def _on_manifold(space) -> bool:
    return space is not None and space.configuration is not None


def _error_size(space, x_ref) -> int:
    return space.n_dx if _on_manifold(space) else x_ref.shape[0]


def quadratic_cost(*, Q, R, x_ref, u_ref=None, state_space=None) -> Partial:
    """Running tracking cost ℓ(x, u) = ½ (x − x_r)ᵀ Q (x − x_r) + ½ (u − u_r)ᵀ R (u − u_r).

    Args:
        Q: state weight, ``(2n, 2n)``, ``(2n,)`` (diagonal) or scalar.
        R: input weight, ``(m, m)``, ``(m,)`` or scalar (scalar needs ``u_ref``
            or is taken for m = 1).
        x_ref: target state, shape ``(2n,)``.
        u_ref: target input, shape ``(m,)`` (default zero of R's size).
        state_space: a :class:`rbx.control.StateSpace` on a manifold (a floating
            base): the error is then x ⊖ x_r ∈ ℝ^{2 n_v} (the base's pose error a twist)
            and Q has that size; ``None``: x − x_r.
    """
    x_ref = jnp.asarray(x_ref)
    Q = _as_matrix(Q, _error_size(state_space, x_ref))
    R = jnp.asarray(R)
    m = R.shape[0] if R.ndim else (1 if u_ref is None else jnp.asarray(u_ref).shape[0])
    R = _as_matrix(R, m)
    u_ref = jnp.zeros(m, R.dtype) if u_ref is None else jnp.asarray(u_ref)
    space = state_space if _on_manifold(state_space) else None
    return Partial(_QuadraticRunning(space), x_ref, u_ref, Q, R)


def effort_cost(*, R) -> Partial:
    """Running effort ℓ(x, u) = ½ uᵀ R u (R as in :func:`quadratic_cost`)."""
    R = jnp.asarray(R)
    m = R.shape[0] if R.ndim else 1
    R = _as_matrix(R, m)
    return Partial(_effort, R)


def _effort(R, x, u):
    del x
    return 0.5 * (u @ R @ u)


def terminal_quadratic_cost(*, Q, x_ref, state_space=None) -> Partial:
    """Terminal cost ℓ_f(x) = ½ (x − x_r)ᵀ Q (x − x_r), e.g. the upright state as x_r
    (x ⊖ x_r with a ``state_space`` on a manifold, as in :func:`quadratic_cost`)."""
    x_ref = jnp.asarray(x_ref)
    Q = _as_matrix(Q, _error_size(state_space, x_ref))
    space = state_space if _on_manifold(state_space) else None
    return Partial(_QuadraticTerminal(space), x_ref, Q)


def _upright(weight_angle, weight_velocity, x):
    n = x.shape[0] // 2
    q, qd = x[:n], x[n:]
    return weight_angle * jnp.sum(1.0 + jnp.cos(q)) + 0.5 * weight_velocity * jnp.sum(qd**2)


def terminal_upright_cost(*, weight_angle, weight_velocity) -> Partial:
    """Terminal cost ℓ_f = w_q Σ_i (1 + cos q_i) + ½ w_v |q̇|², zero at every upright q_i = π + 2πk.

    Periodic in each angle (θ = 0 hanging), so it does not prefer π over −π.
    """
    return Partial(_upright, jnp.asarray(weight_angle), jnp.asarray(weight_velocity))


def _energy(energy_fn, e_target, weight, x):
    return 0.5 * weight * (energy_fn(x) - e_target) ** 2


def terminal_energy_cost(energy, *, target, weight) -> Partial:
    """Terminal cost ℓ_f = ½ w (E(x) − E*)², for an energy ``energy(x) -> scalar`` [J].

    ``energy`` is a function (a :class:`~jax.tree_util.Partial` to keep its
    parameters traced), e.g. ``Partial(lambda p, x: rbx.total_energy(...), params)``.
    """
    return Partial(_energy, energy, jnp.asarray(target), jnp.asarray(weight))


def _sum(costs, *args):
    return sum(c(*args) for c in costs)


def sum_costs(*costs) -> Partial:
    """ℓ = Σ_i ℓ_i: the sum of running costs (all ``(x, u)``) or of terminal costs (all ``(x)``)."""
    if not costs:
        raise ValueError("sum_costs needs at least one cost")
    return Partial(_sum, tuple(costs))


def _scaled(cost, factor, *args):
    return factor * cost(*args)


def scale_cost(cost, factor) -> Partial:
    """ℓ' = c ℓ (e.g. c = h to turn a rate into a per-step cost)."""
    return Partial(_scaled, cost, jnp.asarray(factor))
