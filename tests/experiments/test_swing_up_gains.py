"""Energy-shaping gains trained through ``simulate``: the gradient against central finite
differences at the initial gains, training lowers the closed-loop cost, and the per-horizon
diagnostic against the one-horizon computations it summarises."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rbx_experiments import swing_up_gains as sg

from rbx import control
from rbx.systems import pendulum

# 3 s at h = 0.01 s from two starts: the pumping phase, where the gains act.
CFG = sg.Config(horizon=3.0, starts=((0.0, 0.0), (0.2, 0.0)), train_steps=25, horizons=(1.0, 3.0))


@functools.cache
def _problem():
    """(setup, closed-loop cost of the gains, jitted cost), built once per process when a
    test first asks (not while the module is collected)."""
    setup = sg.setup(CFG)
    cost = sg.controller_cost(CFG, setup)
    return setup, cost, jax.jit(lambda g: cost(setup.make_controller(g)))


def test_gradient_matches_central_differences_at_initial_gains():
    setup, cost, loss = _problem()
    g0 = setup.gains0
    grad = jax.jit(jax.grad(lambda g: cost(setup.make_controller(g))))(g0)
    for name in g0:
        eps = 1e-6 * float(g0[name])  # relative step: FD error ~ eps² L''' + 1e-16 L / eps
        up = {**g0, name: g0[name] + eps}
        dn = {**g0, name: g0[name] - eps}
        fd = (float(loss(up)) - float(loss(dn))) / (2 * eps)
        # measured 4e-11 (gain) and 6e-9 (kick velocity) relative
        assert abs(float(grad[name]) - fd) <= 1e-7 * abs(fd), (name, grad[name], fd)


def test_training_lowers_the_rollout_cost():
    setup, cost, loss = _problem()
    out = jax.jit(
        lambda g: control.train_gains(
            cost,
            setup.make_controller,
            g,
            steps=CFG.train_steps,
            learning_rate=0.05,
            clip_norm=CFG.clip_norm,
        )
    )(setup.gains0)
    L0, L1 = float(loss(setup.gains0)), float(loss(out.theta))
    assert L1 < 0.9 * L0, (L0, L1)  # measured 11.48 -> 8.89 (-23 %)
    assert all(float(v) > 0 for v in jax.tree.leaves(out.theta))
    assert np.all(np.isfinite(out.gradient_norm))
    np.testing.assert_allclose(out.loss[0], L0, rtol=1e-12)  # loss[0] is L at g₀
    # the best iterate: no loss evaluated before a step is lower (the final iterate, after
    # the last step, is a candidate too, and here it is the best)
    assert L1 <= np.min(out.loss) * (1 + 1e-12), (L1, np.min(out.loss))


@pytest.mark.slow
def test_horizon_diagnostic_matches_its_pieces():
    setup, cost, loss = _problem()
    ks = (100, 300)
    d = jax.jit(
        lambda g: control.horizon_diagnostic(
            pendulum.system,
            setup.params,
            setup.make_controller,
            g,
            setup.x0,
            dt=CFG.dt,
            horizon_steps=ks,
            running_cost=setup.rate,
        )
    )(setup.gains0)
    # the last horizon is the training horizon: its loss and gradient are those of `loss`
    g = jax.grad(lambda g: cost(setup.make_controller(g)))(setup.gains0)
    np.testing.assert_allclose(d.loss[-1], loss(setup.gains0), rtol=1e-12)
    gnorm = np.sqrt(sum(float(v) ** 2 for v in jax.tree.leaves(g)))
    np.testing.assert_allclose(d.gradient_norm[-1], gnorm, rtol=1e-9)
    ctrl = setup.make_controller(setup.gains0)
    sig = jax.jit(
        jax.vmap(
            lambda x: (
                control.gradient_growth(
                    pendulum.system, setup.params, ctrl, x, dt=CFG.dt, steps=300
                ).sigma
            )
        )
    )(setup.x0)
    np.testing.assert_allclose(d.sigma, np.max(sig[:, [99, 299]], axis=0), rtol=1e-12)
    np.testing.assert_allclose(d.ftle, np.log(d.sigma) / np.array([1.0, 3.0]), rtol=1e-12)


def test_bad_inputs_name_the_argument():
    setup, cost, loss = _problem()
    with pytest.raises(ValueError, match="gains0"):
        control.train_gains(
            cost,
            setup.make_controller,
            {"gain": 0.0, "kick_velocity": 0.1},
            steps=1,
            learning_rate=0.1,
            clip_norm=1.0,
        )
    with pytest.raises(ValueError, match="horizon_steps"):
        control.horizon_diagnostic(
            pendulum.system,
            setup.params,
            setup.make_controller,
            setup.gains0,
            setup.x0,
            dt=CFG.dt,
            horizon_steps=(300, 100),
            running_cost=setup.rate,
        )
    with pytest.raises(ValueError, match="x0"):
        control.rollout_cost(
            pendulum.system,
            setup.params,
            None,
            jnp.zeros(3),
            dt=0.01,
            steps=10,
            running_cost=setup.rate,
        )
