"""Fixed-step integrators for q̈ = a(q, q̇, t), each with its order of accuracy.

Every step has the signature ``step(accel, state, t, dt) -> State`` (the
:class:`~rbx.core.Step` contract) where ``accel(q, qd, t) -> qdd``; the
registry :data:`INTEGRATORS` maps a name to an :class:`Integrator` that knows
its global order and whether it is symplectic.

On a configuration manifold (``accel.space``, a :class:`~rbx.core.ConfigurationSpace`
that :func:`rbx.sim.make_accel` attaches for a floating-base robot) every q + h v below
is the group's q ⊕ h v, so a unit quaternion stays unit to rounding; Runge–Kutta runs
in the chart δ ↦ q ⊕ δ at the step's start (Munthe-Kaas), its stages' rates
δ̇ = J_r(δ)⁻¹ v, which keeps order 4.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Accel, Step
from ..core.internal import State


def _advance(accel: Accel, q, delta):
    """q ⊕ δ: q + δ, or the configuration space's group step (module docstring)."""
    space = getattr(accel, "space", None)
    return q + delta if space is None else space.integrate(q, delta)


def euler_step(accel: Accel, state: State, t, dt) -> State:
    """Explicit Euler (order 1): q⁺ = q + h q̇,  q̇⁺ = q̇ + h a(q, q̇)."""
    q, qd = state
    return State(_advance(accel, q, dt * qd), qd + dt * accel(q, qd, t))


def semi_implicit_euler_step(accel: Accel, state: State, t, dt) -> State:
    """Semi-implicit (symplectic) Euler (order 1): q̇⁺ = q̇ + h a(q, q̇),  q⁺ = q + h q̇⁺."""
    q, qd = state
    qd_new = qd + dt * accel(q, qd, t)
    return State(_advance(accel, q, dt * qd_new), qd_new)


def verlet_step(accel: Accel, state: State, t, dt, *, iterations: int = 2) -> State:
    """Velocity Verlet (order 2; symplectic when a depends on q only).

        q̇½ = q̇ + ½h a(q, q̇),   q⁺ = q + h q̇½,   q̇⁺ = q̇½ + ½h a(q⁺, q̇⁺)

    The last, implicit half-kick is solved by ``iterations`` fixed-point
    passes starting from q̇½ (exact in one pass when a does not depend on q̇;
    two keep second order with damping, Coriolis terms or feedback).
    """
    q, qd = state
    half = 0.5 * dt
    qd_half = qd + half * accel(q, qd, t)
    q_new = _advance(accel, q, dt * qd_half)
    qd_new = qd_half
    for _ in range(iterations):
        qd_new = qd_half + half * accel(q_new, qd_new, t + dt)
    return State(q_new, qd_new)


def rk4_step(accel: Accel, state: State, t, dt) -> State:
    """Classical Runge–Kutta of order 4 on x = (q, q̇).

        k₁ = f(x),  k₂ = f(x + ½h k₁),  k₃ = f(x + ½h k₂),  k₄ = f(x + h k₃)
        x⁺ = x + h/6 (k₁ + 2k₂ + 2k₃ + k₄)

    A vector field marked ``accel.compile_once = True`` (:func:`rbx.sim.make_accel`
    marks those of systems with their own forward-dynamics route, such as a robot's
    recursive algorithms) runs its four stages as one ``lax.scan``: the same
    operations in the same order, with the field compiled once instead of four
    times (the UR5's batched RK4 step: 3.6× faster to compile, as fast to run).
    A cheap field stays inline, where XLA fuses the whole step into one kernel
    (a stage loop runs the 2R arm's step 6× slower).
    """
    space = getattr(accel, "space", None)
    if space is not None or getattr(accel, "compile_once", False):
        return _rk4_stage_loop(accel, state, t, dt, space)
    q, qd = state
    h2 = 0.5 * dt
    k1q, k1v = qd, accel(q, qd, t)
    k2q, k2v = qd + h2 * k1v, accel(q + h2 * k1q, qd + h2 * k1v, t + h2)
    k3q, k3v = qd + h2 * k2v, accel(q + h2 * k2q, qd + h2 * k2v, t + h2)
    k4q, k4v = qd + dt * k3v, accel(q + dt * k3q, qd + dt * k3v, t + dt)
    s = dt / 6.0
    return State(
        q + s * (k1q + 2 * k2q + 2 * k3q + k4q),
        qd + s * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


def _rk4_stage_loop(accel: Accel, state: State, t, dt, space=None) -> State:
    """:func:`rk4_step` with stage i = 0…3 evaluated at x + c_i h k_{i−1}, c = (0, ½, ½, 1),
    and accumulated with weights w = (1, 2, 2, 1), in one ``lax.scan``.

    On a configuration manifold (``space``) the stages run in the chart at q₀: on (δ, v)
    with q = q₀ ⊕ δ, δ(0) = 0 and δ̇ = J_r(δ)⁻¹ v, then q⁺ = q₀ ⊕ δ⁺ (flat: ⊕ is +, δ̇ = v).
    """
    q, qd = state
    integrate = (lambda q, d: q + d) if space is None else space.integrate
    rate = (lambda d, v: v) if space is None else space.chart_rate
    dtype = jnp.result_type(q, qd, dt)
    c = jnp.asarray([0.0, 0.5, 0.5, 1.0], dtype)
    w = jnp.asarray([1.0, 2.0, 2.0, 1.0], dtype)
    t = jnp.asarray(t, jnp.result_type(t, dt))

    def stage(carry, cw):
        kd, kv, sd, sv = carry
        ci, wi = cw
        hc = ci * dt
        di, vi = hc * kd, qd + hc * kv
        kd, kv = rate(di, vi), accel(integrate(q, di), vi, t + hc)
        return (kd, kv, sd + wi * kd, sv + wi * kv), None

    zd, zv = jnp.zeros_like(qd), jnp.zeros_like(qd)
    (_, _, sd, sv), _ = jax.lax.scan(stage, (zd, zv, zd, zv), (c, w))
    s = dt / 6.0
    return State(integrate(q, s * sd), qd + s * sv)


class Integrator(NamedTuple):
    """A fixed-step integrator: its step and what it guarantees.

    Calling an ``Integrator`` calls its step.

    Attributes:
        step: ``step(accel, state, t, dt) -> State``.
        order: global order p of accuracy (error O(hᵖ) over a fixed time).
        symplectic: preserves the symplectic form when the acceleration
            depends on q only (no damping, friction or velocity feedback);
            then the energy error stays bounded instead of drifting.
    """

    step: Step
    order: int
    symplectic: bool

    def __call__(self, accel: Accel, state: State, t, dt) -> State:
        return self.step(accel, state, t, dt)


INTEGRATORS: dict[str, Integrator] = {
    "euler": Integrator(euler_step, order=1, symplectic=False),
    "semi_implicit_euler": Integrator(semi_implicit_euler_step, order=1, symplectic=True),
    "verlet": Integrator(verlet_step, order=2, symplectic=True),
    "rk4": Integrator(rk4_step, order=4, symplectic=False),
}
"""Integrator name → :class:`Integrator`."""


def integrator(method: str) -> Integrator:
    """The :class:`Integrator` called ``method``; a clear error for an unknown name."""
    try:
        return INTEGRATORS[method]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown integrator method={method!r}; allowed: {sorted(INTEGRATORS)}"
        ) from None
