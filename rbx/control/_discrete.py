"""Discrete-time dynamics x_{k+1} = F(x_k, u_k) of an rbx system for trajectory optimisation.

x = (q, q̇), shape ``(n_q + n_v,)`` (``(2n,)`` on a flat space); the input u (shape
``(m,)``) acts through an actuation matrix, τ = B_a u (B_a of shape ``(n_v, m)``; the
identity when every joint is driven, a column selector for underactuated
systems such as the acrobot). u is held constant over the step (zero-order
hold) and the step is ``substeps`` RK4 steps of rbx's forward dynamics
(:func:`rbx.sim.rk4_step`), so F is exactly the map ``rbx.simulate``
applies under a piecewise-constant input.

When q lives on a manifold (a floating base), so does x: its :class:`StateSpace`
moves it along a tangent vector δx = (δq, δv) ∈ ℝ^{2 n_v},

    x ⊕ δx = (q ⊕ δq, v + δv),    x₁ ⊖ x₀ = (q₁ ⊖ q₀, v₁ − v₀),

and the solvers of this package linearise F and the costs in these local coordinates
(x + δx and x₁ − x₀ on a flat space).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax.tree_util import Partial

from ..core import Array, ConfigurationSpace, PyTree
from ..core.internal import State, System, require_flat
from ..sim import make_accel, rk4_step


@dataclasses.dataclass(frozen=True)
class StateSpace:
    """The state x = (q, v) of a system, ``(n_q + n_v,)``, and its local coordinates
    δx ∈ ℝ^{2 n_v} (static, hashable).

    Attributes:
        n_q, n_v: entries of q and of v.
        configuration: where q lives (``None``: ℝ^{n_q}, then n_q = n_v).
    """

    n_q: int
    n_v: int
    configuration: ConfigurationSpace | None = None

    @property
    def n_x(self) -> int:
        """Entries of a state x."""
        return self.n_q + self.n_v

    @property
    def n_dx(self) -> int:
        """Entries of a tangent vector δx (the state manifold's dimension)."""
        return 2 * self.n_v

    def integrate(self, x: Array, dx: Array) -> Array:
        """x ⊕ δx = (q ⊕ δq, v + δv), ``(n_x,), (n_dx,) -> (n_x,)``."""
        if self.configuration is None:
            return x + dx
        q = self.configuration.integrate(x[: self.n_q], dx[: self.n_v])
        return jnp.concatenate([q, x[self.n_q :] + dx[self.n_v :]])

    def difference(self, x0: Array, x1: Array) -> Array:
        """x₁ ⊖ x₀ = (q₁ ⊖ q₀, v₁ − v₀), ``(n_x,), (n_x,) -> (n_dx,)``."""
        if self.configuration is None:
            return x1 - x0
        dq = self.configuration.difference(x0[: self.n_q], x1[: self.n_q])
        return jnp.concatenate([dq, x1[self.n_q :] - x0[self.n_q :]])


def state_space(system: System) -> StateSpace:
    """The :class:`StateSpace` of ``system``'s states x = (q, v)."""
    return StateSpace(system.n_q, system.n_v, system.configuration_space)


def dynamics_state_space(dynamics) -> StateSpace | None:
    """The state space of a map from :func:`rk4_dynamics` (``None`` for any other
    callable: its state is taken as a flat vector)."""
    return getattr(getattr(dynamics, "func", None), "state_space", None)


@dataclasses.dataclass(frozen=True)
class _RK4Map:
    """Hashable, static part of the discrete map (the system and the substep count)."""

    system: System
    substeps: int

    @property
    def state_space(self) -> StateSpace:
        return state_space(self.system)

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
        system: the :class:`~rbx.System` (n_q coordinates, n_v velocities; n each on a
            flat space).
        params: its params pytree (traced: vmap over parameter samples works).
        dt: the step h [s] (traced).
        actuation: B_a, shape ``(n_v, m)`` (default the identity, m = n_v).
        substeps: s ≥ 1 RK4 steps per control step (static); on a manifold each is a
            Runge–Kutta–Munthe-Kaas step on the group (:mod:`rbx.sim`).

    Returns:
        ``F(x, u) -> x⁺`` as a :class:`~jax.tree_util.Partial` (shapes
        ``(n_q + n_v,), (m,) -> (n_q + n_v,)``); ``F.func.state_space`` is the
        :class:`StateSpace` the solvers linearise in.
    """
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive int, got {substeps!r}")
    n = system.n_v
    B = jnp.eye(n) if actuation is None else jnp.asarray(actuation)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"actuation must have shape ({n}, m) for {system.name}, got {B.shape}")
    return Partial(_RK4Map(system, substeps), params, B, jnp.asarray(dt))


def open_loop_rollout(dynamics, x0: Array, U: Array) -> Array:
    """States X = (x_0, …, x_N) of x_{k+1} = F(x_k, u_k): ``(N+1, n_x)`` for U of ``(N, m)``."""

    def step(x, u):
        xn = dynamics(x, u)
        return xn, xn

    _, X = jax.lax.scan(step, x0, U)
    return jnp.concatenate([x0[None], X], axis=0)


def trajectory_cost(running_cost, terminal_cost, X: Array, U: Array) -> Array:
    """J = Σ_k ℓ(x_k, u_k) + ℓ_f(x_N) for X of ``(N+1, n_x)`` and U of ``(N, m)``."""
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
    require_flat(system, "rbx.control.ensemble_rk4_dynamics")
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
