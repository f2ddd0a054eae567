"""rbx.core.descend, the one optax loop, against closed forms and a hand-written loop."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rbx.core import descend, least_squares, robust_residual, value_and_jacfwd


def _quadratic(a):
    return lambda x: 0.5 * jnp.sum((x - a) ** 2)


def test_fixed_steps_equal_the_plain_optax_loop():
    a = jnp.array([1.0, -2.0, 0.5])
    loss, opt, x = _quadratic(a), optax.adam(0.05), jnp.zeros(3)
    d = descend(loss, x, opt, steps=40)
    state, hist = opt.init(x), []
    for _ in range(40):
        f, g = jax.value_and_grad(loss)(x)
        hist.append(f)
        u, state = opt.update(g, state, x)
        x = optax.apply_updates(x, u)
    np.testing.assert_allclose(d.x, x, rtol=1e-14)
    np.testing.assert_allclose(d.history, hist, rtol=1e-14)
    assert int(d.iterations) == 40 and d.history.shape == d.gradient_norms.shape == (40,)
    assert float(d.value) == pytest.approx(float(loss(x)), rel=1e-14)
    assert float(d.gradient_norm) == pytest.approx(float(jnp.max(jnp.abs(x - a))), rel=1e-14)


def test_gradient_descent_iterate_and_its_derivative_in_closed_form():
    # sgd on ½(x − a)² with step η: x_K = a + (x₀ − a)(1 − η)^K, so ∂x_K/∂a = 1 − (1 − η)^K
    eta, K = 0.1, 25

    def xk(a):
        return descend(_quadratic(a), jnp.zeros(()), optax.sgd(eta), steps=K).x

    a = 0.7
    assert float(xk(a)) == pytest.approx(a * (1 - (1 - eta) ** K), rel=1e-13)
    assert float(jax.grad(xk)(a)) == pytest.approx(1 - (1 - eta) ** K, rel=1e-13)


def test_lbfgs_stops_at_the_gradient_tolerance_on_rosenbrock():
    def rosenbrock(x):
        return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)

    d = descend(rosenbrock, jnp.array([-1.2, 1.0, 0.5]), optax.lbfgs(), steps=500, tolerance=1e-9)
    np.testing.assert_allclose(d.x, 1.0, atol=1e-8)  # the minimiser (1, 1, 1)
    assert float(d.gradient_norm) <= 1e-9
    k = int(d.iterations)
    assert 0 < k < 500
    assert np.all(np.isfinite(d.history[:k])) and np.all(np.isnan(d.history[k:]))


def test_projection_gives_the_clipped_minimiser_of_a_separable_quadratic():
    a = jnp.array([2.0, -3.0, 0.2])
    d = descend(
        _quadratic(a), jnp.zeros(3), optax.sgd(0.5), steps=60, project=lambda x: jnp.clip(x, -1, 1)
    )
    np.testing.assert_allclose(d.x, jnp.clip(a, -1, 1), atol=1e-12)


def test_keep_best_undoes_a_step_into_nan_and_returns_the_best_finite_iterate():
    # √x (x > 0) has its minimum at the wall x = 0: a large step lands at x < 0 where the
    # loss is NaN; the step is undone and the best finite iterate is returned
    def loss(x):
        return jnp.sqrt(x[0]) + 0.0 * x[1]

    x0 = jnp.array([1.0, 0.0])
    plain = descend(loss, x0, optax.sgd(4.0), steps=5)
    assert not np.all(np.isfinite(plain.x))  # what the guard is for
    d = descend(loss, x0, optax.sgd(4.0), steps=5, keep_best=True)
    assert np.all(np.isfinite(d.x)) and np.isfinite(float(d.value))
    assert float(d.value) <= float(np.nanmin(np.asarray(d.history)))
    assert float(d.value) == pytest.approx(float(loss(d.x)), rel=1e-15)


def test_pytrees_and_float32_are_kept():
    a = {"w": jnp.ones((2, 2), jnp.float32), "b": jnp.zeros(3, jnp.float32)}
    x0 = jax.tree.map(lambda v: v + 1.0, a)
    d = descend(lambda t: sum(jnp.sum((t[k] - a[k]) ** 2) for k in t), x0, optax.adam(0.1), steps=5)
    assert all(v.dtype == jnp.float32 for v in jax.tree.leaves(d.x))
    assert d.history.dtype == d.value.dtype == jnp.float32


@pytest.mark.parametrize("method", ["gauss_newton", "lbfgs", "adam"])
def test_least_squares_fits_a_line(method):
    t = jnp.linspace(0.0, 1.0, 20)
    y = 2.0 * t - 0.5

    def residual(z):
        return z[0] * t + z[1] - y

    steps, lr = {"gauss_newton": (20, 0.0), "lbfgs": (50, 0.0), "adam": (3000, 0.05)}[method]
    z, hist = least_squares(residual, jnp.zeros(2), method=method, steps=steps, learning_rate=lr)
    np.testing.assert_allclose(z, [2.0, -0.5], atol={"adam": 1e-4}.get(method, 1e-9))
    assert hist.shape == (steps,)
    if method == "gauss_newton":  # stops once converged: NaN after the last iteration
        k = int(np.sum(np.isfinite(hist)))
        assert 1 <= k < steps and np.all(np.isnan(hist[k:]))


def test_gauss_newton_on_a_nonzero_residual_reaches_the_normal_equations():
    # exponential fit to noisy data: the minimiser solves Jᵀr = 0 (checked against the
    # fixed-step result of many more iterations and scipy-free normal equations)
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 2.0, 200)
    y = 1.5 * np.exp(-0.8 * t) + 0.01 * rng.standard_normal(t.size)

    def residual(z):
        return z[0] * jnp.exp(-z[1] * t) - y

    z, hist = least_squares(
        residual, jnp.array([1.0, 0.1]), method="gauss_newton", steps=100, learning_rate=0.0
    )
    r, J = value_and_jacfwd(residual, z)
    g = J.T @ r
    assert float(jnp.max(jnp.abs(g))) <= 1e-8 * float(jnp.linalg.norm(J) * jnp.linalg.norm(r))
    assert int(np.sum(np.isfinite(hist))) < 100


def test_value_and_jacfwd_equals_the_two_calls():
    def f(x):
        return jnp.stack([jnp.sin(x[0]) * x[1], x[0] ** 3, jnp.exp(x[1])])

    x = jnp.array([0.3, -1.2])
    y, J = value_and_jacfwd(f, x)
    np.testing.assert_array_equal(y, f(x))
    np.testing.assert_allclose(J, jax.jacfwd(f)(x), rtol=1e-15)


def test_least_squares_names_a_wrong_method():
    with pytest.raises(ValueError, match="unknown method 'newton'; allowed: lbfgs, adam"):
        least_squares(lambda z: z, jnp.zeros(1), method="newton", steps=1, learning_rate=0.0)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_residual_squares_to_twice_the_loss_with_finite_gradients(loss):
    """r̃² = 2ρ(r) against the closed forms; r̃ ≈ r near 0; dr̃/dr finite at 0 and ±δ."""
    delta = 0.7
    r = jnp.array([-5.0, -delta, -0.3, -1e-9, 0.0, 1e-9, 0.3, delta, 5.0])
    rt = robust_residual(r, loss, delta)
    a = np.abs(np.asarray(r))
    if loss == "huber":
        rho = np.where(a <= delta, a**2 / 2, delta * (a - delta / 2))
    else:
        rho = delta**2 / 2 * np.log1p((a / delta) ** 2)
    np.testing.assert_allclose(np.asarray(rt) ** 2, 2 * rho, rtol=1e-12, atol=1e-30)
    assert np.all(np.sign(rt) == np.sign(r))
    g = jax.vmap(jax.grad(lambda x: robust_residual(x, loss, delta)))(r)
    assert np.all(np.isfinite(g)) and float(g[4]) == pytest.approx(1.0, abs=1e-12)
    # the pull 2 r̃ dr̃/dr = ρ'(r): Huber's is clipped at δ, Cauchy's falls back to 0
    pull = np.asarray(rt * g)
    if loss == "huber":
        np.testing.assert_allclose(pull, np.clip(np.asarray(r), -delta, delta), rtol=1e-12)
    else:
        np.testing.assert_allclose(pull, np.asarray(r) / (1 + (a / delta) ** 2), rtol=1e-12)
    assert robust_residual(r, "squared", delta) is r
    with pytest.raises(ValueError, match="unknown loss 'l1'"):
        robust_residual(r, "l1", delta)


def test_a_robust_loss_keeps_a_line_fit_from_following_gross_outliers():
    """y = 2x + 1 with N(0, 0.05) noise and 10 % of the points off by +5: least squares
    is pulled away, Huber and Cauchy (δ from the noise) stay within 0.05 of the line."""
    rng = np.random.default_rng(0)
    x = jnp.asarray(np.linspace(-1, 1, 200))
    y = 2 * x + 1 + 0.05 * rng.standard_normal(200) + 5.0 * (rng.uniform(size=200) < 0.1)
    fits = {}
    for loss in ("squared", "huber", "cauchy"):
        delta = 1.345 * 0.05 if loss == "huber" else 2.385 * 0.05

        def res(z, loss=loss, delta=delta):
            return robust_residual(y - z[0] * x - z[1], loss, delta)

        fits[loss], _ = least_squares(
            res, jnp.zeros(2), method="gauss_newton", steps=60, learning_rate=0.0
        )
    assert abs(float(fits["squared"][1]) - 1) > 0.3
    for loss in ("huber", "cauchy"):
        np.testing.assert_allclose(fits[loss], [2.0, 1.0], atol=0.05 if loss == "huber" else 0.02)


@pytest.mark.parametrize("method", ["gauss_newton", "lbfgs"])
def test_least_squares_returns_the_residual_and_jacobian_at_its_answer(method):
    """return_jacobian: r(z) and ∂r/∂z at the returned z, as value_and_jacfwd gives them
    (Gauss–Newton hands over its last accepted trial's; the optax methods evaluate)."""
    t = jnp.linspace(0.0, 1.0, 30)
    y = 2.0 * jnp.exp(-1.3 * t) + 0.01 * jnp.sin(40 * t)

    def res(z):
        return y - z[0] * jnp.exp(-z[1] * t)

    z, _, r, J = least_squares(
        res,
        jnp.array([1.0, 1.0]),
        method=method,
        steps=40,
        learning_rate=0.0,
        return_jacobian=True,
    )
    r_ref, J_ref = value_and_jacfwd(res, z)
    np.testing.assert_allclose(r, r_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-14)
    z0, _, r0, _ = least_squares(
        res,
        jnp.array([1.0, 1.0]),
        method=method,
        steps=0,
        learning_rate=0.0,
        return_jacobian=True,
    )
    np.testing.assert_allclose(r0, res(z0), rtol=1e-14)


def test_gauss_newton_with_a_lower_bound_stops_on_it():
    """A separable least squares whose unconstrained minimiser (1, −2) lies below the bound
    z₂ ≥ −0.5: the bounded solution is (1, −0.5) (each coordinate's own minimiser, clipped),
    reached from a start below the bound too."""
    a = jnp.array([1.0, -2.0])

    def res(z):
        return jnp.concatenate([z - a, 0.1 * (z - a)])

    lower = jnp.array([-jnp.inf, -0.5])
    for z0 in (jnp.array([3.0, 2.0]), jnp.array([0.0, -3.0])):
        z, _ = least_squares(
            res, z0, method="gauss_newton", steps=30, learning_rate=0.0, lower=lower
        )
        np.testing.assert_allclose(z, [1.0, -0.5], rtol=1e-10, atol=1e-12)
