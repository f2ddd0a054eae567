"""Rollouts in ``lax.scan``: the closed-loop vector field, ``simulate`` and ``simulate_final``.

:func:`simulate` and :func:`simulate_final` build ``accel`` from a
:class:`~rbx.System`, its params and an optional controller and step it with
one of :data:`~rbx.sim.INTEGRATORS`.

A controller (:class:`~rbx.core.Controller`) is a pure function
``controller(params, state, t) -> tau`` (``params`` are the system's params),
evaluated inside the vector field at every stage (continuous-time feedback).
Pass gains as a ``jax.tree_util.Partial`` so they are traced rather than baked
in. Time is t_k = t₀ + k h, formed from the step count k and rounded once
(not accumulated step by step), so a float32 rollout of 10⁵ steps of 1 ms
ends at 100 s to the last bit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Accel, Array, Controller, PyTree, Reduction, as_tree_partial, eager_jit
from ..core.internal import State, System, forward_dynamics
from ._checks import check_initial_state, check_reduce, check_rollout, check_save_every
from ._integrators import INTEGRATORS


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


def _zero_controller(params, state, t):
    del params, t
    return jnp.zeros_like(state.qd)


def make_accel(system: System, params: PyTree, controller: Controller | None = None) -> Accel:
    """Closed-loop vector field a(q, q̇, t) = FD(q, q̇, controller(params, (q, q̇), t)).

    ``controller=None`` is τ = 0. The result satisfies :class:`~rbx.core.Accel`.
    """
    controller = _zero_controller if controller is None else controller

    def accel(q, qd, t):
        tau = controller(params, State(q, qd), t)
        return forward_dynamics(system, params, q, qd, tau)

    accel.compile_once = system.forward_dynamics is not None  # see rbx.sim.rk4_step
    accel.space = system.configuration_space  # q ⊕ h v on a manifold (rbx.sim._integrators)
    return accel


def split_step(dt, dtype):
    """h as a pair (h_hi, h_lo) of ``dtype`` numbers with h_hi + h_lo ≈ h to twice the precision.

    Computed on the host from a concrete ``dt`` (a Python or NumPy float, kept in
    float64 there); a traced ``dt`` gives (dt, 0).
    """
    if isinstance(dt, jax.core.Tracer):
        return jnp.asarray(dt, dtype), jnp.zeros((), dtype)
    h = np.float64(dt)
    hi = np.asarray(h, dtype)
    return hi, np.asarray(h - np.float64(hi), dtype)


def _veltkamp(a, dtype):
    c = jnp.asarray(_SPLITTER[jnp.dtype(dtype).itemsize], dtype) * a
    hi = c - (c - a)
    return hi, a - hi


_SPLITTER = {2: 2.0**6 + 1, 4: 2.0**12 + 1, 8: 2.0**27 + 1}


def _clock(t0, dt, dtype):
    """(h, t₀, t(k)) with t(k) = t₀ + k h for an int32 step count k, rounded once.

    k·h_hi is formed exactly (Dekker's two-product: its rounding error e is
    recovered with a Veltkamp split), then t(k) = t₀ + (k h_hi + (e + k h_lo)):
    no error accumulates over steps, and a float32 rollout of 10⁵ steps of
    1 ms ends at 100 s exactly.
    """
    hi, lo = dt if isinstance(dt, tuple) else (dt, 0.0)
    hi, lo = jnp.asarray(hi, dtype), jnp.asarray(lo, dtype)
    t0 = jnp.asarray(t0, dtype)
    hi1, hi2 = _veltkamp(hi, dtype)

    def clock(k):
        kf = k.astype(dtype)
        p = kf * hi
        k1, k2 = _veltkamp(kf, dtype)
        e = ((k1 * hi1 - p) + k1 * hi2 + k2 * hi1) + k2 * hi2
        return t0 + (p + (e + kf * lo))

    return hi + lo, t0, clock


def rollout_trajectory(system, params, q0, qd0, dt, t0, controller, *, steps, method, save_every):
    """Traceable core of :func:`simulate` (no checks; use inside jit/vmap).

    ``dt`` is h or the pair (h_hi, h_lo) of :func:`split_step`.
    """
    step = INTEGRATORS[method].step
    ctrl = _zero_controller if controller is None else controller
    accel = make_accel(system, params, ctrl)
    dt, t0, clock = _clock(t0, dt, jnp.result_type(q0))

    def one(carry, _):
        state, k = carry
        return (step(accel, state, clock(k), dt), k + 1), None

    def block(carry, _):
        carry, _ = jax.lax.scan(one, carry, None, length=save_every)
        state, k = carry
        t = clock(k)
        return carry, (t, state.q, state.qd, ctrl(params, state, t))

    state0 = State(q0, qd0)
    k0 = jnp.zeros((), jnp.int32)
    _, (t, q, qd, tau) = jax.lax.scan(block, (state0, k0), None, length=steps // save_every)
    tau0 = ctrl(params, state0, t0)
    cat = lambda a, b: jnp.concatenate([a[None], b], axis=0)
    return Trajectory(cat(t0, t), cat(q0, q), cat(qd0, qd), cat(tau0, tau))


_rollout_trajectory = eager_jit(
    rollout_trajectory, static_argnames=("steps", "method", "save_every")
)


def rollout_final(system, params, q0, qd0, dt, t0, controller, reduce, init, *, steps, method):
    """Traceable core of :func:`simulate_final` (no checks; use inside jit/vmap).

    ``dt`` is h or the pair (h_hi, h_lo) of :func:`split_step`.
    """
    step = INTEGRATORS[method].step
    ctrl = _zero_controller if controller is None else controller
    accel = make_accel(system, params, ctrl)
    dt, t0, clock = _clock(t0, dt, jnp.result_type(q0))
    state0 = State(q0, qd0)
    red0 = None if reduce is None else reduce(params, init, state0, t0)

    def one(c, _):
        state, k, red = c
        state = step(accel, state, clock(k), dt)
        k = k + 1
        if reduce is not None:
            red = reduce(params, red, state, clock(k))
        return (state, k, red), None

    k0 = jnp.zeros((), jnp.int32)
    (state, k, red), _ = jax.lax.scan(one, (state0, k0, red0), None, length=steps)
    return FinalState(clock(k), state.q, state.qd, red)


_rollout_final = eager_jit(rollout_final, static_argnames=("steps", "method"))


def simulate(
    system: System,
    params: PyTree,
    q0,
    qd0,
    *,
    dt: float,
    steps: int,
    controller: Controller | None = None,
    method: str = "rk4",
    save_every: int = 1,
    t0: float = 0.0,
) -> Trajectory:
    """Integrate the system from (q0, q̇0) with a fixed step inside ``lax.scan``.

    Args:
        system: the :class:`~rbx.System`.
        params: its params pytree.
        q0, qd0: initial state, shape ``(n,)`` (scalars are promoted to (1,));
            finite; integer arrays are cast to JAX's default float, q̇0 to
            q0's dtype (the rollout's dtype).
        dt: step h [s], finite and > 0.
        steps: number of steps N ≥ 1.
        controller: ``controller(params, state, t) -> tau`` or ``None`` (τ = 0).
        method: a name in :data:`~rbx.sim.INTEGRATORS` ("euler",
            "semi_implicit_euler", "verlet", "rk4").
        save_every: keep every k-th state (N must be divisible by k); use
            ``save_every=steps`` to keep only the initial and final states.
        t0: initial time [s]; sample k is at t₀ + k·save_every·h.

    Returns:
        :class:`Trajectory` with ``steps // save_every + 1`` samples.

    Raises:
        ValueError: naming the argument, for any value outside the ranges above.
    """
    _, steps = check_rollout(method=method, steps=steps, dt=dt, t0=t0)
    save_every = check_save_every(save_every, steps)
    q0, qd0 = check_initial_state(system, q0, qd0)
    return _rollout_trajectory(
        system,
        params,
        q0,
        qd0,
        split_step(dt, q0.dtype),
        t0,
        as_tree_partial(controller),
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
    controller: Controller | None = None,
    method: str = "rk4",
    reduce: Reduction | None = None,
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
    _, steps = check_rollout(method=method, steps=steps, dt=dt, t0=t0)
    init = check_reduce(reduce, init, "simulate_final")
    q0, qd0 = check_initial_state(system, q0, qd0)
    return _rollout_final(
        system,
        params,
        q0,
        qd0,
        split_step(dt, q0.dtype),
        t0,
        as_tree_partial(controller),
        as_tree_partial(reduce),
        init,
        steps=steps,
        method=method,
    )
