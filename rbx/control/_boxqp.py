"""Box-constrained QP by projected Newton (the backward-pass QP of control-limited DDP)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._types import Array


class BoxQPResult(NamedTuple):
    """Solution of min ½ xᵀHx + gᵀx s.t. lo ≤ x ≤ hi.

    Attributes:
        x: the minimiser, shape ``(m,)``.
        free: mask of the free (not clamped) coordinates, shape ``(m,)``.
        H_free: H with the clamped rows and columns replaced by the identity,
            shape ``(m, m)`` (its inverse restricted to the free set is the
            reduced Hessian inverse that the feedback gain needs).
        iterations: projected-Newton iterations used.
    """

    x: Array
    free: Array
    H_free: Array
    iterations: Array


def small_solve(H: Array, b: Array) -> Array:
    """H⁻¹ b for a small square H: closed forms for sizes 1 and 2 (no LAPACK call), else LU."""
    m = H.shape[0]
    if m == 1:
        return b / H[0, 0]
    if m == 2:
        det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
        inv = jnp.stack([jnp.stack([H[1, 1], -H[0, 1]]), jnp.stack([-H[1, 0], H[0, 0]])]) / det
        return inv @ b
    return jnp.linalg.solve(H, b)


def is_positive_definite(H: Array) -> Array:
    """Whether the small symmetric H is positive definite (leading minors; Cholesky if m > 2)."""
    m = H.shape[0]
    if m == 1:
        return H[0, 0] > 0
    if m == 2:
        return (H[0, 0] > 0) & (H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0] > 0)
    return jnp.all(jnp.isfinite(jnp.linalg.cholesky(H)))


def _clamped(x, grad, lo, hi):
    return ((x <= lo) & (grad > 0)) | ((x >= hi) & (grad < 0))


def _masked_hessian(H, free):
    eye = jnp.eye(H.shape[0], dtype=H.dtype)
    both = free[:, None] & free[None, :]
    return jnp.where(both, H, eye)


def box_qp(
    H: Array,
    g: Array,
    lo: Array,
    hi: Array,
    x0: Array,
    *,
    max_iterations: int = 20,
    n_steps: int = 12,
    armijo: float = 0.1,
) -> BoxQPResult:
    """Projected-Newton solution of min_x ½ xᵀ H x + gᵀ x subject to lo ≤ x ≤ hi.

    Each iteration (Bertsekas 1982; the variant of Tassa, Mansard & Todorov
    2014, "Control-limited differential dynamic programming"):

    1. ∇ = g + H x; the clamped set C = {i : x_i = lo_i, ∇_i > 0} ∪ {i : x_i = hi_i, ∇_i < 0},
       the free set F its complement;
    2. Newton step on the free set, δ_F = −H_FF⁻¹ ∇_F, δ_C = 0;
    3. projected backtracking: x ← clip(x + s δ, lo, hi) for the largest
       s ∈ {1, ½, ¼, …} with f(x) − f(x_s) ≥ a ∇ᵀ(x − x_s) (Armijo along the
       projection arc).

    It stops when ‖∇_F‖ ≤ 1e-13 (1 + ‖g‖), when no step decreases f, or
    after ``max_iterations``. H must be positive definite on the free set
    (the caller regularises). Works for infinite bounds. For m = 1 the
    clipped minimiser clip(−g/H, lo, hi) is returned directly. Shapes: H ``(m, m)``,
    g, lo, hi, x0 ``(m,)``.
    """
    dtype = jnp.result_type(H, g)
    lo = jnp.asarray(lo, dtype)
    hi = jnp.asarray(hi, dtype)
    if H.shape[0] == 1:  # exact: the clipped minimiser of a convex parabola
        x = jnp.clip(-g / H[0, 0], lo, hi)
        free = (x > lo) & (x < hi)
        return BoxQPResult(x, free, _masked_hessian(H, free), jnp.asarray(1))
    f = lambda x: 0.5 * x @ H @ x + g @ x
    steps = 0.5 ** jnp.arange(n_steps, dtype=dtype)
    gscale = 1.0 + jnp.linalg.norm(g)

    def body(carry):
        x, it, _ = carry
        grad = g + H @ x
        free = ~_clamped(x, grad, lo, hi)
        Hf = _masked_hessian(H, free)
        delta = jnp.where(free, -small_solve(Hf, jnp.where(free, grad, 0.0)), 0.0)
        cand = jnp.clip(x[None] + steps[:, None] * delta[None], lo, hi)
        fx = f(x)
        fc = jax.vmap(f)(cand)
        decrease = fx - fc
        ok = decrease >= armijo * ((x[None] - cand) @ grad)
        ok = ok & (decrease > 0)
        first = jnp.argmax(ok)
        any_ok = jnp.any(ok)
        x_new = jnp.where(any_ok, cand[first], x)
        small = jnp.linalg.norm(jnp.where(free, grad, 0.0)) <= 1e-13 * gscale
        done = small | ~any_ok
        return jnp.where(small, x, x_new), it + 1, done

    def cond(carry):
        _, it, done = carry
        return (~done) & (it < max_iterations)

    x = jnp.clip(jnp.asarray(x0, dtype), lo, hi)
    x, it, _ = jax.lax.while_loop(cond, body, (x, jnp.asarray(0), jnp.asarray(False)))
    grad = g + H @ x
    free = ~_clamped(x, grad, lo, hi)
    return BoxQPResult(x, free, _masked_hessian(H, free), it)
