"""Box-constrained QP by projected Newton (the backward-pass QP of control-limited DDP)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array


class BoxQPResult(NamedTuple):
    """Solution of min ½ xᵀHx + gᵀx s.t. lo ≤ x ≤ hi.

    Attributes:
        x: the minimiser, shape ``(m,)``; always inside the box.
        free: mask of the free (not clamped) coordinates, shape ``(m,)``.
        H_free: H with the clamped rows and columns replaced by the identity,
            shape ``(m, m)`` (its inverse restricted to the free set is the
            reduced Hessian inverse that the feedback gain needs).
        iterations: projected-Newton iterations used.
        converged: ‖r‖∞ ≤ ``tolerance`` · s at x (see :func:`box_qp`), the
            bounds ordered (lo ≤ hi) and x finite.
        projected_gradient: ‖r‖∞, r = x − clip(x − ∇f(x), lo, hi) [units of ∇f].
    """

    x: Array
    free: Array
    H_free: Array
    iterations: Array
    converged: Array
    projected_gradient: Array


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


def _traced(*xs) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(xs))


def check_bounds(lower, upper, names=("lower", "upper")) -> None:
    """Raise ValueError unless lower ≤ upper elementwise (after broadcasting; NaN refused).

    Bounds that are traced (inside ``jit`` / ``vmap``) cannot be inspected and pass;
    the solvers then report ``converged = False`` for unordered bounds.
    """
    if _traced(lower, upper):
        return
    lo, hi = np.broadcast_arrays(np.asarray(lower, float), np.asarray(upper, float))
    bad = ~(lo <= hi)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at index {idx}" if idx else ""
        raise ValueError(
            f"{names[0]} must be <= {names[1]} elementwise (no NaN); {names[0]} = "
            f"{lo[idx]!r} > {names[1]} = {hi[idx]!r}{where} ({int(bad.sum())} such entries)"
        )


def _masked_hessian(H, free):
    eye = jnp.eye(H.shape[0], dtype=H.dtype)
    both = free[:, None] & free[None, :]
    return jnp.where(both, H, eye)


def _active(x, grad, lo, hi, d):
    """The ε-active set {i : x_i ≤ lo_i + ε, ∇_i > 0} ∪ {i : x_i ≥ hi_i − ε, ∇_i < 0},
    ε = ‖x − clip(x − D⁻¹∇, lo, hi)‖∞ with D = diag(H) (the scaled projected step)."""
    eps = jnp.max(jnp.abs(x - jnp.clip(x - grad / d, lo, hi)))
    return ((x - lo <= eps) & (grad > 0)) | ((hi - x <= eps) & (grad < 0))


def _face_step(H, grad, act, to_bound):
    """δ with δ_A = to_bound_A and δ_F = −H_FF⁻¹ grad_F (grad already includes H_FA δ_A)."""
    free = ~act
    dF = small_solve(_masked_hessian(H, free), jnp.where(free, -grad, 0.0))
    return jnp.where(free, dF, to_bound)


def _optimality(x, g, H, lo, hi, d):
    """(‖x − clip(x − ∇, lo, hi)‖∞, maxᵢ |wᵢ| / sᵢ) with w = x − clip(x − D⁻¹∇, lo, hi)
    and sᵢ = (|gᵢ| + Σⱼ |Hᵢⱼ xⱼ|) / Dᵢᵢ, the size of the terms of D⁻¹∇ (its rounding level)."""
    grad = g + H @ x
    r = jnp.max(jnp.abs(x - jnp.clip(x - grad, lo, hi)))
    w = jnp.abs(x - jnp.clip(x - grad / d, lo, hi))
    s = (jnp.abs(g) + jnp.abs(H) @ jnp.abs(x)) / d
    ratio = jnp.where(w == 0, 0.0, w / jnp.where(s > 0, s, 1.0) + jnp.where(s > 0, 0.0, jnp.inf))
    return r, jnp.max(ratio)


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
    tolerance: float | None = None,
) -> BoxQPResult:
    """Projected-Newton solution of min_x f(x) = ½ xᵀ H x + gᵀ x subject to lo ≤ x ≤ hi.

    Each iteration, from ∇ = g + H x and D = diag(H) (Bertsekas 1982,
    "Projected Newton methods for optimization problems with simple constraints"):

    1. the ε-active set A = {i : x_i ≤ lo_i + ε, ∇_i > 0} ∪ {i : x_i ≥ hi_i − ε, ∇_i < 0},
       ε = ‖x − clip(x − D⁻¹∇, lo, hi)‖∞: the coordinates at *or near* a bound
       with the gradient pushing outwards (ε → 0 at the solution, where A is
       the clamped set), b_A those bounds, F the free rest;
    2. search arcs x(s) = clip(x + s δ, lo, hi), s ∈ {1, ½, …, 2^(1−n_steps)}, along
       * Bertsekas' direction δ_F = −H_FF⁻¹ ∇_F, δ_A = b_A − x_A − D_A⁻¹ ∇_A;
       * the face steps to the minimiser of f with x_W = b_W on a working set W,
         δ_W = b_W − x_W, δ_F = −H_FF⁻¹ (∇_F + H_FW δ_W), first for W = A and
         then m − 1 times with W grown by the first bound that the last face
         step crosses (the primal active-set sequence, one constraint at a time);
       * the scaled gradient δ = −D⁻¹∇;
    3. x ← the candidate of least f among those with a decrease
       f(x) − f(x(s)) > 0 and ≥ a ∇ᵀ(x − x(s)) (Armijo along the arc). The
       gradient arc has one for small s unless x is stationary, and at the
       solution's active set the face step is exact, so the iteration ends in
       a few steps at the minimiser up to rounding.

    Convergence test: maxᵢ |wᵢ| / sᵢ ≤ ``tolerance`` with w = x − clip(x − D⁻¹∇, lo, hi)
    (w = 0 exactly at the minimiser) and sᵢ = (|gᵢ| + Σⱼ |Hᵢⱼ xⱼ|) / Hᵢᵢ the size
    of the terms of D⁻¹∇ᵢ, i.e. every coordinate's gradient is at its rounding
    level, or the coordinate is on a bound that its gradient pushes against
    (a coordinate near its bound is not accepted as on it), whatever the
    conditioning of H. ``tolerance`` defaults to 1000 × the machine epsilon of
    the dtype. It stops when the test holds, when no candidate decreases f,
    or after ``max_iterations``; ``converged`` is the test at the returned x
    (and lo ≤ hi, x finite), ``projected_gradient`` = ‖x − clip(x − ∇, lo, hi)‖∞.

    H must be symmetric positive definite (the caller regularises); bounds may
    be infinite. For m = 1 the clipped minimiser clip(−g/H, lo, hi) is
    returned directly. Concrete bounds with lo > hi (or NaN) raise
    ValueError; traced ones give ``converged = False``. Shapes: H ``(m, m)``,
    g, lo, hi, x0 ``(m,)``; the result keeps the dtype of H and g.
    """
    check_bounds(lo, hi, ("lo", "hi"))
    dtype = jnp.result_type(H, g)
    H = jnp.asarray(H, dtype)
    g = jnp.asarray(g, dtype)
    lo = jnp.broadcast_to(jnp.asarray(lo, dtype), g.shape)
    hi = jnp.broadcast_to(jnp.asarray(hi, dtype), g.shape)
    tol = 1e3 * float(jnp.finfo(dtype).eps) if tolerance is None else float(tolerance)
    ordered = jnp.all(lo <= hi)

    def result(x, it):
        grad = g + H @ x
        d = jnp.diagonal(H)
        free = ~_active(x, grad, lo, hi, jnp.where(d > 0, d, 1.0))
        r, rel = _optimality(x, g, H, lo, hi, jnp.where(d > 0, d, 1.0))
        conv = ordered & jnp.all(jnp.isfinite(x)) & (rel <= tol)
        return BoxQPResult(x, free, _masked_hessian(H, free), it, conv, r)

    if H.shape[0] == 1:  # exact: the clipped minimiser of a convex parabola
        x = jnp.clip(-g / H[0, 0], lo, hi)
        x = jnp.where(jnp.isfinite(x), x, jnp.clip(jnp.zeros_like(x), lo, hi))
        out = result(x, jnp.asarray(1))
        return out._replace(converged=out.converged & (H[0, 0] > 0))
    d = jnp.diagonal(H)
    d = jnp.where(d > 0, d, 1.0)
    steps = 0.5 ** jnp.arange(n_steps, dtype=dtype)

    def arc(x, grad, delta):
        """Candidates along clip(x + s δ) and their decrease (−inf where not acceptable)."""
        cand = jnp.clip(x[None] + steps[:, None] * delta[None], lo, hi)
        dx = cand - x[None]
        dec = -(dx @ grad + 0.5 * jnp.einsum("si,ij,sj->s", dx, H, dx))
        ok = (dec > 0) & (dec >= armijo * (-(dx @ grad))) & jnp.all(jnp.isfinite(cand), axis=1)
        return cand, jnp.where(ok, dec, -jnp.inf)

    def body(carry):
        x, it, _ = carry
        grad = g + H @ x
        act = _active(x, grad, lo, hi, d)
        bound = jnp.where(grad > 0, lo, hi)
        to_bound = jnp.where(act, bound - x, 0.0)
        newton = _face_step(H, grad, act, to_bound)
        bertsekas = newton + jnp.where(act, -grad / d, 0.0)
        face = _face_step(H, grad + H @ to_bound, act, to_bound)
        # faces growing by the first bound that their step crosses (primal active set)
        dirs = [bertsekas, face]
        work, tb, step = act, to_bound, face
        for _ in range(x.shape[0] - 1):
            full = x + step
            cross = ((full < lo) | (full > hi)) & ~work
            t = jnp.where(cross, (jnp.clip(full, lo, hi) - x) / jnp.where(cross, step, 1.0), 2.0)
            first = cross & (jnp.arange(x.shape[0]) == jnp.argmin(t))
            tb = jnp.where(first, jnp.where(full < lo, lo, hi) - x, tb)
            work = work | first
            step = _face_step(H, grad + H @ tb, work, tb)
            dirs.append(step)
        dirs.append(-grad / d)
        cands, decs = zip(*(arc(x, grad, dl) for dl in dirs), strict=True)
        cand, dec = jnp.concatenate(cands), jnp.concatenate(decs)
        best = jnp.argmax(dec)
        moved = dec[best] > -jnp.inf
        x_new = jnp.where(moved, cand[best], x)
        _, rel = _optimality(x_new, g, H, lo, hi, d)
        return x_new, it + 1, (~moved) | (rel <= tol)

    def cond(carry):
        _, it, done = carry
        return (~done) & (it < max_iterations)

    x = jnp.clip(jnp.asarray(x0, dtype), lo, hi)
    x = jnp.where(jnp.isfinite(x), x, jnp.clip(jnp.zeros_like(x), lo, hi))
    _, rel = _optimality(x, g, H, lo, hi, d)
    x, it, _ = jax.lax.while_loop(cond, body, (x, jnp.asarray(0), rel <= tol))
    return result(x, it)
