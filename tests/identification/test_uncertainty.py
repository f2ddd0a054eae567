"""Gauss–Newton uncertainty and information criteria against textbook linear regression."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import rbx


@pytest.fixture(scope="module")
def regression():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(200, 3)) * np.array([1.0, 10.0, 0.1])
    theta = np.array([0.5, -2.0, 3.0])
    y = A @ theta + 0.1 * rng.normal(size=200)
    th_hat = np.linalg.lstsq(A, y, rcond=None)[0]
    return A, y, th_hat


def test_covariance_is_ordinary_least_squares(regression):
    """Cov = s² (AᵀA)⁻¹, s² = RSS/(N − p) (statsmodels' and every textbook's OLS)."""
    A, y, th = regression
    r = y - A @ th
    est = rbx.identification.gauss_newton_uncertainty(
        jnp.asarray(r), jnp.asarray(-A), jnp.asarray(th)
    )
    assert isinstance(est, rbx.identification.Estimate)
    s2 = r @ r / (200 - 3)
    cov = s2 * np.linalg.inv(A.T @ A)
    np.testing.assert_allclose(est.covariance, cov, rtol=1e-10)
    np.testing.assert_allclose(est.std_error, np.sqrt(np.diag(cov)), rtol=1e-10)
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    np.testing.assert_allclose(est.correlation, corr, rtol=1e-10, atol=1e-14)
    lo, hi = rbx.identification.confidence_interval(est, 0.9)
    z = stats.norm.ppf(0.95)
    np.testing.assert_allclose(hi - th, z * np.sqrt(np.diag(cov)), rtol=1e-10)
    np.testing.assert_allclose(th - lo, z * np.sqrt(np.diag(cov)), rtol=1e-10)


def test_nuisance_columns_are_marginalised(regression):
    """The θ block of the full covariance, as if the nuisance were estimated jointly."""
    A, y, th = regression
    r = y - A @ th
    est = rbx.identification.gauss_newton_uncertainty(
        jnp.asarray(r), jnp.asarray(-A), jnp.asarray(th[:2])
    )
    cov = (r @ r / 197) * np.linalg.inv(A.T @ A)
    np.testing.assert_allclose(est.covariance, cov[:2, :2], rtol=1e-10)


def test_information_criteria_match_their_definitions(regression):
    A, y, th = regression
    r = y - A @ th
    est = rbx.identification.gauss_newton_uncertainty(
        jnp.asarray(r), jnp.asarray(-A), jnp.asarray(th)
    )
    ic = rbx.identification.information_criteria(est, n_extra=2)
    N, rss = 200, r @ r
    assert ic["n"] == 200 and ic["k"] == 5
    np.testing.assert_allclose(ic["aic"], N * np.log(rss / N) + 10, rtol=1e-12)
    np.testing.assert_allclose(ic["bic"], N * np.log(rss / N) + 5 * np.log(N), rtol=1e-12)
    # Gaussian log-likelihood form: AIC = 2k − 2 ln L̂ − N(1 + ln 2π)
    ll = stats.norm.logpdf(r, scale=np.sqrt(rss / N)).sum()
    np.testing.assert_allclose(ic["aic"], 2 * 5 - 2 * ll - N * (1 + np.log(2 * np.pi)), rtol=1e-10)
    small = est._replace(n_residuals=jnp.asarray(4))
    with pytest.raises(ValueError, match="more residuals"):
        rbx.identification.information_criteria(small, n_extra=2)


def test_a_direction_the_data_do_not_determine_has_unbounded_errors(regression):
    """Two columns that only enter as a sum (θ₁ + θ₂): their standard errors are inf, not
    the pseudo-inverse's small ones; the third parameter keeps its OLS error (as if the sum
    were one parameter), and the singular values show the null direction."""
    A, y, _ = regression
    B = np.column_stack([A[:, 0], A[:, 0], A[:, 2]])
    th = np.linalg.lstsq(B, y, rcond=None)[0]
    r = y - B @ th
    est = rbx.identification.gauss_newton_uncertainty(
        jnp.asarray(r), jnp.asarray(-B), jnp.asarray(th)
    )
    assert np.isinf(est.std_error[0]) and np.isinf(est.std_error[1])
    C = B[:, [0, 2]]
    s2 = r @ r / (200 - 3)
    se3 = np.sqrt(s2 * np.linalg.inv(C.T @ C)[1, 1])  # s² counts the three columns
    np.testing.assert_allclose(est.std_error[2], se3, rtol=1e-8)
    assert float(est.singular_values[-1] / est.singular_values[0]) < 1e-12
