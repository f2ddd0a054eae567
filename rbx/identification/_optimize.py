"""Fixed-iteration minimisers of ½‖r(z)‖²/N (jit/vmap-safe) and a compiled-solver cache.

``gauss_newton``: Levenberg–Marquardt with Marquardt's diagonal scaling,

    (JᵀJ + λ diag(JᵀJ)) δz = −Jᵀr,   accept if the cost falls (λ ← λ/3), else λ ← 4λ;

``lbfgs`` and ``adam``: optax's, keeping the best finite iterate.
:func:`adam_descent` runs a fixed number of Adam steps on any scalar loss.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def adam_descent(loss, x0, *, steps: int, learning_rate: float):
    """``steps`` Adam steps on a scalar ``loss(x)`` (any pytree x) in one ``lax.scan``.

    Returns:
        (the last iterate, the loss before each step, shape ``(steps,)``).
    """
    import optax  # imported where used: `import rbx` stays light

    opt = optax.adam(learning_rate)

    def step(carry, _):
        x, state = carry
        f, g = jax.value_and_grad(loss)(x)
        u, state = opt.update(g, state, x)
        return (optax.apply_updates(x, u), state), f

    (x, _), history = jax.lax.scan(step, (x0, opt.init(x0)), None, length=steps)
    return x, history


def minimise(residual, z0, *, method: str, steps: int, learning_rate: float):
    """Minimise ½‖residual(z)‖²/N with a fixed number of iterations (jit/vmap-safe)."""
    import optax

    def loss(z):
        r = residual(z)
        return 0.5 * jnp.mean(r**2)

    if method == "gauss_newton":
        # Levenberg–Marquardt with Marquardt's diagonal scaling.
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

    if method == "lbfgs":
        opt = optax.lbfgs(learning_rate=None if learning_rate <= 0 else learning_rate)
        value_and_grad = optax.value_and_grad_from_state(loss)
    elif method == "adam":
        opt = optax.adam(learning_rate)
        value_and_grad = None
    else:
        raise ValueError(f"unknown method {method!r}; allowed: lbfgs, adam, gauss_newton")

    def step(carry, _):
        z, state, best_z, best_f = carry
        if value_and_grad is not None:
            f, g = value_and_grad(z, state=state)
            updates, state_new = opt.update(g, state, z, value=f, grad=g, value_fn=loss)
        else:
            f, g = jax.value_and_grad(loss)(z)
            updates, state_new = opt.update(g, state, z)
        z_new = optax.apply_updates(z, updates)
        finite = jnp.all(jnp.isfinite(z_new)) & jnp.isfinite(f)
        better = finite & (f < best_f)
        best_z = jnp.where(better, z, best_z)
        best_f = jnp.where(better, f, best_f)
        z_new = jnp.where(finite, z_new, best_z)
        state_new = jax.tree.map(lambda a, b: jnp.where(finite, a, b), state_new, state)
        return (z_new, state_new, best_z, best_f), f

    carry0 = (z0, opt.init(z0), z0, jnp.asarray(jnp.inf, z0.dtype))
    (z, _, best_z, best_f), hist = jax.lax.scan(step, carry0, None, length=steps)
    f_last = loss(z)
    z = jnp.where(f_last <= best_f, z, best_z)
    return z, hist


@functools.lru_cache(maxsize=64)
def _jitted_cached(factory, system, param, options):
    return jax.jit(factory(system, param, **dict(options)))


def jitted_solver(factory, system, param, **options):
    """``jax.jit(factory(system, param, **options))``, built once per static configuration.

    Repeated fits with the same model (cross-validation folds, seeds) then reuse
    one compiled solver instead of recompiling a fresh closure per call.
    """
    return _jitted_cached(factory, system, param, tuple(sorted(options.items())))
