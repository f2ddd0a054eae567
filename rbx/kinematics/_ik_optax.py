"""Inverse kinematics by any optax optimiser on any differentiable cost.

:func:`ik_optax` runs a fixed number of steps, projected onto the joint limits after
each, and has no status: its derivative is that of those steps (unrolled), not of a
solution. :func:`position_posture_cost` is a cost for it.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core import descend
from ._ik import _clip, _fk_and_space_jacobian


def position_posture_cost(screws, M_home, target, *, q_rest, posture_weight=1e-3, point=None):
    """A cost for :func:`ik_optax`: c(q) = ‖p(q) − p*‖² + w ‖q − q_rest‖².

    Args:
        screws ``(n, 6)``, M_home ``(4, 4)``, target p* ``(3,)`` [m],
        q_rest: preferred posture ``(n,)``; posture_weight: w [m²/unit²];
        point: point in end-effector coordinates ``(3,)``.

    Returns:
        ``cost(q) -> scalar``.
    """

    def cost(q):
        T, _ = _fk_and_space_jacobian(jnp.asarray(screws, q.dtype), jnp.asarray(M_home, q.dtype), q)
        p = T[:3, 3] if point is None else T[:3, :3] @ jnp.asarray(point, q.dtype) + T[:3, 3]
        e = p - jnp.asarray(target, q.dtype)
        d = q - jnp.asarray(q_rest, q.dtype)
        return e @ e + posture_weight * (d @ d)

    return cost


def ik_optax(cost, q0, optimizer, *, steps=200, lower=None, upper=None):
    """Minimise a generic IK cost c(q) with an optax optimiser, projected onto the joint limits.

        u, s ← optimizer.update(∇c(q), s, q);  q ← clip(q + u, lower, upper)

    run for a fixed number of steps in one ``lax.scan`` (batch with ``vmap``).
    There is no convergence test and no status: read the cost history. Its
    derivative is that of the ``steps`` updates (differentiated through the
    scan), which equals the derivative of a minimiser only as far as the steps
    have converged to one.

    Args:
        cost: differentiable ``cost(q) -> scalar``, e.g. :func:`position_posture_cost`.
        q0: initial guess, shape ``(n,)``.
        optimizer: an ``optax.GradientTransformation`` (e.g. ``optax.adam(1e-2)``).
        steps: number of updates (static).
        lower, upper: joint limits ``(n,)`` or None.

    Returns:
        (q ``(n,)``, cost history ``(steps,)``).
    """
    q0 = jnp.asarray(q0)
    lo = None if lower is None else jnp.asarray(lower, q0.dtype)
    hi = None if upper is None else jnp.asarray(upper, q0.dtype)
    d = descend(cost, q0, optimizer, steps=steps, project=lambda q: _clip(q, lo, hi))
    return d.x, d.history
