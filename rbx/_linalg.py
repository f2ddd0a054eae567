"""Small dense linear algebra that fuses well under ``vmap``."""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array

# Up to this size the Cholesky factorisation is unrolled into scalar
# expressions, which XLA fuses into one kernel across a vmapped batch; larger
# systems use LAPACK through jax.scipy.
_UNROLL_MAX = 6


def cholesky_solve(A: Array, b: Array) -> Array:
    """Solve A x = b for symmetric positive definite A by Cholesky, A = L Lᵀ.

    No inverse is formed: forward substitution L y = b, then back substitution
    Lᵀ x = y.

    Args:
        A: SPD matrix, shape ``(n, n)``.
        b: right-hand side, shape ``(n,)``.

    Returns:
        x, shape ``(n,)``. NaN where A is not positive definite.
    """
    n = A.shape[-1]
    if n > _UNROLL_MAX:
        c = jax.scipy.linalg.cho_factor(A, lower=True)
        return jax.scipy.linalg.cho_solve(c, b)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j] - sum(L[j][k] ** 2 for k in range(j))
        L[j][j] = jnp.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j] - sum(L[i][k] * L[j][k] for k in range(j))
            L[i][j] = t / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)
