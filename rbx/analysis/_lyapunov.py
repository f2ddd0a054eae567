"""Lyapunov candidates: their rate along the dynamics, and counterexamples to V̇ ≤ 0.

A candidate is any scalar function ``V(params, q, qd)``. Its rate along the
closed-loop vector field x' = (q̇, q̈(q, q̇, τ)) is one Jacobian-vector product,

    V̇(q, q̇) = ∂V/∂q · q̇ + ∂V/∂q̇ · q̈,

so no derivative is written by hand. :func:`find_lyapunov_counterexamples`
evaluates V̇ on a batch of states (e.g. a sweep's grid), keeps the states where
it is largest and refines them by projected gradient ascent on V̇ inside the
sampled box, returning those with V̇ > tol.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, PyTree
from ..core.internal import State, System, forward_dynamics

Candidate = Callable[[PyTree, Array, Array], Array]


def lyapunov_rate(
    system: System,
    params: PyTree,
    V: Candidate,
    q: Array,
    qd: Array,
    *,
    tau=None,
    controller=None,
    t=0.0,
) -> Array:
    """Rate of a candidate along the dynamics, V̇ = ∂V/∂q · q̇ + ∂V/∂q̇ · q̈ [units of V / s].

    q̈ is :func:`rbx.forward_dynamics` with the applied force ``tau`` (default
    zero) or ``controller(params, State(q, qd), t)``. For the pendulum's energy
    V = ½Jθ̇² + mgl(1 − cos θ) this is −bθ̇² (viscous damping b).

    Args:
        system: the :class:`~rbx.System`; params: its params.
        V: candidate ``V(params, q, qd) -> scalar``.
        q, qd: state, shape ``(n,)``.
        tau: applied generalized force, shape ``(n,)`` or scalar (optional).
        controller: ``controller(params, state, t) -> tau`` (optional; not with ``tau``).
        t: time [s] passed to the controller.

    Returns:
        V̇, a scalar.
    """
    if tau is not None and controller is not None:
        raise ValueError("lyapunov_rate: give tau or controller, not both")
    if controller is not None:
        tau = controller(params, State(q, qd), t)
    elif tau is None:
        tau = jnp.zeros_like(qd)
    qdd = forward_dynamics(system, params, q, qd, tau)
    _, vdot = jax.jvp(lambda q_, qd_: V(params, q_, qd_), (q, qd), (qd, qdd))
    return vdot


class Counterexamples(NamedTuple):
    """States where a candidate's rate is positive (V̇ > tol), largest V̇ first.

    Attributes:
        q, qd: refined counterexample states, shape ``(K, n)``.
        vdot: V̇ there, shape ``(K,)``.
        q_start, qd_start: the sampled states they were refined from, ``(K, n)``.
        vdot_start: V̇ at those samples, shape ``(K,)``.
        n_checked: number of states evaluated.
        n_positive_samples: how many of the samples already had V̇ > tol.
    """

    q: np.ndarray
    qd: np.ndarray
    vdot: np.ndarray
    q_start: np.ndarray
    qd_start: np.ndarray
    vdot_start: np.ndarray
    n_checked: int
    n_positive_samples: int


def find_lyapunov_counterexamples(
    system: System,
    params: PyTree,
    V: Candidate,
    q: Array,
    qd: Array,
    *,
    tol: float = 0.0,
    max_candidates: int = 256,
    ascent_steps: int = 100,
    learning_rate: float = 1e-2,
    q_bounds=None,
    qd_bounds=None,
    controller=None,
    tau=None,
) -> Counterexamples:
    """Search for states with V̇ > tol: sample, then refine by gradient ascent on V̇.

    1. V̇ is evaluated at every sampled state (vmap).
    2. The ``max_candidates`` samples with the largest V̇ (positive or not)
       are refined by ``ascent_steps`` of normalised gradient ascent,
       x ← clip(x + η·s ⊙ ∇V̇/‖s ⊙ ∇V̇‖∞), with s the box's half-widths and η
       the ``learning_rate``, clipped to the box (default: the samples'
       bounding box). The best iterate of each is kept, so refinement never
       lowers V̇.
    3. The refined states with V̇ > tol are returned, largest V̇ first.

    Args:
        system, params: the system and its params.
        V: candidate ``V(params, q, qd) -> scalar``.
        q, qd: sampled states, shape ``(B, n)``.
        tol: threshold; V̇ ≤ tol counts as satisfied (use a small positive
            value to ignore round-off where V̇ = 0, e.g. θ̇ = 0).
        max_candidates: how many samples to refine.
        ascent_steps: gradient-ascent iterations (0: no refinement).
        learning_rate: step η as a fraction of the box's half-width.
        q_bounds, qd_bounds: (lo, hi) per coordinate, shape ``(n, 2)``.
        controller, tau: as in :func:`lyapunov_rate`.

    Returns:
        :class:`Counterexamples` (empty arrays when V̇ ≤ tol everywhere found, and for
        an empty batch B = 0, with ``n_checked = 0``). Integer states are converted
        to the default float dtype.
    """
    q = jnp.asarray(q)
    qd = jnp.asarray(qd, q.dtype)
    n = system.n_q
    if q.ndim != 2 or q.shape[1] != n or qd.shape != q.shape:
        raise ValueError(f"q and qd must have shape (B, {n}), got {q.shape} and {qd.shape}")
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
        qd = qd.astype(q.dtype)
    if q.shape[0] == 0:
        empty = np.zeros((0, n), q.dtype)
        return Counterexamples(
            empty, empty, np.zeros(0, q.dtype), empty, empty, np.zeros(0, q.dtype), 0, 0
        )
    x = jnp.concatenate([q, qd], axis=1)

    def rate(x_):
        return lyapunov_rate(system, params, V, x_[:n], x_[n:], controller=controller, tau=tau)

    vdots = jax.jit(jax.vmap(rate))(x)
    k = int(min(max_candidates, x.shape[0]))
    order = jnp.argsort(-jnp.where(jnp.isnan(vdots), -jnp.inf, vdots))[:k]
    x0, v0 = x[order], vdots[order]

    def box(b, col):
        if b is None:
            return jnp.stack([jnp.min(col, axis=0), jnp.max(col, axis=0)], axis=-1)
        return jnp.broadcast_to(jnp.asarray(b, x.dtype), (n, 2))

    bounds = jnp.concatenate([box(q_bounds, q), box(qd_bounds, qd)])
    lo, hi = bounds[:, 0], bounds[:, 1]
    scale = jnp.maximum(0.5 * (hi - lo), jnp.finfo(x.dtype).eps)
    eta = jnp.asarray(learning_rate, x.dtype)

    def ascend(x_start, v_start):
        def body(carry, k):
            x_, best_x, best_v = carry
            v, g = jax.value_and_grad(rate)(x_)
            better = v > best_v
            best_x = jnp.where(better, x_, best_x)
            best_v = jnp.where(better, v, best_v)
            d = scale * g
            d = d / jnp.maximum(jnp.max(jnp.abs(d)), jnp.finfo(x.dtype).tiny)
            step = eta * (1.0 - 0.99 * k / max(ascent_steps - 1, 1))  # linear decay to η/100
            x_ = jnp.clip(x_ + step * scale * d, lo, hi)
            return (x_, best_x, best_v), None

        ks = jnp.arange(ascent_steps, dtype=x.dtype)
        (x_, best_x, best_v), _ = jax.lax.scan(body, (x_start, x_start, v_start), ks)
        v_last = rate(x_)
        better = v_last > best_v
        return jnp.where(better, x_, best_x), jnp.where(better, v_last, best_v)

    if ascent_steps > 0:
        xr, vr = jax.jit(jax.vmap(ascend))(x0, v0)
    else:
        xr, vr = x0, v0
    keep = np.asarray(vr > tol)
    xr, vr, x0n, v0n = (np.asarray(a)[keep] for a in (xr, vr, x0, v0))
    idx = np.argsort(-vr, kind="stable")
    xr, vr, x0n, v0n = xr[idx], vr[idx], x0n[idx], v0n[idx]
    return Counterexamples(
        q=xr[:, :n],
        qd=xr[:, n:],
        vdot=vr,
        q_start=x0n[:, :n],
        qd_start=x0n[:, n:],
        vdot_start=v0n,
        n_checked=int(x.shape[0]),
        n_positive_samples=int(np.sum(np.asarray(vdots) > tol)),
    )
