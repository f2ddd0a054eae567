"""Levenberg–Marquardt, the one damped least-squares step of rbx, and minimisers of ½ mean(r(z)²).

The step and its damping schedule, shared by every Levenberg–Marquardt loop in rbx
(the minimiser below, :func:`rbx.kinematics.ik_dls`, :func:`rbx.robots.solve_ik`):

    (J_Fᵀ J_F + λ D) δz = J_Fᵀ r                                   (:func:`damped_step`)

on the free coordinates F (those at a bound that the step would push outward are
held, :func:`held_at_bounds`), with one of two damping laws for a factor μ:

- ``"residual"``: λ = μ‖r‖² + 10⁻¹², D = 𝟙 (Yamashita–Fukushima: λ vanishes with the
  residual, so the step becomes Gauss–Newton's at a zero-residual solution, with
  quadratic convergence also where J is singular). For problems solved exactly,
  in coordinates of one kind: inverse kinematics.
- ``"marquardt"``: λ = μ, D = diag(J_FᵀJ_F) + 10⁻¹² 𝟙 (each coordinate scaled by its
  own curvature: invariant to the units of the parameters). For fits with a
  residual left at the minimum, in mixed units: identification.

A trial is accepted only if the cost falls; μ follows one schedule
(:func:`lm_damping`): μ ← max(μ/3, 10⁻¹²) after an accepted trial, μ ← min(4μ, 10¹⁰)
after a rejected one, from μ₀ = 10⁻² (residual law) or 10⁻³ (Marquardt law).
Chosen by benchmark (pose IK, 2,000 targets T(q*) with q* uniform within the limits,
iterations per target on average, UR5 / Panda arm): the residual law 13.6 / 19.6
(μ₀ = 10⁻³: 15.4 / 22.0; μ/4 and 8μ: 13.3 / 19.3); λ = μ with D = 𝟙: 14.7 / 20.1;
Marquardt's D: 15.7 / 20.8. The fits keep μ₀ = 10⁻³: from 10⁻² (or with μ/4 and 8μ)
a fit of a pendulum's five parameters in 25 steps ended in another local minimum.

``gauss_newton``: that loop on ½ mean(r(z)²) with the Marquardt law, until a step
accepted at μ ≤ 10⁻³ (close to Gauss–Newton's) lowers the cost by less than
``ftol`` of it (or the cost is 0, or μ reaches 10¹⁰ on a rejected step), for at
most ``steps`` iterations; ``lbfgs`` and ``adam``: a fixed number of optax steps
through :func:`descend`, keeping the best finite iterate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._compiled import eager_jit
from ._descent import descend
from ._linalg import cholesky_solve, ldl_solve_scalars

LEAST_SQUARES_METHODS = ("lbfgs", "adam", "gauss_newton")
ROBUST_LOSSES = ("squared", "huber", "cauchy")
ROBUST_EFFICIENCY_SCALE = {"huber": 1.345, "cauchy": 2.385}
"""δ / σ of each loss at 95 % asymptotic efficiency for normal residuals."""
MAD_TO_SIGMA = 1.4826
"""σ of a normal sample from its median absolute deviation: σ ≈ 1.4826 · median |x − median x|."""

LM_DAMPING_INITIAL = {"residual": 1e-2, "marquardt": 1e-3}
"""μ₀ of each damping law (:func:`damped_step`)."""
LM_DAMPING_MIN, LM_DAMPING_MAX = 1e-12, 1e10


@eager_jit(static_argnames=("law",))
def lm_damping(mu, accepted, *, law, fresh=False):
    """The damping factor after a trial: μ₀ of ``law`` (:data:`LM_DAMPING_INITIAL`) for a
    fresh start, max(μ/3, 10⁻¹²) after an accepted trial, min(4μ, 10¹⁰) after a rejected
    one (scalars or arrays; dtype of ``mu``)."""
    mu = jnp.asarray(mu)
    new = jnp.where(
        accepted, jnp.maximum(mu / 3.0, LM_DAMPING_MIN), jnp.minimum(mu * 4.0, LM_DAMPING_MAX)
    )
    return jnp.where(fresh, LM_DAMPING_INITIAL[law], new).astype(mu.dtype)


@eager_jit
def held_at_bounds(z, g, lower, upper):
    """Coordinates held for a step: at a bound that the step direction g = J_Fᵀ r (of
    the step δz ∝ g) pushes outward: (z ≤ lower and g < 0) or (z ≥ upper and g > 0).
    ``lower``/``upper`` ``(p,)`` or None (no bound); returns a bool mask ``(p,)``."""
    held = jnp.zeros(jnp.shape(z), bool)
    if lower is not None:
        held = held | ((z <= lower) & (g < 0))
    if upper is not None:
        held = held | ((z >= upper) & (g > 0))
    return held


DAMPING_LAWS = ("residual", "marquardt")


@eager_jit(static_argnames=("law", "unroll"))
def damped_step(J, r, mu, *, law, held=None, unroll=False):
    """The Levenberg–Marquardt step δz = (J_Fᵀ J_F + λ D)⁻¹ J_Fᵀ r (module docstring).

    Args:
        J: ``(m, p)``, the Jacobian of the model whose misfit is r (so δz reduces r;
            for a residual r(z), J = −∂r/∂z).
        r: ``(m,)``.
        mu: the damping factor μ ≥ 0, scalar (:func:`lm_damping`).
        law: ``"residual"`` (λ = μ‖r‖² + 10⁻¹², D = 𝟙) or ``"marquardt"``
            (λ = μ, D = diag(J_FᵀJ_F) + 10⁻¹² 𝟙).
        held: bool ``(p,)``, coordinates held (their columns dropped, δz = 0 there);
            default none.
        unroll: solve by the unrolled L D Lᵀ (:func:`rbx.core.internal.ldl_solve_scalars`,
            fastest under ``vmap`` for small p), else :func:`cholesky_solve`.

    Returns:
        δz ``(p,)``; NaN if J_FᵀJ_F + λD is not positive definite.
    """
    p = J.shape[1]
    Jf = J if held is None else J * ~held[None, :]
    A = Jf.T @ Jf
    eye = jnp.eye(p, dtype=A.dtype)
    if law == "residual":
        A = A + (mu * (r @ r) + 1e-12) * eye
    elif law == "marquardt":
        A = A + mu * (jnp.diag(jnp.diag(A)) + 1e-12 * eye)
    else:
        raise ValueError(f"unknown damping law {law!r}; allowed: {', '.join(DAMPING_LAWS)}")
    b = Jf.T @ r
    if unroll:
        rows = [[A[i, j] for j in range(p)] for i in range(p)]
        return jnp.stack(ldl_solve_scalars(rows, list(b)))
    return cholesky_solve(A, b)


def robust_residual(r, loss: str, scale):
    """r̃ with r̃² = 2 ρ(r): least squares on r̃ minimises Σ ρ(r) (the square-root form of a
    robust loss, so Gauss–Newton and the optax methods take it unchanged).

        squared  ρ = r²/2                                   r̃ = r
        huber    ρ = r²/2 (|r| ≤ δ),  δ(|r| − δ/2) beyond    r̃ = sign(r) √(δ(2|r| − δ))
        cauchy   ρ = δ²/2 · log(1 + (r/δ)²)                  r̃ = sign(r) δ √log(1 + (r/δ)²)

    r̃ ≈ r for |r| ≪ δ; beyond δ a residual's pull grows as √|r| (Huber) or √log|r|
    (Cauchy) instead of |r|. Smooth at r = 0 with finite derivatives everywhere.

    Args:
        r: residuals, any shape.
        loss: one of :data:`ROBUST_LOSSES`.
        scale: δ > 0 (units of r), scalar or broadcastable to r.
    """
    if loss == "squared":
        return r
    if loss not in ROBUST_LOSSES:
        raise ValueError(f"unknown loss {loss!r}; allowed: {ROBUST_LOSSES}")
    a = jnp.abs(r)
    if loss == "huber":
        big = a > scale
        safe = jnp.where(big, a, scale)  # the untaken branch stays finite and differentiable
        return jnp.where(big, jnp.sign(r) * jnp.sqrt(scale * (2 * safe - scale)), r)
    x2 = (r / scale) ** 2
    small = x2 < 1e-8
    safe = jnp.where(small, 1.0, x2)
    ratio = jnp.where(small, 1.0 - 0.5 * x2, jnp.log1p(safe) / safe)  # log(1 + x²) / x²
    return r * jnp.sqrt(ratio)


def value_and_jacfwd(f, x):
    """(f(x), ∂f/∂x) by forward mode, with f traced once: as ``jax.jacfwd``'s primal.

    ``f(x), jax.jacfwd(f)(x)`` traces and compiles f twice (the jvp's primal is
    discarded); this is the same numbers from one trace, a smaller program to compile.
    For x ``(p,)`` and f(x) ``(N,)`` the Jacobian is ``(N, p)``.
    """

    def twice(x_):
        y = f(x_)
        return y, y

    J, y = jax.jacfwd(twice, has_aux=True)(x)
    return y, J


def least_squares(
    residual,
    z0,
    *,
    method: str,
    steps: int,
    learning_rate: float,
    ftol: float = 1e-10,
    return_jacobian: bool = False,
    lower=None,
):
    """Minimise ½ mean(residual(z)²) over z ``(p,)``.

    Args:
        residual: ``r(z) -> (N,)``.
        z0: start, shape ``(p,)``.
        method: ``"gauss_newton"``, ``"lbfgs"`` or ``"adam"``.
        steps: iterations (static): the most for Gauss–Newton, exactly that many for
            the optax methods.
        learning_rate: Adam's step size; L-BFGS's fixed step when > 0 (its line search
            when ≤ 0); unused by Gauss–Newton.
        ftol: Gauss–Newton stops after a step accepted at μ ≤ 10⁻³ with
            f − f_new ≤ ftol · f. Near the minimum Gauss–Newton's decrease per step
            falls by a constant factor or faster, so the cost left is of the order
            ftol · f: at 10⁻¹⁰ the parameters are within 1 % of their standard errors
            of the minimiser for up to 10⁶ residuals. (Below ~10⁻¹⁰ the test would
            read the rounding of f on a near-zero residual as progress.)

        return_jacobian: also return r(z) and ∂r/∂z at the returned z (Gauss–Newton
            has them from its last accepted trial: no second trace of the residual).
        lower: Gauss–Newton only: a lower bound on z, ``(p,)`` (−inf: none); a
            coordinate at it that the step pushes further is held, and trials are
            clipped to it (z0 too).

    Returns:
        (z ``(p,)``, the cost after each Gauss–Newton iteration, NaN after it stopped,
        or before each optax step, ``(steps,)``), and with ``return_jacobian`` also
        r ``(N,)`` and J ``(N, p)``.
    """

    def loss(z):
        r = residual(z)
        return 0.5 * jnp.mean(r**2)

    if method == "gauss_newton":
        steps = int(steps)
        dtype = jnp.result_type(z0)

        # One evaluation of (r, J) per iteration, at the trial point; the first trial is
        # z0 itself, accepted against f = ∞ (so the model is traced once, not for the
        # start and the loop separately).
        def body(carry):
            z, r, J, f, lam, trial, k, _, hist = carry
            r_t, J_t = value_and_jacfwd(residual, trial)
            f_t = 0.5 * jnp.mean(r_t**2)
            ok = jnp.isfinite(f_t) & (f_t < f)
            small = ok & (lam <= 1e-3) & (f - f_t <= ftol * f)
            done = small | (ok & (f_t == 0)) | (~ok & (lam >= 1e10))
            first = k == 0
            z, r, J, f = (
                jnp.where(ok, a, b) for a, b in ((trial, z), (r_t, r), (J_t, J), (f_t, f))
            )
            lam = jnp.where(first, lam, lm_damping(lam, ok, law="marquardt"))
            if lower is None:
                trial = z + damped_step(-J, r, lam, law="marquardt")
            else:  # δz ∝ −Jᵀr: hold what that pushes below the bound
                held = held_at_bounds(z, -(J.T @ r), lower, None)
                step = damped_step(-J, r, lam, law="marquardt", held=held)
                trial = jnp.maximum(z + step, lower)
            hist = jnp.where(first, hist, hist.at[k - 1].set(f))
            return z, r, J, f, lam, trial, k + 1, done & ~first, hist

        if lower is not None:
            lower = jnp.asarray(lower, dtype)
            z0 = jnp.maximum(z0, lower)
        r0 = jax.eval_shape(residual, z0)
        r0 = jnp.zeros(r0.shape, r0.dtype)
        J0 = jnp.zeros((r0.shape[0], z0.shape[0]), r0.dtype)
        inf = jnp.asarray(jnp.inf, dtype)
        lam0 = jnp.asarray(LM_DAMPING_INITIAL["marquardt"], dtype)
        carry = (z0, r0, J0, inf, lam0, z0, jnp.asarray(0), jnp.asarray(False))
        carry = (*carry, jnp.full((steps,), jnp.nan, dtype))
        if steps > 0:
            carry = jax.lax.while_loop(lambda c: ~c[7] & (c[6] <= steps), body, carry)
        elif return_jacobian:
            carry = (z0, *value_and_jacfwd(residual, z0), *carry[3:])
        if return_jacobian:
            return carry[0], carry[8], carry[1], carry[2]
        return carry[0], carry[8]

    import optax  # imported where used: `import rbx` stays light

    if method == "lbfgs":
        opt = optax.lbfgs(learning_rate=None if learning_rate <= 0 else learning_rate)
    elif method == "adam":
        opt = optax.adam(learning_rate)
    else:
        raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LEAST_SQUARES_METHODS)}")
    d = descend(loss, z0, opt, steps=steps, keep_best=True)
    if return_jacobian:
        return (d.x, d.history, *value_and_jacfwd(residual, d.x))
    return d.x, d.history
