"""Configuration spaces: where q lives, and how a velocity moves it.

Most systems have q ∈ ℝⁿ and q̇ as their velocity. A robot with a floating base
has its base pose on the Lie group SE(3): the configuration q has n_q entries
(a unit quaternion among them) and the velocity v has n_v = n_q − 1 (a twist),
so the engine's equations are written in v:

    M(q) v̇ + h(q, v) = τ,   with v, v̇, τ, h of size n_v and q of size n_q.

A :class:`ConfigurationSpace` carries the group operations that replace q + h q̇:

    q ⊕ δ          (``integrate``: move q along the tangent vector δ ∈ ℝ^{n_v}),
    q₁ ⊖ q₀        (``difference``: the δ with q₀ ⊕ δ = q₁, the shortest one),
    δ̇ = J_r(δ)⁻¹ v (``chart_rate``: the rate of the chart coordinate δ of
                    q(t) = q₀ ⊕ δ(t) when the velocity is v; J_r the right Jacobian),

with q ⊕ 0 = q, (q ⊕ δ) ⊖ q = δ for small δ, and J_r(0) = 𝟙. The integrators of
:mod:`rbx.sim` step on the group with them (a Runge–Kutta step in the chart at the
current state keeps its order of accuracy). ``None`` on a :class:`~rbx.System`
means the flat space ℝⁿ: q ⊕ δ = q + δ.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax.numpy as jnp

from ._compiled import eager_jit
from ._types import Array


@dataclasses.dataclass(frozen=True)
class ConfigurationSpace:
    """A configuration manifold of dimension ``n_v`` embedded in ℝ^{n_q} (static).

    Attributes:
        n_q: entries of a configuration q.
        n_v: entries of a velocity or tangent vector (the manifold's dimension).
        integrate: ``(q, delta) -> q ⊕ δ``, ``(n_q,), (n_v,) -> (n_q,)``.
        difference: ``(q0, q1) -> q₁ ⊖ q₀``, ``(n_q,), (n_q,) -> (n_v,)``.
        chart_rate: ``(delta, v) -> J_r(δ)⁻¹ v``, ``(n_v,), (n_v,) -> (n_v,)``.
        neutral: ``(dtype) -> q`` the identity configuration, ``(n_q,)``.
        name: what it is, for messages.
    """

    n_q: int
    n_v: int
    integrate: Callable[[Array, Array], Array]
    difference: Callable[[Array, Array], Array]
    chart_rate: Callable[[Array, Array], Array]
    neutral: Callable[..., Array]
    name: str = "manifold"


def require_flat(system, what: str) -> None:
    """ValueError naming ``what`` and the space when ``system``'s q lives on a manifold
    (for algorithms written for q ∈ ℝⁿ, which would treat a quaternion as a vector)."""
    space = system.configuration_space
    if space is not None:
        raise ValueError(
            f"{what} takes a system whose configuration is a vector (q ∈ ℝⁿ); "
            f"{system.name!r} has q on {space.name} (n_q = {space.n_q}, n_v = {space.n_v})"
        )


@eager_jit
def integrate(system, q: Array, v: Array, dt=1.0) -> Array:
    """q ⊕ (dt · v): the configuration reached from q moving with velocity v for dt.

    q + dt·v on a flat space; the group exponential on a manifold (a floating
    base: the base pose times exp(dt · twist), the joints added).

    Args:
        system: a :class:`~rbx.System`.
        q: configuration, shape ``(n_q,)``.
        v: velocity, shape ``(n_v,)``.
        dt: duration [s] (or 1 for a plain displacement).

    Returns:
        shape ``(n_q,)``, the dtype of q.
    """
    q, v = jnp.asarray(q), jnp.asarray(v)
    space = system.configuration_space
    if space is None:
        return q + dt * v.astype(q.dtype)
    return space.integrate(q, dt * v.astype(q.dtype))


@eager_jit
def difference(system, q0: Array, q1: Array) -> Array:
    """q₁ ⊖ q₀: the tangent vector δ with q₀ ⊕ δ = q₁, shape ``(n_v,)``.

    q₁ − q₀ on a flat space; the group logarithm of q₀⁻¹ q₁ on a manifold
    (rotation part of norm ≤ π: the shortest way round).
    """
    q0, q1 = jnp.asarray(q0), jnp.asarray(q1)
    space = system.configuration_space
    if space is None:
        return q1 - q0
    return space.difference(q0, q1)


def neutral_configuration(system, dtype=None) -> Array:
    """The configuration at the identity: zeros on a flat space; for a floating base,
    the base at the world origin with the identity quaternion and the joints at 0."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    space = system.configuration_space
    if space is None:
        return jnp.zeros(system.n_q, dtype)
    return space.neutral(dtype)
