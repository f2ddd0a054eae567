"""Policies trained through the simulator, and the diagnostic of exploding gradients.

A parametric controller u = π_θ(x) inside ``rbx.simulate`` makes the rollout
cost L(θ) = Σ_k ℓ(x_k, π_θ(x_k)) h + ℓ_f(x_N) differentiable in θ by
backpropagation through the RK4 scan. :func:`train_policy` descends it with
optax (global-norm gradient clipping, then Adam).

Over long horizons ∂L/∂θ contains the products ∂x_N/∂x_k of the rollout's
Jacobians, which grow like e^{λ (N−k) h} for a chaotic or unstable closed
loop. :func:`gradient_growth` measures that growth: the largest singular
value σ(t) of ∂x(t)/∂x(0) and the finite-time Lyapunov exponent
λ(t) = log σ(t) / t. When σ over the horizon is large (say > 1e3) the
gradient is dominated by a few directions and by round-off: use a shorter
horizon, or multiple shooting (restart the rollout from free states every
~1/λ seconds and penalise the gaps).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax.tree_util import Partial

from ..core._dynamics import forward_dynamics
from ..core._types import Array, State
from ..sim._integrators import rk4_step


def mlp_init(key: Array, sizes: tuple[int, ...], *, dtype=jnp.float32) -> list:
    """Weights [(W₁, b₁), …] of an MLP with layer sizes ``sizes`` (Glorot-uniform W, zero b)."""
    keys = jax.random.split(key, len(sizes) - 1)
    out = []
    for k, (a, b) in zip(keys, zip(sizes[:-1], sizes[1:], strict=True), strict=True):
        lim = jnp.sqrt(6.0 / (a + b))
        out.append((jax.random.uniform(k, (b, a), dtype, -lim, lim), jnp.zeros(b, dtype)))
    return out


def mlp_apply(weights: list, z: Array) -> Array:
    """y = W_L tanh(… tanh(W₁ z + b₁) …) + b_L."""
    for W, b in weights[:-1]:
        z = jnp.tanh(W @ z + b)
    W, b = weights[-1]
    return W @ z + b


def _mlp_policy(weights, torque_limit, params, state: State, t):
    del params, t
    z = jnp.concatenate([jnp.cos(state.q), jnp.sin(state.q), state.qd])
    return torque_limit * jnp.tanh(mlp_apply(weights, z))


def mlp_controller(weights: list, *, torque_limit) -> Partial:
    """Controller τ = u_max tanh(MLP(cos q, sin q, q̇)) (fully actuated; |τ_i| < u_max).

    Features are periodic in q, so the policy is well defined on the circle.
    """
    return Partial(_mlp_policy, weights, jnp.asarray(torque_limit))


class Training(NamedTuple):
    """Result of :func:`train_policy`: final θ, losses ``(steps,)``, gradient norms ``(steps,)``."""

    theta: object
    loss: Array
    gradient_norm: Array


def train_policy(loss, theta0, *, steps: int, learning_rate: float, clip_norm: float):
    """Minimise ``loss(θ)`` by optax: clip_by_global_norm(clip_norm) then Adam(learning_rate).

    The gradient norms are recorded before clipping (what the diagnostic wants to see).
    """
    opt = optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(learning_rate))
    vg = jax.value_and_grad(loss)

    def step(carry, _):
        theta, state = carry
        value, grad = vg(theta)
        updates, state = opt.update(grad, state, theta)
        return (optax.apply_updates(theta, updates), state), (value, optax.tree.norm(grad))

    (theta, _), (losses, norms) = jax.lax.scan(step, (theta0, opt.init(theta0)), None, steps)
    return Training(theta, losses, norms)


class GradientGrowth(NamedTuple):
    """σ(t_k) = ‖∂x(t_k)/∂x(0)‖₂ and the finite-time Lyapunov exponent log σ / t_k.

    Attributes:
        t: times [s], shape ``(K,)`` (t₀ excluded).
        sigma: largest singular values, shape ``(K,)``.
        ftle: log σ / t [1/s], shape ``(K,)``.
    """

    t: Array
    sigma: Array
    ftle: Array


def gradient_growth(system, params, controller, x0: Array, *, dt, steps: int) -> GradientGrowth:
    """Growth of ∂x(t)/∂x(0) along the closed-loop RK4 rollout (forward-mode tangents).

    The tangent map is propagated with the state (``jax.jvp`` of each step,
    one tangent per state direction), so the cost is 2n rollouts, not a
    Jacobian per time.
    """
    n = system.n_q
    dt = jnp.asarray(dt, x0.dtype)

    def step(x, k):
        t = k * dt
        accel = lambda q, qd, t_: forward_dynamics(
            system, params, q, qd, controller(params, State(q, qd), t_)
        )
        s = rk4_step(accel, State(x[:n], x[n:]), t, dt)
        return jnp.concatenate([s.q, s.qd])

    def body(carry, k):
        x, T = carry
        x_new, T_new = jax.vmap(lambda v: jax.jvp(lambda y: step(y, k), (x,), (v,)), 1, (None, 1))(
            T
        )
        return (x_new, T_new), jnp.linalg.norm(T_new, 2)

    eye = jnp.eye(2 * n, dtype=x0.dtype)
    _, sigma = jax.lax.scan(body, (x0, eye), jnp.arange(steps))
    t = dt * jnp.arange(1, steps + 1, dtype=x0.dtype)
    return GradientGrowth(t, sigma, jnp.log(sigma) / t)
