"""Small dense linear algebra that fuses well under ``vmap``."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from ._fence import fence, runtime_one
from ._types import Array

# Up to this size the factorisation is unrolled into scalar expressions, which
# XLA fuses into one loop kernel across a vmapped batch; larger systems use
# LAPACK through jax.lax.linalg.
_UNROLL_MAX = 6


def ldl_solve_scalars(
    A: Sequence[Sequence[Array]], b: Sequence[Array], *, fence_like: Array | None = None
) -> list[Array]:
    """Solve A x = b for SPD A given entry by entry, by square-root-free Cholesky.

        A = L D Lᵀ  (L unit lower triangular, D = diag(d), d_j > 0 iff A is SPD)
        L y = b,   x = L⁻ᵀ D⁻¹ y

    Unrolled over the entries (``A[i][j]`` and ``b[i]`` are scalars or
    batches of scalars): no inverse, no square root, one reciprocal per
    pivot. Used for small systems, where it compiles to a single fused loop.

    Args:
        A: n×n nested sequence (or array) of entries; only the lower triangle is read.
        b: length-n sequence of entries.
        fence_like: an input array; when given, each column of L, each pivot
            and each solved entry is stored once (:func:`rbx.core._fence.fence`)
            instead of XLA recomputing it in every later entry: pays from about
            n = 5, or when the entries of A are themselves long expressions.

    Returns:
        x as a list of n entries. NaN where a pivot d_j ≤ 0 (A not positive definite).
    """
    n = len(b)
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    r = [None] * n
    if fence_like is None:
        keep = lambda t: t  # noqa: E731
    else:
        one = runtime_one(fence_like)
        keep = lambda t: fence(t, one)  # noqa: E731
    for j in range(n):
        d[j] = A[j][j] - sum(L[j][k] * L[j][k] * d[k] for k in range(j))
        r[j] = 1.0 / d[j]
        for i in range(j + 1, n):
            L[i][j] = (A[i][j] - sum(L[i][k] * L[j][k] * d[k] for k in range(j))) * r[j]
        below = range(j + 1, n)
        d[j], r[j], *column = keep([d[j], r[j], *(L[i][j] for i in below)])
        for i, lij in zip(below, column, strict=True):
            L[i][j] = lij
    y = [None] * n
    for i in range(n):
        y[i] = keep(b[i] - sum(L[i][k] * y[k] for k in range(i)))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = keep(y[i] * r[i] - sum(L[k][i] * x[k] for k in range(i + 1, n)))
    ok = d[0] > 0
    for j in range(1, n):
        ok = ok & (d[j] > 0)
    return [jnp.where(ok, xi, jnp.nan) for xi in x]


def cholesky_solve(A: Array, b: Array) -> Array:
    """Solve A x = b for symmetric positive definite A by Cholesky.

    No inverse is formed. For n ≤ 6 the square-root-free form A = L D Lᵀ is
    unrolled into scalar expressions (:func:`ldl_solve_scalars`); larger
    systems use LAPACK's A = L Lᵀ and two triangular solves (:func:`lapack_cholesky_solve`).

    Args:
        A: SPD matrix, shape ``(n, n)``.
        b: right-hand side, shape ``(n,)``.

    Returns:
        x, shape ``(n,)``, dtype of ``A`` and ``b``. NaN where A is not
        positive definite.
    """
    n = A.shape[-1]
    if n > _UNROLL_MAX:
        return lapack_cholesky_solve(A, b)
    return jnp.stack(ldl_solve_scalars(A, b))


def lapack_cholesky_solve(A: Array, b: Array) -> Array:
    """x = A⁻¹ b for SPD A ``(n, n)``, b ``(n,)``: A = L Lᵀ (LAPACK), L y = b, Lᵀ x = y.

    The operations of ``jax.scipy.linalg.cho_solve``, through ``jax.lax.linalg``
    (which, unlike ``jax.scipy``, does not import SciPy on first use). NaN where A
    is not positive definite.
    """
    L = jnp.linalg.cholesky(A)
    y = jax.lax.linalg.triangular_solve(L, b[:, None], left_side=True, lower=True)
    x = jax.lax.linalg.triangular_solve(L, y, left_side=True, lower=True, transpose_a=True)
    return x[:, 0]
