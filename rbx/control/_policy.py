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

Gains of any :class:`~jax.tree_util.Partial` controller (energy shaping, LQR,
their switch) train the same way: :func:`rollout_cost` is the closed-loop cost
of ``make_controller(g)``, :func:`train_gains` descends it in log g (the gains
stay positive and Adam's steps are relative), and :func:`horizon_diagnostic`
reports, per horizon T, the loss, ‖∂L_T/∂g‖ and σ(T), λ(T) of the closed loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.tree_util import Partial

from ..core import Array, descend
from ..core.internal import State
from ..sim import make_accel, rk4_step
from ..sim.internal import simulate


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


def train_policy(
    loss, theta0, *, steps: int, learning_rate: float, clip_norm: float, keep_best=False
):
    """Minimise ``loss(θ)`` by optax: clip_by_global_norm(clip_norm) then Adam(learning_rate).

    The gradient norms are recorded before clipping (what the diagnostic wants to see).
    ``keep_best``: return the θ of the lowest finite loss evaluated, min_i L(θ_i) over
    every iterate (the last one, after the final step, included), instead of the last
    iterate (for a loss that is not monotone along the iterates); a step to a
    non-finite θ or loss is undone (:func:`rbx.core.descend`).
    """
    import optax  # imported where used: `import rbx` stays light

    opt = optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(learning_rate))
    d = descend(loss, theta0, opt, steps=steps, keep_best=keep_best)
    return Training(d.x, d.history, d.gradient_norms)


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
        accel = make_accel(system, params, controller)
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


def _check_x0(system, x0) -> Array:
    x0 = jnp.asarray(x0)
    if x0.ndim not in (1, 2) or x0.shape[-1] != 2 * system.n_q:
        raise ValueError(
            f"x0 must have shape (2n,) or (B, 2n) with 2n = {2 * system.n_q}, got {x0.shape}"
        )
    return x0


def _check_steps(dt, steps):
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    if isinstance(dt, int | float) and not dt > 0:
        raise ValueError(f"dt must be > 0 [s], got {dt!r}")


def _stage_costs(system, params, controller, x0, dt, steps, running_cost, terminal_cost):
    """Per-step costs ℓ(x_k, τ_k) h, shape ``(N,)``, and ℓ_f(x_k) at every sample ``(N+1,)``."""
    n = system.n_q
    tr = simulate(system, params, x0[:n], x0[n:], dt=dt, steps=steps, controller=controller)
    X = jnp.concatenate([tr.q, tr.qd], axis=-1)
    run = dt * jax.vmap(running_cost)(X[:-1], tr.tau[:-1])
    if terminal_cost is None:
        term = jnp.zeros(X.shape[0], X.dtype)
    else:
        term = jax.vmap(terminal_cost)(X)
    return run, term


def rollout_cost(
    system, params, controller, x0: Array, *, dt, steps: int, running_cost, terminal_cost=None
) -> Array:
    """Closed-loop cost L = h Σ_{k<N} ℓ(x_k, τ_k) + ℓ_f(x_N) of an RK4 rollout of ``simulate``.

    Args:
        system, params: the simulated :class:`~rbx.System` and its params.
        controller: ``controller(params, state, t) -> τ`` (a Partial: its gains traced).
        x0: initial state (q, q̇), shape ``(2n,)``, or a batch ``(B, 2n)`` (L is then the mean).
        dt: RK4 step h [s]; steps: N (static).
        running_cost: the rate ``ℓ(x, τ)`` [cost/s] on x = (q, q̇) flat and the applied τ
            (e.g. :func:`quadratic_cost` with R on τ); terminal_cost: ``ℓ_f(x)`` or ``None``.

    Returns:
        L, a scalar, differentiable in the controller's leaves.
    """
    x0 = _check_x0(system, x0)
    _check_steps(dt, steps)

    def one(x):
        run, term = _stage_costs(
            system, params, controller, x, dt, steps, running_cost, terminal_cost
        )
        return jnp.sum(run) + term[-1]

    return jnp.mean(jax.vmap(one)(x0)) if x0.ndim == 2 else one(x0)


def train_gains(
    cost, make_controller, gains0, *, steps: int, learning_rate: float, clip_norm: float
) -> Training:
    """Minimise ``cost(make_controller(g))`` over positive gains g by clipped Adam on log g.

        g = exp(φ),   φ ← φ − Adam(clip_{‖·‖ ≤ c}(∂L/∂φ)),   ∂L/∂φ = g ⊙ ∂L/∂g

    A switched or saturated controller makes L piecewise smooth with small jumps
    (where the step of a switch changes), so the iterates' loss is not monotone:
    the gains returned are those of the lowest loss seen, min_i L(g_i).

    Args:
        cost: ``cost(controller) -> scalar``, e.g. ``lambda c: rollout_cost(..., c, ...)``.
        make_controller: ``g -> controller`` for a pytree g of positive gains (any
            :class:`~jax.tree_util.Partial` controller with those gains as leaves).
        gains0: the initial gains (every leaf > 0).
        steps, learning_rate, clip_norm: as in :func:`train_policy` (the learning rate
            is per unit of log g: 0.05 changes a gain by about 5 % per step).

    Returns:
        :class:`Training`: ``theta`` the best gains (in their units), ``loss`` the loss
        L(g_i) at each step's gains ``(steps,)`` and ``gradient_norm`` the unclipped
        ‖∂L/∂φ‖ there ``(steps,)``.
    """
    leaves = [x for x in jax.tree.leaves(gains0) if not isinstance(x, jax.core.Tracer)]
    if not jax.tree.leaves(gains0) or not all(bool(jnp.all(jnp.asarray(x) > 0)) for x in leaves):
        raise ValueError("gains0: every gain must be > 0 (they are trained as log g)")
    phi0 = jax.tree.map(lambda g: jnp.log(jnp.asarray(g, float)), gains0)
    out = train_policy(
        lambda phi: cost(make_controller(jax.tree.map(jnp.exp, phi))),
        phi0,
        steps=steps,
        learning_rate=learning_rate,
        clip_norm=clip_norm,
        keep_best=True,
    )
    return out._replace(theta=jax.tree.map(jnp.exp, out.theta))


class HorizonDiagnostic(NamedTuple):
    """Loss, gradient and closed-loop growth of the truncated rollout, one entry per horizon.

    Attributes:
        horizon: T [s], shape ``(H,)``.
        loss: L_T = h Σ_{t_k<T} ℓ_k + ℓ_f(x(T)), shape ``(H,)`` (mean over the batch).
        gradient_norm: ‖∂L_T/∂g‖₂ over every leaf of g, shape ``(H,)``.
        sigma: ‖∂x(T)/∂x(0)‖₂, the largest over the batch, shape ``(H,)``.
        ftle: log σ / T [1/s], shape ``(H,)``.
    """

    horizon: Array
    loss: Array
    gradient_norm: Array
    sigma: Array
    ftle: Array


def horizon_diagnostic(
    system,
    params,
    make_controller,
    gains,
    x0: Array,
    *,
    dt,
    horizon_steps,
    running_cost,
    terminal_cost=None,
) -> HorizonDiagnostic:
    """Does the gradient explode with the horizon? L_T, ‖∂L_T/∂g‖ and σ(T) for several T.

    One rollout of max(``horizon_steps``) steps gives every truncated loss
    L_{N_i} (running terms past N_i dropped, ℓ_f at x_{N_i}); their gradients come
    from one forward-mode pass (``jax.jacfwd``: one tangent per gain, few gains and
    many horizons; reverse mode per horizon compiled 25× slower), and σ, λ come
    from :func:`gradient_growth` along the same closed loop. A λ > 0 with σ(T)
    ≳ 1e3 says the horizon is too long for plain backpropagation: shorten it,
    or use multiple shooting with segments of ~1/λ s.

    Args:
        system, params, x0, dt, running_cost, terminal_cost: as in :func:`rollout_cost`.
        make_controller, gains: the controller ``make_controller(gains)``.
        horizon_steps: the N_i, increasing positive ints (static), T_i = N_i h.
    """
    x0 = _check_x0(system, x0)
    Ns = tuple(int(k) for k in horizon_steps)
    if not Ns or min(Ns) < 1 or any(b <= a for a, b in zip(Ns, Ns[1:], strict=False)):
        raise ValueError(f"horizon_steps must be increasing positive ints, got {horizon_steps!r}")
    _check_steps(dt, Ns[-1])
    batch = x0 if x0.ndim == 2 else x0[None]
    idx = jnp.asarray(Ns)

    def losses(g):
        ctrl = make_controller(g)

        def one(x):
            run, term = _stage_costs(
                system, params, ctrl, x, dt, Ns[-1], running_cost, terminal_cost
            )
            csum = jnp.concatenate([jnp.zeros(1, run.dtype), jnp.cumsum(run)])
            return csum[idx] + term[idx]

        return jnp.mean(jax.vmap(one)(batch), axis=0)

    # few gains, many horizons: forward mode; the losses come with it (one rollout)
    jac, value = jax.jacfwd(lambda g: (lambda v: (v, v))(losses(g)), has_aux=True)(gains)
    sq = sum(jnp.sum(j.reshape(len(Ns), -1) ** 2, axis=1) for j in jax.tree.leaves(jac))
    ctrl = make_controller(gains)
    growth = jax.vmap(
        lambda x: gradient_growth(system, params, ctrl, x, dt=dt, steps=Ns[-1]).sigma
    )(batch)
    sigma = jnp.max(growth[:, idx - 1], axis=0)
    T = jnp.asarray(dt, value.dtype) * idx
    return HorizonDiagnostic(T, value, jnp.sqrt(sq), sigma, jnp.log(sigma) / T)
