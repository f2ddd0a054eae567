"""Fixed-iteration minimisers of ½ mean(r(z)²) (jit/vmap-safe).

``gauss_newton``: Levenberg–Marquardt with Marquardt's diagonal scaling,

    (JᵀJ + λ diag(JᵀJ)) δz = −Jᵀr,   accept if the cost falls (λ ← λ/3), else λ ← 4λ;

``lbfgs`` and ``adam``: optax's through :func:`descend`, keeping the best finite
iterate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._descent import descend

LEAST_SQUARES_METHODS = ("lbfgs", "adam", "gauss_newton")


def least_squares(residual, z0, *, method: str, steps: int, learning_rate: float):
    """Minimise ½ mean(residual(z)²) over z ``(p,)`` in ``steps`` iterations.

    Args:
        residual: ``r(z) -> (N,)``.
        z0: start, shape ``(p,)``.
        method: ``"gauss_newton"``, ``"lbfgs"`` or ``"adam"``.
        steps: iterations (static).
        learning_rate: Adam's step size; L-BFGS's fixed step when > 0 (its line search
            when ≤ 0); unused by Gauss–Newton.

    Returns:
        (z ``(p,)``, the cost after each Gauss–Newton iteration or before each optax
        step, ``(steps,)``).
    """

    def loss(z):
        r = residual(z)
        return 0.5 * jnp.mean(r**2)

    if method == "gauss_newton":

        def body(carry, _):
            z, lam, f = carry
            r = residual(z)
            J = jax.jacfwd(residual)(z)
            H = J.T @ J
            g = J.T @ r
            D = jnp.diag(jnp.diag(H)) + 1e-12 * jnp.eye(z.shape[0], dtype=z.dtype)
            dz = -jnp.linalg.solve(H + lam * D, g)
            z_new = z + dz
            f_new = loss(z_new)
            ok = jnp.isfinite(f_new) & (f_new < f)
            z = jnp.where(ok, z_new, z)
            f = jnp.where(ok, f_new, f)
            lam = jnp.clip(jnp.where(ok, lam / 3.0, lam * 4.0), 1e-10, 1e10)
            return (z, lam, f), f

        f0 = loss(z0)
        (z, _, _), hist = jax.lax.scan(
            body, (z0, jnp.asarray(1e-3, z0.dtype), f0), None, length=steps
        )
        return z, hist

    import optax  # imported where used: `import rbx` stays light

    if method == "lbfgs":
        opt = optax.lbfgs(learning_rate=None if learning_rate <= 0 else learning_rate)
    elif method == "adam":
        opt = optax.adam(learning_rate)
    else:
        raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LEAST_SQUARES_METHODS)}")
    d = descend(loss, z0, opt, steps=steps, keep_best=True)
    return d.x, d.history
