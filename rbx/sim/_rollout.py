"""Fixed-step integrators for q̈ = f(q, q̇, t) and rollouts in ``lax.scan``.

Every integrator has the signature ``step(accel, state, t, dt) -> State`` where
``accel(q, qd, t) -> qdd``; :func:`rollout` and :func:`simulate` build
``accel`` from a :class:`~rbx.System`, its params and an optional controller.

A controller is a pure function ``controller(params, state, t) -> tau``
(``params`` are the system's params), evaluated inside the vector field at
every stage (continuous-time feedback). Pass gains as a
``jax.tree_util.Partial`` so they are traced rather than baked in.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._dynamics import forward_dynamics
from ..core._system import System
from ..core._types import Accel, Array, PyTree, State


def euler_step(accel: Accel, state: State, t, dt) -> State:
    """Explicit Euler (order 1): q⁺ = q + h q̇,  q̇⁺ = q̇ + h a(q, q̇)."""
    q, qd = state
    return State(q + dt * qd, qd + dt * accel(q, qd, t))


def semi_implicit_euler_step(accel: Accel, state: State, t, dt) -> State:
    """Semi-implicit (symplectic) Euler (order 1): q̇⁺ = q̇ + h a(q, q̇),  q⁺ = q + h q̇⁺."""
    q, qd = state
    qd_new = qd + dt * accel(q, qd, t)
    return State(q + dt * qd_new, qd_new)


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
    q_new = q + dt * qd_half
    qd_new = qd_half
    for _ in range(iterations):
        qd_new = qd_half + half * accel(q_new, qd_new, t + dt)
    return State(q_new, qd_new)


def rk4_step(accel: Accel, state: State, t, dt) -> State:
    """Classical Runge–Kutta of order 4 on x = (q, q̇)."""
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


INTEGRATORS: dict[str, Callable] = {
    "euler": euler_step,
    "semi_implicit_euler": semi_implicit_euler_step,
    "verlet": verlet_step,
    "rk4": rk4_step,
}
"""Integrator name → step function."""

ORDERS: dict[str, int] = {"euler": 1, "semi_implicit_euler": 1, "verlet": 2, "rk4": 4}
"""Integrator name → theoretical global order of accuracy."""


class Trajectory(NamedTuple):
    """A saved rollout (every ``save_every``-th step, the initial state first).

    Attributes:
        t: times [s], shape ``(T,)``.
        q: coordinates, shape ``(T, n)``.
        qd: velocities, shape ``(T, n)``.
        tau: applied generalized force at the saved states, shape ``(T, n)``.
    """

    t: Array
    q: Array
    qd: Array
    tau: Array


def _zero_controller(params, state, t):
    del params, t
    return jnp.zeros_like(state.qd)


def make_accel(system: System, params: PyTree, controller=None) -> Accel:
    """Closed-loop vector field a(q, q̇, t) = FD(q, q̇, controller(params, (q, q̇), t))."""
    controller = _zero_controller if controller is None else controller

    def accel(q, qd, t):
        tau = controller(params, State(q, qd), t)
        return forward_dynamics(system, params, q, qd, tau)

    return accel


def _check_method(method: str):
    if method not in INTEGRATORS:
        raise ValueError(f"unknown integrator method={method!r}; allowed: {sorted(INTEGRATORS)}")
    return INTEGRATORS[method]


def _check_rollout_args(system, q0, qd0, *, dt, steps, method):
    """Validate the shared rollout arguments; return (q0, q̇0) as (n,) arrays of one dtype."""
    _check_method(method)
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    if not isinstance(dt, jax.core.Tracer) and not float(dt) > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    q0 = jnp.atleast_1d(jnp.asarray(q0))
    if not jnp.issubdtype(q0.dtype, jnp.floating):
        q0 = q0.astype(jnp.result_type(float))
    qd0 = jnp.atleast_1d(jnp.asarray(qd0, dtype=q0.dtype))
    if q0.shape != (system.n_q,) or qd0.shape != (system.n_q,):
        raise ValueError(
            f"q0 and qd0 must have shape ({system.n_q},) for {system.name}, "
            f"got {q0.shape} and {qd0.shape}"
        )
    return q0, qd0


def _as_pytree_controller(controller):
    if controller is None or isinstance(controller, jax.tree_util.Partial):
        return controller
    return jax.tree_util.Partial(controller)


@functools.partial(jax.jit, static_argnames=("system", "steps", "method", "save_every"))
def _rollout(system, params, q0, qd0, dt, t0, controller, *, steps, method, save_every):
    step = _check_method(method)
    ctrl = _zero_controller if controller is None else controller
    accel = make_accel(system, params, ctrl)
    dtype = jnp.result_type(q0)
    dt = jnp.asarray(dt, dtype)
    t0 = jnp.asarray(t0, dtype)

    def one(carry, _):
        state, t = carry
        return (step(accel, state, t, dt), t + dt), None

    def block(carry, _):
        carry, _ = jax.lax.scan(one, carry, None, length=save_every)
        state, t = carry
        return carry, (t, state.q, state.qd, ctrl(params, state, t))

    state0 = State(q0, qd0)
    _, (t, q, qd, tau) = jax.lax.scan(block, (state0, t0), None, length=steps // save_every)
    tau0 = ctrl(params, state0, t0)
    cat = lambda a, b: jnp.concatenate([a[None], b], axis=0)
    return Trajectory(cat(t0, t), cat(q0, q), cat(qd0, qd), cat(tau0, tau))


class FinalState(NamedTuple):
    """The end of a rollout that kept no trajectory.

    Attributes:
        t: final time t₀ + N h [s], shape ``()``.
        q: final coordinates, shape ``(n,)``.
        qd: final velocities, shape ``(n,)``.
        carry: the running reduction after the last state (``None`` without one).
    """

    t: Array
    q: Array
    qd: Array
    carry: PyTree


def _as_pytree_fn(fn):
    if fn is None or isinstance(fn, jax.tree_util.Partial):
        return fn
    return jax.tree_util.Partial(fn)


def rollout_final(system, params, q0, qd0, dt, t0, controller, reduce, init, *, steps, method):
    """Traceable core of :func:`simulate_final` (no checks; use inside jit/vmap)."""
    step = _check_method(method)
    ctrl = _zero_controller if controller is None else controller
    accel = make_accel(system, params, ctrl)
    dtype = jnp.result_type(q0)
    dt = jnp.asarray(dt, dtype)
    t0 = jnp.asarray(t0, dtype)
    state0 = State(q0, qd0)
    red0 = None if reduce is None else reduce(params, init, state0, t0)

    def one(c, _):
        state, t, red = c
        state = step(accel, state, t, dt)
        t = t + dt
        if reduce is not None:
            red = reduce(params, red, state, t)
        return (state, t, red), None

    (state, t, red), _ = jax.lax.scan(one, (state0, t0, red0), None, length=steps)
    return FinalState(t, state.q, state.qd, red)


_rollout_final = jax.jit(rollout_final, static_argnames=("system", "steps", "method"))


def simulate(
    system: System,
    params: PyTree,
    q0,
    qd0,
    *,
    dt: float,
    steps: int,
    controller=None,
    method: str = "rk4",
    save_every: int = 1,
    t0: float = 0.0,
) -> Trajectory:
    """Integrate the system from (q0, q̇0) with a fixed step inside ``lax.scan``.

    Args:
        system: the :class:`~rbx.System`.
        params: its params pytree.
        q0, qd0: initial state, shape ``(n,)`` (scalars are promoted to (1,)).
        dt: step h [s], > 0.
        steps: number of steps N ≥ 1.
        controller: ``controller(params, state, t) -> tau`` or ``None`` (τ = 0).
        method: one of :data:`INTEGRATORS` ("euler", "semi_implicit_euler",
            "verlet", "rk4").
        save_every: keep every k-th state (N must be divisible by k); use
            ``save_every=steps`` to keep only the initial and final states.
        t0: initial time [s].

    Returns:
        :class:`Trajectory` with ``steps // save_every + 1`` samples.
    """
    if not isinstance(save_every, int) or save_every < 1 or steps % save_every:
        raise ValueError(
            f"save_every must be a positive int dividing steps={steps}, got {save_every!r}"
        )
    q0, qd0 = _check_rollout_args(system, q0, qd0, dt=dt, steps=steps, method=method)
    return _rollout(
        system,
        params,
        q0,
        qd0,
        dt,
        t0,
        _as_pytree_controller(controller),
        steps=steps,
        method=method,
        save_every=save_every,
    )


def simulate_final(
    system: System,
    params: PyTree,
    q0,
    qd0,
    *,
    dt: float,
    steps: int,
    controller=None,
    method: str = "rk4",
    reduce=None,
    init=None,
    t0: float = 0.0,
) -> FinalState:
    """Integrate like :func:`simulate` but keep only the final state and a running reduction.

    Memory is O(1) in ``steps``: nothing per step is stored. A reduction

        c₀ = reduce(params, init, x₀, t₀),   c_{k+1} = reduce(params, c_k, x_{k+1}, t_{k+1})

    sees the initial state and every state after a step (N + 1 states), e.g.
    the largest energy drift ``max(c, |E(x) − E₀|)`` or the first time a set
    is entered. ``reduce(params, carry, state, t) -> carry`` must keep the
    carry's structure, shapes and dtypes; like the controller it is wrapped
    in ``jax.tree_util.Partial`` (define it once, not per call, to reuse the
    compiled rollout).

    Args:
        system, params, q0, qd0, dt, steps, controller, method, t0: as in
            :func:`simulate`.
        reduce: ``reduce(params, carry, state, t) -> carry`` or ``None``.
        init: the initial carry (a pytree of arrays), required with ``reduce``.

    Returns:
        :class:`FinalState` (t, q, qd of shape ``(n,)``, carry).
    """
    q0, qd0 = _check_rollout_args(system, q0, qd0, dt=dt, steps=steps, method=method)
    if reduce is not None and init is None:
        raise ValueError("simulate_final: reduce needs an init carry")
    if reduce is None:
        init = None
    return _rollout_final(
        system,
        params,
        q0,
        qd0,
        dt,
        t0,
        _as_pytree_controller(controller),
        _as_pytree_fn(reduce),
        init,
        steps=steps,
        method=method,
    )
