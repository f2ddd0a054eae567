"""Energy-shaping gains trained through ``simulate``: the gradient against central finite
differences at the initial gains, training lowers the closed-loop cost, and the per-horizon
diagnostic against the one-horizon computations it summarises."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rbx_experiments import swing_up_gains as sg

from rbx import control
from rbx.systems import pendulum

# 3 s at h = 0.01 s from two starts: the pumping phase, where the gains act.
CFG = sg.Config(horizon=3.0, starts=((0.0, 0.0), (0.2, 0.0)), train_steps=25, horizons=(1.0, 3.0))
SETUP = sg.setup(CFG)
COST = sg.controller_cost(CFG, SETUP)
LOSS = jax.jit(lambda g: COST(SETUP.make_controller(g)))


def test_gradient_matches_central_differences_at_initial_gains():
    g0 = SETUP.gains0
    grad = jax.jit(jax.grad(lambda g: COST(SETUP.make_controller(g))))(g0)
    for name in g0:
        eps = 1e-6 * float(g0[name])  # relative step: FD error ~ eps² L''' + 1e-16 L / eps
        up = {**g0, name: g0[name] + eps}
        dn = {**g0, name: g0[name] - eps}
        fd = (float(LOSS(up)) - float(LOSS(dn))) / (2 * eps)
        # measured 4e-11 (gain) and 6e-9 (kick velocity) relative
        assert abs(float(grad[name]) - fd) <= 1e-7 * abs(fd), (name, grad[name], fd)


def test_training_lowers_the_rollout_cost():
    out = jax.jit(
        lambda g: control.train_gains(
            COST,
            SETUP.make_controller,
            g,
            steps=CFG.train_steps,
            learning_rate=0.05,
            clip_norm=CFG.clip_norm,
        )
    )(SETUP.gains0)
    L0, L1 = float(LOSS(SETUP.gains0)), float(LOSS(out.theta))
    assert L1 < 0.9 * L0, (L0, L1)  # measured 11.48 -> 8.89 (-23 %)
    assert all(float(v) > 0 for v in jax.tree.leaves(out.theta))
    assert np.all(np.isfinite(out.gradient_norm))
    np.testing.assert_allclose(out.loss[0], L0, rtol=1e-12)  # loss[0] is L at g₀
    # the best iterate: no loss evaluated before a step is lower (the final iterate, after
    # the last step, is a candidate too, and here it is the best)
    assert L1 <= np.min(out.loss) * (1 + 1e-12), (L1, np.min(out.loss))


@pytest.mark.slow
def test_horizon_diagnostic_matches_its_pieces():
    ks = (100, 300)
    d = jax.jit(
        lambda g: control.horizon_diagnostic(
            pendulum.system,
            SETUP.params,
            SETUP.make_controller,
            g,
            SETUP.x0,
            dt=CFG.dt,
            horizon_steps=ks,
            running_cost=SETUP.rate,
        )
    )(SETUP.gains0)
    # the last horizon is the training horizon: its loss and gradient are LOSS's
    g = jax.grad(lambda g: COST(SETUP.make_controller(g)))(SETUP.gains0)
    np.testing.assert_allclose(d.loss[-1], LOSS(SETUP.gains0), rtol=1e-12)
    gnorm = np.sqrt(sum(float(v) ** 2 for v in jax.tree.leaves(g)))
    np.testing.assert_allclose(d.gradient_norm[-1], gnorm, rtol=1e-9)
    ctrl = SETUP.make_controller(SETUP.gains0)
    sig = jax.jit(
        jax.vmap(
            lambda x: (
                control.gradient_growth(
                    pendulum.system, SETUP.params, ctrl, x, dt=CFG.dt, steps=300
                ).sigma
            )
        )
    )(SETUP.x0)
    np.testing.assert_allclose(d.sigma, np.max(sig[:, [99, 299]], axis=0), rtol=1e-12)
    np.testing.assert_allclose(d.ftle, np.log(d.sigma) / np.array([1.0, 3.0]), rtol=1e-12)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="gains0"):
        control.train_gains(
            COST,
            SETUP.make_controller,
            {"gain": 0.0, "kick_velocity": 0.1},
            steps=1,
            learning_rate=0.1,
            clip_norm=1.0,
        )
    with pytest.raises(ValueError, match="horizon_steps"):
        control.horizon_diagnostic(
            pendulum.system,
            SETUP.params,
            SETUP.make_controller,
            SETUP.gains0,
            SETUP.x0,
            dt=CFG.dt,
            horizon_steps=(300, 100),
            running_cost=SETUP.rate,
        )
    with pytest.raises(ValueError, match="x0"):
        control.rollout_cost(
            pendulum.system,
            SETUP.params,
            None,
            jnp.zeros(3),
            dt=0.01,
            steps=10,
            running_cost=SETUP.rate,
        )
