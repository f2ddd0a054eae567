"""Minimisers of ½ mean(r(z)²) (jit/vmap-safe).

``gauss_newton``: Levenberg–Marquardt with Marquardt's diagonal scaling,

    (JᵀJ + λ diag(JᵀJ)) δz = −Jᵀr,   accept if the cost falls (λ ← λ/3), else λ ← 4λ,

until a step accepted at λ ≤ 10⁻³ (close to Gauss–Newton's) lowers the cost by
less than ``ftol`` of it (or the cost is 0, or λ reaches 10¹⁰ on a rejected step),
for at most ``steps`` iterations;
``lbfgs`` and ``adam``: a fixed number of optax steps through :func:`descend`,
keeping the best finite iterate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._descent import descend

LEAST_SQUARES_METHODS = ("lbfgs", "adam", "gauss_newton")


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
    residual, z0, *, method: str, steps: int, learning_rate: float, ftol: float = 1e-10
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
        ftol: Gauss–Newton stops after a step accepted at λ ≤ 10⁻³ with
            f − f_new ≤ ftol · f. Near the minimum Gauss–Newton's decrease per step
            falls by a constant factor or faster, so the cost left is of the order
            ftol · f: at 10⁻¹⁰ the parameters are within 1 % of their standard errors
            of the minimiser for up to 10⁶ residuals. (Below ~10⁻¹⁰ the test would
            read the rounding of f on a near-zero residual as progress.)

    Returns:
        (z ``(p,)``, the cost after each Gauss–Newton iteration, NaN after it stopped,
        or before each optax step, ``(steps,)``).
    """

    def loss(z):
        r = residual(z)
        return 0.5 * jnp.mean(r**2)

    if method == "gauss_newton":
        steps = int(steps)
        dtype = jnp.result_type(z0)
        eye = jnp.eye(z0.shape[0], dtype=dtype)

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
            lam = jnp.where(first, lam, jnp.where(ok, lam / 3.0, lam * 4.0))
            lam = jnp.clip(lam, 1e-10, 1e10)
            H = J.T @ J
            D = jnp.diag(jnp.diag(H)) + 1e-12 * eye
            trial = z - jnp.linalg.solve(H + lam * D, J.T @ r)
            hist = jnp.where(first, hist, hist.at[k - 1].set(f))
            return z, r, J, f, lam, trial, k + 1, done & ~first, hist

        r0 = jax.eval_shape(residual, z0)
        r0 = jnp.zeros(r0.shape, r0.dtype)
        J0 = jnp.zeros((r0.shape[0], z0.shape[0]), r0.dtype)
        inf, lam0 = jnp.asarray(jnp.inf, dtype), jnp.asarray(1e-3, dtype)
        carry = (z0, r0, J0, inf, lam0, z0, jnp.asarray(0), jnp.asarray(False))
        carry = (*carry, jnp.full((steps,), jnp.nan, dtype))
        if steps > 0:
            carry = jax.lax.while_loop(lambda c: ~c[7] & (c[6] <= steps), body, carry)
        return carry[0], carry[8]

    import optax  # imported where used: `import rbx` stays light

    if method == "lbfgs":
        opt = optax.lbfgs(learning_rate=None if learning_rate <= 0 else learning_rate)
    elif method == "adam":
        opt = optax.adam(learning_rate)
    else:
        raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LEAST_SQUARES_METHODS)}")
    d = descend(loss, z0, opt, steps=steps, keep_best=True)
    return d.x, d.history
