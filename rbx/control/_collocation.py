"""Direct collocation (trapezoidal, Hermite–Simpson) by an augmented Lagrangian over optax L-BFGS.

Continuous problem: min ∫₀ᵀ ℓ(x, u) dt + ℓ_f(x(T)) + w_T T subject to
ẋ = f(x, u), x(0) = x₀, optionally x(T) = x_f, box bounds on u, x and T.
On N intervals of h = T/N with knots x_k, u_k (k = 0…N):

* trapezoidal: defect x_{k+1} − x_k − (h/2)(f_k + f_{k+1}) = 0, cost (h/2) Σ (ℓ_k + ℓ_{k+1});
* Hermite–Simpson (compressed, with midpoint controls u_{k+½}):
  x_{k+½} = ½ (x_k + x_{k+1}) + (h/8)(f_k − f_{k+1}),
  defect x_{k+1} − x_k − (h/6)(f_k + 4 f_{k+½} + f_{k+1}) = 0, Simpson cost.

Solver (Powell–Hestenes–Rockafellar augmented Lagrangian): with equalities
c(z) = 0 (defects, final state) and inequalities g(z) ≤ 0 (the bounds),

    L_ρ(z; λ, μ) = J(z) + λᵀc + ½ρ‖c‖² + (1/2ρ) Σ_j (max(0, μ_j + ρ g_j)² − μ_j²),

each outer iteration minimises L_ρ over z by ``optax.lbfgs`` (zoom line
search; optax is already a dependency, so no new solver library is needed),
then λ ← λ + ρc, μ ← max(0, μ + ρg), and ρ ← 10ρ (up to ρ_max) when the
violation did not fall below ¼ of its previous value. ρ is capped
(``rho_max``): the inner L-BFGS stalls on the ill-conditioned subproblems of
a large penalty, while the multiplier updates converge at a moderate ρ
(docs/trajectory_optimisation.md has the measurements).
The inner problems are smooth and unconstrained; where they are badly
conditioned L-BFGS does not reach its tolerance in ``inner_iterations`` (the
pendulum swing-up of docs/trajectory_optimisation.md stops at
``outer_iterations`` with ``converged`` False): read ``converged`` and
``stationarity``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.tree_util import Partial

from ..core import Array, PyTree, descend
from ..core.internal import System, forward_dynamics, require_flat

METHODS = ("trapezoidal", "hermite_simpson")


def _vector_field(system, params, actuation, x, u):
    n = system.n_q
    return jnp.concatenate([x[n:], forward_dynamics(system, params, x[:n], x[n:], actuation @ u)])


def state_derivative(system: System, params: PyTree, *, actuation=None) -> Partial:
    """ẋ = f(x, u) = (q̇, FD(q, q̇, B_a u)) of ``system`` (shapes ``(2n,), (m,) -> (2n,)``)."""
    require_flat(system, "rbx.control.state_derivative")
    B = jnp.eye(system.n_q) if actuation is None else jnp.asarray(actuation)
    if B.ndim != 2 or B.shape[0] != system.n_q:
        raise ValueError(f"actuation must have shape ({system.n_q}, m), got {B.shape}")
    return Partial(functools.partial(_vector_field, system), params, B)


class Collocation(NamedTuple):
    """Result of :func:`collocate`.

    Attributes:
        X: knot states, shape ``(N+1, 2n)``; U: knot inputs ``(N+1, m)``.
        U_mid: midpoint inputs ``(N, m)`` (Hermite–Simpson; zeros for trapezoidal).
        T: final time [s]; t: knot times ``(N+1,)``.
        cost: J at the solution (quadrature of the running cost + terminal + w_T T).
        defect: max |defect| (dynamics and final-state equality) [state units].
        bound_violation: max violation of the box bounds.
        outer_iterations: augmented-Lagrangian iterations used.
        stationarity: ‖∇_z L_ρ‖∞ at the end of the last inner solve, which is the
            gradient of the Lagrangian J + λᵀc + μᵀg at the updated multipliers
            [cost per unit of z] (0 at a KKT point).
        converged: violation ≤ ``tolerance`` and stationarity ≤ 1 % of it (the
            inner L-BFGS tolerance), both finite: a feasible point where the
            last inner solve stopped at its iteration limit is not converged.
    """

    X: Array
    U: Array
    U_mid: Array
    T: Array
    t: Array
    cost: Array
    defect: Array
    bound_violation: Array
    outer_iterations: Array
    stationarity: Array
    converged: Array


class _Problem(NamedTuple):
    f: object
    running: object
    terminal: object
    x0: Array
    x_final: Array
    time_weight: Array
    lo: Array
    hi: Array


def _unpack(z, N, nx, m):
    i = 0
    X = z[i : i + N * nx].reshape(N, nx)
    i += N * nx
    U = z[i : i + (N + 1) * m].reshape(N + 1, m)
    i += (N + 1) * m
    Um = z[i : i + N * m].reshape(N, m)
    return X, U, Um, z[-1]


def _pack(X, U, Um, T):
    return jnp.concatenate([X.ravel(), U.ravel(), Um.ravel(), jnp.atleast_1d(T)])


def _transcribe(pb: _Problem, method, fixed_final, fixed_time, z, N, nx, m):
    """(cost, equality residuals) of the transcription at z."""
    Xr, U, Um, T = _unpack(z, N, nx, m)
    if fixed_time:
        T = jax.lax.stop_gradient(T)
    X = jnp.concatenate([pb.x0[None], Xr], axis=0)
    h = T / N
    F = jax.vmap(pb.f)(X, U)
    L = jax.vmap(pb.running)(X, U)
    if method == "trapezoidal":
        defect = X[1:] - X[:-1] - 0.5 * h * (F[:-1] + F[1:])
        quad = 0.5 * h * jnp.sum(L[:-1] + L[1:])
    else:
        Xm = 0.5 * (X[:-1] + X[1:]) + (h / 8.0) * (F[:-1] - F[1:])
        Fm = jax.vmap(pb.f)(Xm, Um)
        Lm = jax.vmap(pb.running)(Xm, Um)
        defect = X[1:] - X[:-1] - (h / 6.0) * (F[:-1] + 4.0 * Fm + F[1:])
        quad = (h / 6.0) * jnp.sum(L[:-1] + 4.0 * Lm + L[1:])
    cost = quad + pb.terminal(X[-1]) + pb.time_weight * T
    eq = defect.ravel()
    if fixed_final:
        eq = jnp.concatenate([eq, X[-1] - pb.x_final])
    return cost, eq


def _inequalities(pb: _Problem, z):
    up = jnp.where(jnp.isfinite(pb.hi), z - jnp.where(jnp.isfinite(pb.hi), pb.hi, 0.0), -1.0)
    dn = jnp.where(jnp.isfinite(pb.lo), jnp.where(jnp.isfinite(pb.lo), pb.lo, 0.0) - z, -1.0)
    return jnp.concatenate([up, dn])


class _Opts(NamedTuple):
    method: str
    fixed_final: bool
    fixed_time: bool
    N: int
    nx: int
    m: int
    outer_iterations: int
    inner_iterations: int
    tolerance: float
    rho_init: float
    rho_max: float


def _inner(fun, z, iterations, gtol):
    """Minimise ``fun`` from z by optax L-BFGS (zoom line search) until ‖∇‖∞ ≤ gtol;
    returns z and ‖∇fun(z)‖∞ at the returned z."""
    import optax  # imported where used: `import rbx` stays light

    d = descend(fun, z, optax.lbfgs(), steps=iterations, tolerance=gtol)
    return d.x, d.gradient_norm


@functools.partial(jax.jit, static_argnames=("opts",))
def _solve(pb: _Problem, z0, opts: _Opts):
    tr = lambda z: _transcribe(
        pb, opts.method, opts.fixed_final, opts.fixed_time, z, opts.N, opts.nx, opts.m
    )
    n_eq = tr(z0)[1].shape[0]
    n_in = 2 * z0.shape[0]
    dtype = z0.dtype
    gtol = opts.tolerance * 1e-2

    def violation(z):
        return jnp.maximum(jnp.max(jnp.abs(tr(z)[1])), jnp.max(_inequalities(pb, z)))

    def outer(c):
        z, lam, mu, rho, viol, _, it = c

        def aug(z_):
            cost, eq = tr(z_)
            g = _inequalities(pb, z_)
            pen = jnp.sum(jnp.maximum(0.0, mu + rho * g) ** 2 - mu**2) / (2 * rho)
            return cost + lam @ eq + 0.5 * rho * eq @ eq + pen

        z, gnorm = _inner(aug, z, opts.inner_iterations, gtol)
        eq = tr(z)[1]
        lam = lam + rho * eq
        mu = jnp.maximum(0.0, mu + rho * _inequalities(pb, z))
        v = violation(z)
        rho = jnp.where(v > 0.25 * viol, jnp.minimum(10 * rho, opts.rho_max), rho)
        return z, lam, mu, rho, v, gnorm, it + 1

    def done(v, gnorm):
        return (v <= opts.tolerance) & (gnorm <= gtol)

    def cond(c):
        return ~done(c[4], c[5]) & (c[6] < opts.outer_iterations)

    init = (z0, jnp.zeros(n_eq, dtype), jnp.zeros(n_in, dtype), jnp.asarray(opts.rho_init, dtype))
    init = (*init, jnp.asarray(jnp.inf, dtype), jnp.asarray(jnp.inf, dtype), jnp.asarray(0))
    z, _, _, _, v, gnorm, it = jax.lax.while_loop(cond, outer, init)
    cost, eq = tr(z)
    Xr, U, Um, T = _unpack(z, opts.N, opts.nx, opts.m)
    X = jnp.concatenate([pb.x0[None], Xr], axis=0)
    t = T * jnp.linspace(0.0, 1.0, opts.N + 1, dtype=dtype)
    bound = jnp.maximum(0.0, jnp.max(_inequalities(pb, z)))
    defect = jnp.max(jnp.abs(eq))
    return Collocation(X, U, Um, T, t, cost, defect, bound, it, gnorm, done(v, gnorm))


def _bounds(N, nx, m, u_bounds, x_bounds, T_bounds, dtype):
    b = lambda v, shape: jnp.broadcast_to(jnp.asarray(v, dtype), shape)
    lo = [b(x_bounds[0], (N, nx)).ravel(), b(u_bounds[0], (N + 1, m)).ravel()]
    hi = [b(x_bounds[1], (N, nx)).ravel(), b(u_bounds[1], (N + 1, m)).ravel()]
    lo += [b(u_bounds[0], (N, m)).ravel(), jnp.asarray([T_bounds[0]], dtype)]
    hi += [b(u_bounds[1], (N, m)).ravel(), jnp.asarray([T_bounds[1]], dtype)]
    return jnp.concatenate(lo), jnp.concatenate(hi)


def collocate(
    vector_field,
    running_cost,
    terminal_cost,
    x0: Array,
    X_init: Array,
    U_init: Array,
    *,
    T: float,
    method: str = "hermite_simpson",
    u_bounds=(-jnp.inf, jnp.inf),
    x_bounds=(-jnp.inf, jnp.inf),
    T_bounds=None,
    x_final=None,
    time_weight: float = 0.0,
    outer_iterations: int = 30,
    inner_iterations: int = 3000,
    tolerance: float = 1e-6,
    rho_init: float = 100.0,
    rho_max: float = 1e5,
) -> Collocation:
    """Direct collocation of ẋ = f(x, u) from x₀ (see the module docstring).

    Args:
        vector_field: ``f(x, u) -> ẋ`` (e.g. :func:`state_derivative`), a
            :class:`~jax.tree_util.Partial`.
        running_cost: the rate ``ℓ(x, u)`` [cost/s]; terminal_cost: ``ℓ_f(x)``.
        x0: initial state ``(2n,)`` (fixed).
        X_init: initial guess of the knot states ``(N+1, 2n)`` (row 0 is replaced by x0).
        U_init: initial guess of the knot inputs ``(N+1, m)`` (midpoints start
            at the mean of their neighbours).
        T: final time [s]: fixed, or the initial guess when ``T_bounds`` is given.
        method: "trapezoidal" or "hermite_simpson".
        u_bounds, x_bounds: (lower, upper), each broadcastable to ``(m,)`` /
            ``(2n,)`` (±inf: none).
        T_bounds: (T_min, T_max) [s] for a free final time; ``None`` fixes T.
        x_final: required final state ``(2n,)`` (equality), or ``None``.
        time_weight: w_T, cost per second of T (minimum-time problems).
        outer_iterations, inner_iterations: augmented-Lagrangian and L-BFGS
            iteration limits; tolerance: on the max constraint violation
            (the L-BFGS gradient tolerance is 1 % of it).
        rho_init, rho_max: penalty schedule.

    Works under ``jax.vmap`` over x0, the guesses and the numbers inside the
    vector field and costs.
    """
    if method not in METHODS:
        raise ValueError(f"unknown collocation method={method!r}; allowed: {METHODS}")
    x0 = jnp.asarray(x0)
    X_init = jnp.asarray(X_init, x0.dtype)
    U_init = jnp.asarray(U_init, x0.dtype)
    if X_init.ndim != 2 or X_init.shape[1] != x0.shape[0]:
        raise ValueError(f"X_init must have shape (N+1, {x0.shape[0]}), got {X_init.shape}")
    N, nx = X_init.shape[0] - 1, X_init.shape[1]
    if N < 1 or U_init.ndim != 2 or U_init.shape[0] != N + 1:
        raise ValueError(f"U_init must have shape ({N + 1}, m), got {U_init.shape}")
    m = U_init.shape[1]
    fixed_T = T_bounds is None
    T_bounds = (T, T) if fixed_T else T_bounds
    lo, hi = _bounds(N, nx, m, u_bounds, x_bounds, T_bounds, x0.dtype)
    if fixed_T:  # T is held (no gradient reaches it), not bounded
        lo, hi = lo.at[-1].set(-jnp.inf), hi.at[-1].set(jnp.inf)
    final = jnp.zeros(nx, x0.dtype) if x_final is None else jnp.asarray(x_final, x0.dtype)
    pb = _Problem(
        vector_field,
        running_cost,
        terminal_cost,
        x0,
        final,
        jnp.asarray(time_weight, x0.dtype),
        lo,
        hi,
    )
    T0 = jnp.asarray(T, x0.dtype)
    z0 = _pack(X_init[1:], U_init, 0.5 * (U_init[:-1] + U_init[1:]), T0)
    opts = _Opts(
        method,
        x_final is not None,
        fixed_T,
        N,
        nx,
        m,
        int(outer_iterations),
        int(inner_iterations),
        float(tolerance),
        float(rho_init),
        float(rho_max),
    )
    return _solve(pb, z0, opts)
