"""The one Levenberg–Marquardt step of rbx against its closed form (NumPy), its schedule and
its active set."""

import jax.numpy as jnp
import numpy as np
import pytest

from rbx.core import damped_step, held_at_bounds, lm_damping


@pytest.mark.parametrize("unroll", [False, True])
def test_both_laws_solve_their_normal_equations(unroll):
    rng = np.random.default_rng(0)
    J, r, mu = rng.normal(size=(9, 5)), rng.normal(size=9), 0.3
    A = J.T @ J
    residual = np.linalg.solve(A + (mu * r @ r + 1e-12) * np.eye(5), J.T @ r)
    marquardt = np.linalg.solve(A + mu * (np.diag(np.diag(A)) + 1e-12 * np.eye(5)), J.T @ r)
    for law, want in (("residual", residual), ("marquardt", marquardt)):
        got = damped_step(jnp.asarray(J), jnp.asarray(r), mu, law=law, unroll=unroll)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def test_held_coordinates_do_not_move_and_the_others_solve_without_them():
    rng = np.random.default_rng(1)
    J, r = rng.normal(size=(6, 4)), rng.normal(size=6)
    held = np.array([False, True, False, False])
    got = np.asarray(damped_step(jnp.asarray(J), jnp.asarray(r), 0.1, law="residual", held=held))
    Jf = J[:, ~held]
    want = np.linalg.solve(Jf.T @ Jf + (0.1 * r @ r + 1e-12) * np.eye(3), Jf.T @ r)
    assert got[1] == 0.0
    np.testing.assert_allclose(got[~held], want, rtol=1e-12)
    with pytest.raises(ValueError, match="unknown damping law 'gauss'"):
        damped_step(jnp.asarray(J), jnp.asarray(r), 0.1, law="gauss")


def test_the_schedule_and_its_bounds():
    mu = jnp.asarray([1e-3, 1e-12, 1e10, 1.0])
    np.testing.assert_allclose(
        lm_damping(mu, True, law="marquardt"), [1e-3 / 3, 1e-12, 1e10 / 3, 1 / 3]
    )
    np.testing.assert_allclose(lm_damping(mu, False, law="marquardt"), [4e-3, 4e-12, 1e10, 4.0])
    assert float(lm_damping(mu[0], True, law="residual", fresh=True)) == 1e-2
    assert float(lm_damping(mu[0], False, law="marquardt", fresh=True)) == 1e-3
    assert lm_damping(jnp.float32(1.0), True, law="residual").dtype == jnp.float32


def test_the_active_set_holds_only_what_the_step_pushes_out():
    z = jnp.asarray([0.0, 0.0, 1.0, 1.0, 0.5])
    g = jnp.asarray([-1.0, 1.0, 1.0, -1.0, 5.0])  # the step moves along g
    held = held_at_bounds(z, g, jnp.zeros(5), jnp.ones(5))
    assert held.tolist() == [True, False, True, False, False]
    assert not held_at_bounds(z, g, None, None).any()
