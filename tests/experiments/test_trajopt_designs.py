"""Pieces of the trajectory-optimisation experiments: the robust design's closed-loop
ensemble map against the one-by-one closed loops, and the grid's neighbour warm starts
against a brute-force neighbour search."""

import jax
import jax.numpy as jnp
import numpy as np
from rbx_experiments import trajopt_arm as ta
from rbx_experiments import trajopt_pendulum as tp

from rbx import control


def test_tracking_ensemble_map_is_each_plant_under_the_tvlqr_law():
    cfg = tp.Config()
    rng = np.random.default_rng(0)
    N = 6
    K = jnp.asarray(rng.normal(size=(N, 1, 2)) * 3.0)
    X = jnp.asarray(rng.normal(size=(N + 1, 2)))
    design = control.TVLQR(K, jnp.zeros((N + 1, 2, 2)), X, jnp.zeros((N, 1)))
    thetas = tp.sample_theta(cfg, 3, seed=1)
    G, l, lf, z0 = tp._tracking_problem(cfg, design, jnp.asarray(thetas))
    assert z0.shape == (9,)
    xbar = np.array([2.0, 1.0])
    Xi = xbar + rng.normal(size=(3, 2)) * np.array([[0.05], [0.3], [2.0]])  # last one saturates
    z = jnp.concatenate([jnp.array([2.0]), jnp.asarray(xbar), jnp.asarray(Xi).ravel()])
    u = jnp.array([0.4])
    out = np.asarray(jax.jit(G)(z, u))
    assert out[0] == 3.0
    plant = jax.jit(
        lambda theta, x, v: control.rk4_dynamics(
            tp.pendulum.system, tp.design_params(cfg, theta), dt=cfg.dt
        )(x, v)
    )
    ident = (cfg.inertia, cfg.first_moment, cfg.damping, cfg.coulomb)
    np.testing.assert_allclose(out[1:3], plant(ident, jnp.asarray(xbar), u), rtol=1e-14)
    inputs = []
    for i in range(3):
        ui = np.clip(0.4 - np.asarray(K[2, 0]) @ (Xi[i] - xbar), -1.5, 1.5)
        inputs.append(ui)
        ref = plant(tuple(thetas[i]), jnp.asarray(Xi[i]), jnp.array([ui]))
        np.testing.assert_allclose(out[3 + 2 * i : 5 + 2 * i], ref, rtol=1e-13, atol=1e-14)
    assert abs(inputs[-1]) == cfg.torque_limit  # the clip was exercised
    # the costs are the means over the nominal model and the plants
    states = jnp.asarray(np.r_[xbar, Xi.ravel()].reshape(-1, 2))
    run, _, term = tp.costs(cfg)
    ref = np.mean(np.asarray(jax.vmap(run, (0, None))(states, u)))
    np.testing.assert_allclose(float(l(z, u)), ref, rtol=1e-14)
    np.testing.assert_allclose(
        float(lf(z)), np.mean(np.asarray(jax.vmap(term)(states))), rtol=1e-14
    )


def _solutions(cost, U):
    G = len(cost)
    z = jnp.zeros((G,))
    return control.Solution(
        jnp.zeros((G, 3, 4)), U, jnp.zeros((G, 2, 1, 4)), jnp.zeros((G, 2, 1)),
        jnp.asarray(cost), z, z > 0, z, jnp.zeros((G, 5)), z.astype(int),
    )  # fmt: skip


def test_neighbour_warm_start_uses_the_cheapest_neighbour_and_keeps_the_better():
    cfg = ta.Config(grid=3)
    rng = np.random.default_rng(3)
    cost = rng.permutation(9).astype(float) + 10.0
    U = jnp.asarray(np.arange(9.0)[:, None, None] * np.ones((9, 2, 1)))  # U identifies its start
    sols = _solutions(cost, U)
    seen = {}

    def batch(x0, U0):  # a "solver" whose new cost is the warm start's cost − 0.5 at odd starts
        src = np.asarray(U0[:, 0, 0]).astype(int)
        seen["src"] = src
        new = cost[src] - 0.5 + 100.0 * (np.arange(9) % 2 == 0)
        return _solutions(new, U0)

    merged, better = ta._from_best_neighbour(cfg, batch, np.zeros((9, 4)), sols)
    for i in range(9):  # brute force: Chebyshev distance 1 on the 3 × 3 grid
        ri, ci = divmod(i, 3)
        nbrs = [j for j in range(9) if j != i and max(abs(j // 3 - ri), abs(j % 3 - ci)) == 1]
        assert seen["src"][i] == min(nbrs, key=lambda j: cost[j])
    new_cost = cost[seen["src"]] - 0.5 + 100.0 * (np.arange(9) % 2 == 0)
    np.testing.assert_array_equal(merged.cost, np.minimum(new_cost, cost))
    take = new_cost < cost
    assert better == int(take.sum()) and 0 < better < 9
    np.testing.assert_array_equal(merged.U[:, 0, 0], np.where(take, seen["src"], np.arange(9)))
