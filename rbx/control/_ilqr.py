"""iLQR and DDP with box input limits (control-limited DDP), in ``lax`` loops.

Problem: min_U J = Σ_{k<N} ℓ(x_k, u_k) + ℓ_f(x_N),  x_{k+1} = F(x_k, u_k),
lo_k ≤ u_k ≤ hi_k, with F e.g. :func:`rbx.control.rk4_dynamics`.

Backward pass (Tassa, Mansard & Todorov 2014), from V_x = ∂ℓ_f, V_xx = ∂²ℓ_f:

    Q_x  = ℓ_x + F_xᵀ V_x'                Q_u  = ℓ_u + F_uᵀ V_x'
    Q_xx = ℓ_xx + F_xᵀ V_xx' F_x          Q_uu = ℓ_uu + F_uᵀ V_xx' F_u
    Q_ux = ℓ_ux + F_uᵀ V_xx' F_x          (+ V_x'·F_xx, V_x'·F_uu, V_x'·F_ux for DDP)

The step solves the box QP min ½ δuᵀ Q̃_uu δu + Q_uᵀ δu, lo − ū ≤ δu ≤ hi − ū
by projected Newton (:func:`box_qp`, warm-started from the last iteration's
step); the gain is K = −Q̃_uu,FF⁻¹ Q̃_ux,F on the free rows and 0 on the
clamped ones, and

    V_x  = Q_x + Kᵀ Q̂_uu k + Kᵀ Q_u + Q_uxᵀ k
    V_xx = Q_xx + Kᵀ Q̂_uu K + Kᵀ Q_ux + Q_uxᵀ K,   ΔV₂ = Σ ½ kᵀ Q̂_uu k.

Regularisation, iLQR: Q̃ = Q + μ F_uᵀ F_(u,x) (μ added to V_xx'), Q̂_uu = Q_uu
(Tassa, Erez & Todorov 2012). DDP: Levenberg on the inputs, Q̃_uu = Q̂_uu =
Q_uu + μ I, Q̃_ux = Q_ux. With the regularised Q_uu also in the value update
the backward pass is the (projected) Newton step of J(U) + ½ μ ‖U − Ū‖², so
every stage's Q̃_uu is positive definite exactly when ∇²J + μI is (the
Q̃_uu are the pivots of its block factorisation), the step is then a descent
direction and the expected decrease −(ΔV₁ + ΔV₂) ≥ 0. The iLQR form would be
neither with DDP's indefinite Q_uu (K from Q̃, V_xx propagated with the
indefinite Q_uu; docs/trajectory_optimisation.md has the measurements);
Gauss–Newton's Q_uu is positive semidefinite and does not need it.

Why the box QP and not clamping: clamping the unconstrained step after the
fact (or squashing u through tanh) leaves the feedback gain acting along
saturated directions, so the line search sees a model that the clipped
rollout cannot follow and convergence stalls at the limits; the QP zeroes
the gains of the clamped inputs, which makes the quadratic model of the
backward pass the model of the constrained problem.

Forward pass: u_k = clip(ū_k + α k_k + K_k (x_k − x̄_k), lo_k, hi_k),
α ∈ {1, ½, ¼, …}, accepted when the actual decrease is ≥ c · the expected
one, −(α ΔV₁ + α² ΔV₂). A rejected iteration keeps (X, U), so the next one
reuses its derivatives (F_x, F_u, ℓ's) and only repeats the backward pass
with the larger μ. Regularisation schedule of Tassa, Erez & Todorov
2012 (μ multiplied by a growing factor on failure, shrunk on success, 0
below μ_min). DDP differs by the second-order dynamics terms, obtained as
the Hessian of (x, u) ↦ V_x'·F(x, u) by autodiff, and by the regularisation.

States on a manifold (a floating base, :class:`rbx.control.StateSpace`): every
derivative is taken in the local coordinates of the nominal trajectory,

    F_x, F_u = ∂/∂(δ, u) [F(x̄_k ⊕ δ, u) ⊖ x̄_{k+1}],   ℓ_x, ℓ_xx, … of δ ↦ ℓ(x̄_k ⊕ δ, u)

at δ = 0, u = ū_k, and the forward pass feeds back K_k (x_k ⊖ x̄_k): the recursions
above are unchanged, in ℝ^{2 n_v}, and a quaternion is never treated as a vector.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Array
from ._boxqp import box_qp, check_bounds, is_positive_definite, small_solve
from ._discrete import StateSpace, dynamics_state_space, open_loop_rollout, trajectory_cost


class Solution(NamedTuple):
    """Result of :func:`ilqr` / :func:`ddp`.

    Attributes:
        X: states, shape ``(N+1, n_x)``.
        U: inputs, shape ``(N, m)``.
        K: feedback gains of the last backward pass, shape ``(N, m, n_dx)``
            (zero rows for clamped inputs; n_dx = n_x on a flat space, 2 n_v on a
            manifold: K acts on x ⊖ x̄).
        k: feed-forward steps of the last backward pass, shape ``(N, m)``.
        cost: J(X, U).
        iterations: outer iterations used.
        converged: True when the expected or actual decrease fell below
            ``tolerance · (1 + |J|)`` or the step below ``step_tolerance``,
            with every stage's box QP of that backward pass converged and the
            bounds ordered (lower ≤ upper); False at the iteration limit, when
            μ exceeded ``reg_max``, or when the cost is not finite.
        regularization: final μ.
        cost_history: J after each iteration, shape ``(max_iterations,)``
            (NaN past the last).
        qp_failures: stages whose box QP (:func:`box_qp`) ended not converged
            in the backward pass that gave K and k (0 when converged is True).
    """

    X: Array
    U: Array
    K: Array
    k: Array
    cost: Array
    iterations: Array
    converged: Array
    regularization: Array
    cost_history: Array
    qp_failures: Array


class _Derivs(NamedTuple):
    fx: Array
    fu: Array
    lx: Array
    lu: Array
    lxx: Array
    luu: Array
    lux: Array
    vx: Array
    vxx: Array


def _plus(space: StateSpace | None, x, dx):
    """x ⊕ δx (x + δx on a flat space)."""
    return x + dx if space is None else space.integrate(x, dx)


def _minus(space: StateSpace | None, x0, x1):
    """x₁ ⊖ x₀ (x₁ − x₀ on a flat space)."""
    return x1 - x0 if space is None else space.difference(x0, x1)


def _local_dynamics(dynamics, space: StateSpace | None):
    """(δ, u, x̄, x̄') ↦ F(x̄ ⊕ δ, u) ⊖ x̄': the step in the local coordinates of the nominal
    states x̄ = x_k and x̄' = x_{k+1} = F(x̄, ū)."""
    return lambda d, u, xb, xn: _minus(space, xn, dynamics(_plus(space, xb, d), u))


def _derivatives(dynamics, running_cost, terminal_cost, X, U, space=None):
    """F_x, F_u and the costs' derivatives along (X, U), in the local coordinates δx of
    each nominal state (x̄ ⊕ δx; x̄ + δx on a flat space), at δx = 0."""
    D = jnp.zeros((X.shape[0], X.shape[1] if space is None else space.n_dx), X.dtype)
    f = _local_dynamics(dynamics, space)
    fx, fu = jax.vmap(jax.jacfwd(f, argnums=(0, 1)))(D[:-1], U, X[:-1], X[1:])
    cost = lambda d, u, xb: running_cost(_plus(space, xb, d), u)
    lx, lu = jax.vmap(jax.grad(cost, argnums=(0, 1)))(D[:-1], U, X[:-1])
    (lxx, lxu), (_, luu) = jax.vmap(jax.hessian(cost, argnums=(0, 1)))(D[:-1], U, X[:-1])
    final = lambda d: terminal_cost(_plus(space, X[-1], d))
    vx, vxx = jax.grad(final)(D[-1]), jax.hessian(final)(D[-1])
    return _Derivs(fx, fu, lx, lu, lxx, luu, jnp.swapaxes(lxu, -1, -2), vx, vxx)


def _backward(dynamics, d, X, U, lo, hi, k_prev, mu, second_order, qp_iterations, space=None):
    """One backward pass; returns (k, K, ΔV₁, ΔV₂, ok, box QPs not converged)."""
    local = _local_dynamics(dynamics, space)

    def step(carry, inp):
        vx, vxx, dv1, dv2, ok, fails = carry
        fx, fu, lx, lu, lxx, luu, lux, x, xn, u, l, h, kp = inp
        qx = lx + fx.T @ vx
        qu = lu + fu.T @ vx
        qxx = lxx + fx.T @ vxx @ fx
        quu = luu + fu.T @ vxx @ fu
        qux = lux + fu.T @ vxx @ fx
        if second_order:
            w = lambda d_, u_: vx @ local(d_, u_, x, xn)
            (hxx, hxu), (_, huu) = jax.hessian(w, argnums=(0, 1))(jnp.zeros_like(lx), u)
            qxx, quu, qux = qxx + hxx, quu + huu, qux + hxu.T
            # Levenberg on the inputs: the Newton step of J + ½μ‖δU‖², the
            # regularised Q̃_uu also in the value update and in ΔV₂
            quu_r = quu + mu * jnp.eye(quu.shape[0], dtype=quu.dtype)
            qux_r = qux
            quu_v = quu_r
        else:
            quu_r = quu + mu * fu.T @ fu
            qux_r = qux + mu * fu.T @ fx
            quu_v = quu
        quu_r = 0.5 * (quu_r + quu_r.T)
        quu_v = 0.5 * (quu_v + quu_v.T)
        pd = is_positive_definite(quu_r)
        qp = box_qp(quu_r, qu, l - u, h - u, kp, max_iterations=qp_iterations)
        kk = qp.x
        KK = -small_solve(qp.H_free, jnp.where(qp.free[:, None], qux_r, 0.0))
        vx_new = qx + KK.T @ quu_v @ kk + KK.T @ qu + qux.T @ kk
        vxx_new = qxx + KK.T @ quu_v @ KK + KK.T @ qux + qux.T @ KK
        vxx_new = 0.5 * (vxx_new + vxx_new.T)
        ok = ok & pd & jnp.all(jnp.isfinite(vxx_new))
        fails = fails + (~qp.converged).astype(fails.dtype)
        carry = (vx_new, vxx_new, dv1 + kk @ qu, dv2 + 0.5 * kk @ quu_v @ kk, ok, fails)
        return carry, (kk, KK)

    zero = jnp.zeros((), X.dtype)
    init = (d.vx, d.vxx, zero, zero, jnp.asarray(True), jnp.asarray(0))
    inp = (d.fx, d.fu, d.lx, d.lu, d.lxx, d.luu, d.lux, X[:-1], X[1:], U, lo, hi, k_prev)
    (_, _, dv1, dv2, ok, fails), (k, K) = jax.lax.scan(step, init, inp, reverse=True)
    return k, K, dv1, dv2, ok, fails


def _forward(dynamics, running_cost, terminal_cost, x0, X, U, k, K, lo, hi, alpha, space=None):
    def step(x, inp):
        xb, ub, kk, KK, l, h = inp
        u = jnp.clip(ub + alpha * kk + KK @ _minus(space, xb, x), l, h)
        return dynamics(x, u), (x, u)

    xN, (Xs, Us) = jax.lax.scan(step, x0, (X[:-1], U, k, K, lo, hi))
    Xn = jnp.concatenate([Xs, xN[None]], axis=0)
    return Xn, Us, trajectory_cost(running_cost, terminal_cost, Xn, Us)


class _Reg(NamedTuple):
    mu: Array
    delta: Array


def _increase(r: _Reg, factor, mu_min) -> _Reg:
    delta = jnp.maximum(factor, r.delta * factor)
    return _Reg(jnp.maximum(mu_min, r.mu * delta), delta)


def _decrease(r: _Reg, factor, mu_min) -> _Reg:
    delta = jnp.minimum(1.0 / factor, r.delta / factor)
    mu = r.mu * delta
    return _Reg(jnp.where(mu > mu_min, mu, 0.0), delta)


class _Options(NamedTuple):
    max_iterations: int
    tolerance: float
    step_tolerance: float
    second_order: bool
    reg_init: float
    reg_factor: float
    reg_min: float
    reg_max: float
    line_search_steps: int
    armijo: float
    qp_iterations: int
    space: StateSpace | None = None


def _backward_with_retries(problem, opts, d, X, U, lo, hi, k_prev, reg):
    dynamics = problem[0]
    bw = lambda mu: _backward(
        dynamics, d, X, U, lo, hi, k_prev, mu, opts.second_order, opts.qp_iterations, opts.space
    )

    def cond(c):
        ok, r = c[4], c[-1]
        return (~ok) & (r.mu < opts.reg_max)

    def body(c):
        r = _increase(c[-1], opts.reg_factor, opts.reg_min)
        return (*bw(r.mu), r)

    return jax.lax.while_loop(cond, body, (*bw(reg.mu), reg))


def _line_search(problem, opts, x0, X, U, J, k, K, lo, hi, dv1, dv2, skip):
    """Backtracking over α = 1, ½, …, 2^(1−L): the longest step whose decrease is at least
    ``armijo`` times the expected one. The L rollouts run as one batched rollout (a
    single trajectory's kernels are too small to fill the machine, so L at once cost
    little more than one), then the first accepted α is taken."""
    alphas = jnp.asarray(0.5, J.dtype) ** jnp.arange(opts.line_search_steps)

    def trial():
        Xs, Us, Js = jax.vmap(lambda a: _forward(*problem, x0, X, U, k, K, lo, hi, a, opts.space))(
            alphas
        )
        expected = -(alphas * dv1 + alphas**2 * dv2)
        actual = J - Js
        ok = jnp.isfinite(Js) & (actual > 0) & (actual >= opts.armijo * expected)
        i = jnp.argmax(ok)  # the first True: the longest accepted step
        return ok[i], Xs[i], Us[i], Js[i]

    return jax.lax.cond(skip, lambda: (jnp.asarray(False), X, U, J), trial)


def _iteration(problem, opts, x0, lo, hi, carry):
    X, U, J, k_prev, K_prev, reg, it, done, converged, hist, fails_prev, d, fresh = carry
    # a rejected iteration leaves (X, U) as they were: its derivatives still hold
    d = jax.lax.cond(fresh, lambda: d, lambda: _derivatives(*problem, X, U, opts.space))
    k, K, dv1, dv2, ok, fails, reg = _backward_with_retries(
        problem, opts, d, X, U, lo, hi, k_prev, reg
    )
    # a backward pass with an unconverged box QP is used for its step but cannot
    # prove convergence: its k is not the constrained Newton step
    qp_ok = fails == 0
    scale = opts.tolerance * (1.0 + jnp.abs(J))
    step = jnp.max(jnp.abs(k)) <= opts.step_tolerance * (1.0 + jnp.max(jnp.abs(U)))
    small = ok & qp_ok & ((-(dv1 + dv2) < scale) | step)
    accepted, Xn, Un, Jn = _line_search(
        problem, opts, x0, X, U, J, k, K, lo, hi, dv1, dv2, small | ~ok
    )
    X = jnp.where(accepted, Xn, X)
    U = jnp.where(accepted, Un, U)
    conv = (small | (accepted & qp_ok & (J - Jn < scale))) & jnp.isfinite(J)
    J = jnp.where(accepted, Jn, J)
    reg = jax.tree.map(
        lambda a, b: jnp.where(accepted, a, b),
        _decrease(reg, opts.reg_factor, opts.reg_min),
        _increase(reg, opts.reg_factor, opts.reg_min),
    )
    failed = (~ok) | (reg.mu > opts.reg_max)
    hist = hist.at[it].set(J)
    k = jnp.where(ok, k, k_prev)
    K = jnp.where(ok, K, K_prev)
    fails = jnp.where(ok, fails, fails_prev)
    return X, U, J, k, K, reg, it + 1, conv | failed, conv, hist, fails, d, ~accepted


@functools.partial(jax.jit, static_argnames=("opts",))
def _solve(dynamics, running_cost, terminal_cost, x0, U0, lo, hi, opts: _Options):
    problem = (dynamics, running_cost, terminal_cost)
    U0 = jnp.clip(U0, lo, hi)
    X0 = open_loop_rollout(dynamics, x0, U0)
    J0 = trajectory_cost(running_cost, terminal_cost, X0, U0)
    N, m = U0.shape
    dtype = X0.dtype
    reg = _Reg(jnp.asarray(opts.reg_init, dtype), jnp.asarray(1.0, dtype))
    hist = jnp.full((opts.max_iterations,), jnp.nan, dtype)
    n_dx = X0.shape[1] if opts.space is None else opts.space.n_dx
    K0 = jnp.zeros((N, m, n_dx), dtype)
    init = (X0, U0, J0, jnp.zeros_like(U0), K0, reg, jnp.asarray(0), jnp.asarray(False))
    # placeholders: the first iteration computes the derivatives (traced once, in the loop)
    shapes = jax.eval_shape(lambda: _derivatives(*problem, X0, U0, opts.space))
    d0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    init = (*init, jnp.asarray(False), hist, jnp.asarray(0), d0, jnp.asarray(False))

    def cond(c):
        return (~c[7]) & (c[6] < opts.max_iterations)

    X, U, J, k, K, reg, it, _, conv, hist, fails, _, _ = jax.lax.while_loop(
        cond, lambda c: _iteration(problem, opts, x0, lo, hi, c), init
    )
    conv = conv & jnp.all(lo <= hi)  # traced unordered bounds (concrete ones raise)
    return Solution(X, U, K, k, J, it, conv, reg.mu, hist, fails)


def _check(dynamics, x0, U0, lower, upper, space=None):
    x0 = jnp.asarray(x0)
    U0 = jnp.asarray(U0, x0.dtype)
    if x0.ndim != 1:
        raise ValueError(f"x0 must have shape (2n,), got {x0.shape}")
    if space is not None and x0.shape[0] != space.n_x:
        raise ValueError(
            f"x0 must have shape ({space.n_x},) = (n_q + n_v,) for this state space, got {x0.shape}"
        )
    if U0.ndim != 2:
        raise ValueError(f"U0 must have shape (N, m), got {U0.shape}")
    check_bounds(lower, upper)
    lo = jnp.broadcast_to(jnp.asarray(lower, x0.dtype), U0.shape)
    hi = jnp.broadcast_to(jnp.asarray(upper, x0.dtype), U0.shape)
    return x0, U0, lo, hi


def ilqr(
    dynamics,
    running_cost,
    terminal_cost,
    x0: Array,
    U0: Array,
    *,
    lower=-jnp.inf,
    upper=jnp.inf,
    max_iterations: int = 100,
    tolerance: float = 1e-10,
    step_tolerance: float = 1e-9,
    second_order: bool = False,
    reg_init: float = 1e-6,
    reg_factor: float = 1.6,
    reg_min: float = 1e-8,
    reg_max: float = 1e10,
    line_search_steps: int = 12,
    armijo: float = 1e-4,
    qp_iterations: int = 20,
    state_space: StateSpace | None = None,
) -> Solution:
    """Control-limited iLQR (Gauss–Newton dynamics model) from the initial guess ``U0``.

    Args:
        dynamics: ``F(x, u) -> x⁺`` (e.g. :func:`rk4_dynamics`).
        running_cost: ``ℓ(x, u) -> scalar``; terminal_cost: ``ℓ_f(x) -> scalar``.
            Pass :class:`~jax.tree_util.Partial` objects (all the builders of
            this package return them) so their numbers stay traced.
        x0: initial state, shape ``(2n,)``.
        U0: initial inputs (the warm start), shape ``(N, m)``; clipped into the box.
        lower, upper: input bounds, broadcastable to ``(N, m)`` (±inf: none),
            lower ≤ upper: concrete bounds violating it (or NaN) raise
            ValueError naming the first index, traced ones give
            ``converged = False``.
        max_iterations: outer iterations (static).
        tolerance: stop when the expected or the achieved decrease is below
            ``tolerance · (1 + |J|)`` (0 disables this test) ...
        step_tolerance: ... or when the backward pass's step is small,
            max|k| ≤ ``step_tolerance · (1 + max|U|)``.
        second_order: add the second-order dynamics terms (DDP); see :func:`ddp`.
        reg_init, reg_factor, reg_min, reg_max: the μ schedule.
        line_search_steps: step lengths α = 1, ½, … tried (as one batched
            rollout; the longest accepted one is taken); armijo: the
            accepted fraction of the expected decrease.
        qp_iterations: projected-Newton iterations of the box QP (a stage
            whose QP does not converge in them is counted in
            ``Solution.qp_failures`` and blocks convergence).
        state_space: where x lives (:class:`StateSpace`, static); by default that of
            an :func:`rk4_dynamics` map and flat for any other ``dynamics``. On a
            manifold (a floating base) the derivatives, gains and the feedback
            K (x ⊖ x̄) are taken in the local coordinates x̄ ⊕ δx of each nominal
            state, so K has shape ``(N, m, 2 n_v)``.

    Works under ``jax.vmap`` (over x0, U0, and over the numbers inside the
    dynamics and costs, e.g. targets or parameter samples).
    """
    space = dynamics_state_space(dynamics) if state_space is None else state_space
    if space is not None and space.configuration is None:
        space = None  # flat: x + δx
    x0, U0, lo, hi = _check(dynamics, x0, U0, lower, upper, space)
    opts = _Options(
        int(max_iterations),
        float(tolerance),
        float(step_tolerance),
        bool(second_order),
        float(reg_init),
        float(reg_factor),
        float(reg_min),
        float(reg_max),
        int(line_search_steps),
        float(armijo),
        int(qp_iterations),
        space,
    )
    return _solve(dynamics, running_cost, terminal_cost, x0, U0, lo, hi, opts)


def ddp(dynamics, running_cost, terminal_cost, x0: Array, U0: Array, **options) -> Solution:
    """Control-limited DDP: :func:`ilqr` with the dynamics' second-order terms V_x'·∂²F.

    Same arguments as :func:`ilqr`. The tensor terms come from the Hessian of
    (x, u) ↦ V_x'·F(x, u) by autodiff (one Hessian-of-a-scalar per step,
    never the (2n, 2n, 2n) tensor). Q_uu may then be indefinite far from the
    optimum; the regularisation is Levenberg's on the inputs, Q_uu + μI, used
    in the value update as well, so that each accepted backward pass is the
    Newton step of J + ½μ‖δU‖² and a descent direction (module docstring).
    """
    return ilqr(dynamics, running_cost, terminal_cost, x0, U0, second_order=True, **options)


def control_gradient(dynamics, running_cost, terminal_cost, x0: Array, U: Array) -> Array:
    """∂J/∂U of the open-loop rollout by reverse-mode autodiff, shape ``(N, m)``.

    Independent of the backward pass: the first-order optimality check of a solution.
    """
    J = lambda U_: trajectory_cost(
        running_cost, terminal_cost, open_loop_rollout(dynamics, x0, U_), U_
    )
    return jax.grad(J)(U)


def kkt_residual(U: Array, gradient: Array, *, lower=-jnp.inf, upper=jnp.inf) -> Array:
    """Projected-gradient residual r = U − clip(U − ∇J, lo, hi), shape of U.

    r = 0 exactly at a KKT point of the box-constrained problem: ∇J = 0 on
    free inputs, ∇J ≥ 0 at a lower bound and ∇J ≤ 0 at an upper bound.
    """
    return U - jnp.clip(U - gradient, lower, upper)
