"""Discrete-time dynamics x_{k+1} = F(x_k, u_k) of an rbx system for trajectory optimisation.

x = (q, q̇) is flat, shape ``(2n,)``; the input u (shape ``(m,)``) acts
through an actuation matrix, τ = B_a u (B_a of shape ``(n, m)``; the
identity when every joint is driven, a column selector for underactuated
systems such as the acrobot). u is held constant over the step (zero-order
hold) and the step is ``substeps`` RK4 steps of rbx's forward dynamics
(:func:`rbx.sim.rk4_step`), so F is exactly the map ``rbx.simulate``
applies under a piecewise-constant input.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax.tree_util import Partial

from ..core import Array, PyTree
from ..core.internal import State, System, require_flat
from ..sim import make_accel, rk4_step


@dataclasses.dataclass(frozen=True)
class _RK4Map:
    """Hashable, static part of the discrete map (the system and the substep count)."""

    system: System
    substeps: int

    def __call__(self, params, actuation, dt, x, u):
        n = self.system.n_q
        tau = actuation @ u
        accel = make_accel(self.system, params, lambda p, x, t: tau)
        state = State(x[:n], x[n:])
        h = dt / self.substeps
        t = jnp.zeros((), x.dtype)
        for _ in range(self.substeps):
            state = rk4_step(accel, state, t, h)
        return jnp.concatenate([state.q, state.qd])


def rk4_dynamics(
    system: System, params: PyTree, *, dt, actuation=None, substeps: int = 1
) -> Partial:
    """The zero-order-hold RK4 map F(x, u) of ``system`` over one step h = ``dt``.

        x_{k+1} = F(x_k, u_k) = RK4^s(ẋ = (q̇, FD(q, q̇, B_a u_k)), h/s)

    Args:
        system: the :class:`~rbx.System` (n coordinates).
        params: its params pytree (traced: vmap over parameter samples works).
        dt: the step h [s] (traced).
        actuation: B_a, shape ``(n, m)`` (default the identity, m = n).
        substeps: s ≥ 1 RK4 steps per control step (static).

    Returns:
        ``F(x, u) -> x⁺`` as a :class:`~jax.tree_util.Partial` (shapes ``(2n,), (m,) -> (2n,)``).
    """
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive int, got {substeps!r}")
    require_flat(system, "rbx.control.rk4_dynamics")
    n = system.n_q
    B = jnp.eye(n) if actuation is None else jnp.asarray(actuation)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"actuation must have shape ({n}, m) for {system.name}, got {B.shape}")
    return Partial(_RK4Map(system, substeps), params, B, jnp.asarray(dt))


def open_loop_rollout(dynamics, x0: Array, U: Array) -> Array:
    """States X = (x_0, …, x_N) of x_{k+1} = F(x_k, u_k): ``(N+1, 2n)`` for U of ``(N, m)``."""

    def step(x, u):
        xn = dynamics(x, u)
        return xn, xn

    _, X = jax.lax.scan(step, x0, U)
    return jnp.concatenate([x0[None], X], axis=0)


def trajectory_cost(running_cost, terminal_cost, X: Array, U: Array) -> Array:
    """J = Σ_k ℓ(x_k, u_k) + ℓ_f(x_N) for X of ``(N+1, 2n)`` and U of ``(N, m)``."""
    return jnp.sum(jax.vmap(running_cost)(X[:-1], U)) + terminal_cost(X[-1])


@dataclasses.dataclass(frozen=True)
class _EnsembleMap:
    base: _RK4Map

    def __call__(self, params, actuation, dt, x, u):
        n2 = 2 * self.base.system.n_q
        X = x.reshape(-1, n2)
        size = X.shape[0]
        params = jax.tree.map(
            lambda a: jnp.broadcast_to(a, (size,)) if jnp.ndim(a) == 0 else a, params
        )
        step = lambda p, xi: self.base(p, actuation, dt, xi, u)
        return jax.vmap(step)(params, X).reshape(-1)


def ensemble_rk4_dynamics(
    system: System, params_batch: PyTree, *, dt, actuation=None, substeps: int = 1
) -> Partial:
    """One input driving M copies of the system, one per parameter sample.

        x = (x⁽¹⁾, …, x⁽ᴹ⁾) ∈ ℝ^{2nM},   x⁽ⁱ⁾_{k+1} = F(x⁽ⁱ⁾_k, u_k; θ⁽ⁱ⁾)

    ``params_batch`` is a params pytree whose varying leaves have a leading
    axis M; scalar leaves are shared by every copy.
    With :func:`ensemble_cost` this turns any solver of this package into
    robust (multi-model) trajectory optimisation: one open-loop input that is
    good on average over the samples.
    """
    F = rk4_dynamics(system, params_batch, dt=dt, actuation=actuation, substeps=substeps)
    return Partial(_EnsembleMap(F.func), *F.args)


def _ensemble_cost(cost, size, x, *rest):
    X = x.reshape(size, -1)
    return jnp.mean(jax.vmap(lambda xi: cost(xi, *rest))(X))


def ensemble_cost(cost, size: int) -> Partial:
    """ℓ_ens(x, ·) = (1/M) Σ_i ℓ(x⁽ⁱ⁾, ·) on the stacked state of :func:`ensemble_rk4_dynamics`.

    Works for running (``(x, u)``) and terminal (``(x)``) costs; ``size`` = M.
    """
    return Partial(functools.partial(_ensemble_cost, cost, int(size)))
