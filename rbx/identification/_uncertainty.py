"""Gauss–Newton uncertainty, identifiability and information criteria.

With J = ∂r/∂θ at the optimum, N residuals and p parameters,

    σ̂² = ‖r‖² / (N − p),   Cov(θ̂) ≈ σ̂² (JᵀJ)⁻¹,   se_i = √Cov_ii,
    95 % interval θ̂_i ± 1.96 se_i,   Corr_ij = Cov_ij / (se_i se_j).

This assumes independent residuals of equal variance; equation-error
residuals of filtered data are correlated over the filter window, so their
intervals are optimistic (use output error with estimated initial states, which
counts every recorded sample once, for calibrated intervals).
**Identifiability**: the singular values of the column-normalised Jacobian
J diag(|θ̂|) (relative sensitivities); a near-zero one marks a combination
of parameters that the data cannot separate, given by the matching right
singular vector (e.g. a pendulum parameterised by m and l separately: only
m·l enters the dynamics).

**Information criteria** (Gaussian residuals, k free parameters including
nuisance ones): AIC = N ln(RSS/N) + 2k, BIC = N ln(RSS/N) + k ln N; lower is
better, differences matter, absolute values do not.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array


class Estimate(NamedTuple):
    """A parameter estimate with its Gauss–Newton uncertainty (a pytree of arrays).

    Attributes:
        theta: θ̂, shape ``(p,)``.
        std_error: standard errors √diag Cov, shape ``(p,)``.
        covariance: σ̂² (JᵀJ)⁺, shape ``(p, p)``.
        correlation: Cov_ij / (se_i se_j), shape ``(p, p)``.
        sigma2: residual variance σ̂² = ‖r‖²/(N − p').
        cost: mean squared residual ‖r‖²/N.
        singular_values: of J diag(|θ̂|), descending, shape ``(p,)``.
        singular_vectors: matching right singular vectors as rows, ``(p, p)``.
        n_residuals: N.
    """

    theta: Array
    std_error: Array
    covariance: Array
    correlation: Array
    sigma2: Array
    cost: Array
    singular_values: Array
    singular_vectors: Array
    n_residuals: Array


def gauss_newton_uncertainty(
    r: Array, J: Array, theta: Array, *, n_residuals=None, n_extra=None
) -> Estimate:
    """Gauss–Newton uncertainty from residuals ``r`` (N,) and Jacobian ``J`` (N, p + e).

    The first p columns of J belong to θ; trailing columns are nuisance
    parameters (estimated window initial states), marginalised by taking the
    θ block of the full covariance. Where JᵀJ (scaled to unit diagonal) is
    singular to working precision (eigenvalues below 10 p ε of the largest),
    the data do not determine a direction: the covariance is the
    pseudo-inverse's on the other directions, and every parameter with a weight
    above 10⁻⁶ in such a direction gets an unbounded (``inf``) standard error —
    not the pseudo-inverse's misleading near-zero one. Those directions also
    show as near-zero singular values.

    Args:
        n_residuals: the number of real residuals N (default ``len(r)``;
            smaller when zero-weight padding rows are included).
        n_extra: the number of real nuisance parameters (default ``J.shape[1] − p``).
    """
    p = theta.shape[0]
    N = r.shape[0] if n_residuals is None else n_residuals
    P = J.shape[1] if n_extra is None else p + n_extra
    sigma2 = jnp.sum(r**2) / jnp.maximum(N - P, 1)
    H = J.T @ J
    d = jnp.sqrt(jnp.maximum(jnp.diag(H), jnp.finfo(H.dtype).tiny))
    Hn = H / d[:, None] / d[None, :]
    lam, V = jnp.linalg.eigh(Hn)
    null = lam <= 10 * Hn.shape[0] * jnp.finfo(H.dtype).eps * jnp.max(lam)
    inv = jnp.where(null, 0.0, 1.0 / jnp.where(null, 1.0, lam))
    cov_full = sigma2 * ((V * inv[None, :]) @ V.T) / d[:, None] / d[None, :]
    cov = cov_full[:p, :p]
    unbounded = jnp.any(null[None, :] & (jnp.abs(V) > 1e-6), axis=1)[:p]
    se = jnp.where(unbounded, jnp.inf, jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0)))
    sd = jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0))  # of the determined part
    corr = cov / jnp.maximum(sd[:, None] * sd[None, :], jnp.finfo(H.dtype).tiny)
    Jt = J[:, :p] * jnp.where(theta != 0, jnp.abs(theta), 1.0)[None, :]
    _, s, vt = jnp.linalg.svd(Jt, full_matrices=False)
    return Estimate(
        theta=theta,
        std_error=se,
        covariance=cov,
        correlation=corr,
        sigma2=sigma2,
        cost=jnp.sum(r**2) / N,
        singular_values=s,
        singular_vectors=vt,
        n_residuals=jnp.asarray(N),
    )


def confidence_interval(est: Estimate, level: float = 0.95):
    """Normal-approximation interval θ̂ ± z se, z = Φ⁻¹((1 + level)/2) (1.96 for 95 %)."""
    z = jax.scipy.special.ndtri(0.5 * (1.0 + level))
    z = jnp.asarray(z, est.theta.dtype)
    return est.theta - z * est.std_error, est.theta + z * est.std_error


def identifiable_combinations(est: Estimate, names, *, rtol: float = 1e-6) -> list[dict]:
    """Parameter combinations the data do not determine: relative singular value < rtol.

    Returns one dict per such direction: ``{"singular_value", "relative",
    "combination": {name: weight}}`` (weights of the unit right singular
    vector in relative units δθ_i/|θ_i|).
    """
    s = np.asarray(est.singular_values)
    vt = np.asarray(est.singular_vectors)
    out = []
    for i, si in enumerate(s):
        rel = si / s[0] if s[0] > 0 else 0.0
        if rel < rtol:
            out.append(
                dict(
                    singular_value=float(si),
                    relative=float(rel),
                    combination={n: float(w) for n, w in zip(names, vt[i], strict=False)},
                )
            )
    return out


def information_criteria(est: Estimate, *, n_extra: int = 0) -> dict:
    """AIC and BIC of a least-squares fit: N ln(RSS/N) + 2k and N ln(RSS/N) + k ln N.

    Args:
        est: the fit (its ``cost`` = RSS/N and ``n_residuals`` = N).
        n_extra: nuisance parameters beyond θ (e.g. estimated initial states).

    Returns:
        ``{"n": N, "k": k, "aic": …, "bic": …}``.
    """
    N = float(est.n_residuals)
    k = int(est.theta.shape[0]) + int(n_extra)
    if not N > k:
        raise ValueError(f"information criteria need more residuals ({N:g}) than parameters ({k})")
    ll = N * float(np.log(max(float(est.cost), np.finfo(float).tiny)))
    return {"n": int(N), "k": k, "aic": ll + 2.0 * k, "bic": ll + k * float(np.log(N))}
