"""box_qp against exact references: a closed-form minimiser and, on random ill-conditioned
problems, the minimiser found by enumerating every active set (the KKT system of each
face solved by numpy); unordered bounds refused or flagged."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbx.control import box_qp

EPS = np.finfo(np.float64).eps


def _f(H, g, x):
    return 0.5 * x @ H @ x + g @ x


def _enumerated_minimiser(H, g, lo, hi):
    """min f over lo ≤ x ≤ hi by trying all 3^m active sets (free, at lo, at hi).

    On each face the free coordinates solve H_FF x_F = −(g_F + H_FA x_A); the candidate is
    clipped into the box (so it is feasible and f(candidate) ≥ f*), and the true active set
    gives x* up to the rounding of that solve: the least f over the candidates is f* to
    rounding, without tolerances on the signs of the multipliers.
    """
    m = len(g)
    best = (np.inf, None)
    for s in itertools.product((0, 1, 2), repeat=m):
        s = np.array(s)
        if np.any((s == 1) & ~np.isfinite(lo)) or np.any((s == 2) & ~np.isfinite(hi)):
            continue
        x = np.where(s == 1, lo, np.where(s == 2, hi, 0.0))
        F, A = s == 0, s != 0
        if F.any():
            x[F] = np.linalg.solve(H[np.ix_(F, F)], -(g[F] + H[np.ix_(F, A)] @ x[A]))
        x = np.clip(x, lo, hi)
        if _f(H, g, x) < best[0]:
            best = (_f(H, g, x), x)
    return best


def _random_problem(rng):
    """m = 1–6, cond(H) log-uniform in [1, 1e8] (extreme eigenvalues 1 and cond, times a
    random scale), bounds finite, one-sided, infinite or equal, and a start at zero, at a
    random point, or 1e-9 inside the bounds (where the gradient often pushes outwards)."""
    m = int(rng.integers(1, 7))
    cond = 10 ** rng.uniform(0, 8) if m > 1 else 1.0
    Qm, _ = np.linalg.qr(rng.normal(size=(m, m)))
    lam = np.exp(rng.uniform(0, np.log(cond), m))
    lam[0], lam[-1] = 1.0, cond
    lam *= 10 ** rng.uniform(-2, 2)
    H = (Qm * lam) @ Qm.T
    H = 0.5 * (H + H.T)
    g = -H @ (3 * rng.normal(size=m))  # the unconstrained minimiser is O(3)
    lo, hi = -np.abs(rng.normal(size=m)), np.abs(rng.normal(size=m))
    u = rng.random(m)
    lo[u < 0.1] = -np.inf
    hi[(u > 0.1) & (u < 0.2)] = np.inf
    if rng.random() < 0.1 and np.isfinite(lo[0]):
        hi[0] = lo[0]
    start = rng.integers(3)
    if start == 0:
        x0 = np.zeros(m)
    elif start == 1:
        x0 = rng.normal(size=m)
    else:
        x0 = np.where(rng.random(m) < 0.5, lo + 1e-9, hi - 1e-9)
        x0 = np.where(np.isfinite(x0), x0, 0.0)
    return H, g, lo, hi, x0, np.linalg.cond(H)


def test_start_just_inside_a_bound_reaches_the_closed_form_minimiser():
    # cond(H) = 2.6e3. From x0 the gradient (−30.3, −2) pushes x_1 through its upper
    # bound, 1e-6 away: x* = (1, (1042.4 + 2)/2030) with ∂f/∂x_1 = −30.8 < 0 there
    H = np.array([[536.5, -1042.4], [-1042.4, 2030.0]])
    g = np.array([-31.0, -2.0])
    x_star = np.array([1.0, 1044.4 / 2030.0])
    res = box_qp(
        jnp.asarray(H), jnp.asarray(g), -jnp.ones(2), jnp.ones(2), jnp.array([0.999999, 0.6])
    )
    assert bool(res.converged)
    np.testing.assert_allclose(res.x, x_star, rtol=0, atol=1e-13)
    assert _f(H, g, np.asarray(res.x)) == pytest.approx(_f(H, g, x_star), rel=1e-14)  # −31.4129
    np.testing.assert_array_equal(res.free, [False, True])
    assert float(res.projected_gradient) < 1e-11


@pytest.mark.parametrize("max_iterations", [20, 1])
def test_random_ill_conditioned_problems_are_optimal_or_flagged(max_iterations):
    # 400 seeded problems. Claim: a result reported converged is the minimiser, with
    #   f − f* ≤ 1e-13 s_f,  s_f = |g|ᵀ|x*| + |x*|ᵀ|H||x*|       (measured ≤ 2e-16 s_f)
    #   ‖x − x*‖∞ ≤ 1e3 ε cond(H) (‖x*‖∞ + 1)                   (measured ≤ 2e-16 cond(H))
    # i.e. the error in x grows with the conditioning as any solution's must, the one in f
    # stays at rounding; otherwise it is flagged converged = False. With the default 20
    # iterations every one converges (at most 5 were used); with 1 iteration most do not
    # and say so.
    rng = np.random.default_rng(2024)
    solve = jax.jit(lambda *a: box_qp(*a, max_iterations=max_iterations))
    n_conv = 0
    for _ in range(400):
        H, g, lo, hi, x0, cond = _random_problem(rng)
        res = solve(*(jnp.asarray(a) for a in (H, g, lo, hi, x0)))
        f_star, x_star = _enumerated_minimiser(H, g, lo, hi)
        x = np.asarray(res.x)
        assert np.all(x >= lo) and np.all(x <= hi)  # feasible, flagged or not
        assert np.isfinite(float(res.projected_gradient))
        if not bool(res.converged):
            continue
        n_conv += 1
        s_f = np.abs(g) @ np.abs(x_star) + np.abs(x_star) @ np.abs(H) @ np.abs(x_star)
        assert _f(H, g, x) - f_star <= 1e-13 * s_f, (cond, _f(H, g, x), f_star)
        err = np.max(np.abs(x - x_star))
        assert err <= 1e3 * EPS * cond * (np.max(np.abs(x_star)) + 1.0), (cond, err)
    if max_iterations == 20:
        assert n_conv == 400
    else:
        assert n_conv < 300  # most need more than one iteration: the flag says so


def test_float32_keeps_the_dtype_and_converges():
    rng = np.random.default_rng(5)
    solve = jax.jit(box_qp)  # one compile per size m
    for _ in range(20):
        H, g, lo, hi, x0, cond = _random_problem(rng)
        if cond > 1e3:
            continue
        args = [jnp.asarray(a, jnp.float32) for a in (H, g, lo, hi, x0)]
        res = solve(*args)
        assert res.x.dtype == jnp.float32 and res.projected_gradient.dtype == jnp.float32
        assert bool(res.converged)
        H32, g32, lo32, hi32 = (np.asarray(a, np.float64) for a in args[:4])
        _, x_star = _enumerated_minimiser(0.5 * (H32 + H32.T), g32, lo32, hi32)
        np.testing.assert_allclose(res.x, x_star, rtol=0, atol=1e-3 * (np.abs(x_star).max() + 1))


def test_unordered_bounds_are_refused_or_flagged():
    H, g = jnp.eye(3), jnp.ones(3)
    lo, hi = jnp.array([-1.0, 0.5, -1.0]), jnp.array([1.0, 0.2, 1.0])
    with pytest.raises(ValueError, match=r"lo must be <= hi.*0\.5.*0\.2.*index \(1,\)"):
        box_qp(H, g, lo, hi, jnp.zeros(3))
    with pytest.raises(ValueError, match="lo must be <= hi"):
        box_qp(H, g, lo.at[0].set(jnp.nan), jnp.ones(3), jnp.zeros(3))
    traced = jax.jit(box_qp)(H, g, lo, hi, jnp.zeros(3))
    assert not bool(traced.converged)
    assert bool(jax.jit(box_qp)(H, g, -jnp.ones(3), jnp.ones(3), jnp.zeros(3)).converged)
