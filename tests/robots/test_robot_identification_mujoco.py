"""End to end: identify the UR5 and the Panda arm from MuJoCo measurements.

MuJoCo (an independent simulator, :mod:`rbx_experiments._mujoco_robot`) tracks a
Fourier excitation with known joint damping, armature and Coulomb friction and
records (q, q̇, q̈, τ) at 100 Hz for 4 s; Gaussian noise σ_τ is added to the
measured torque (the states are MuJoCo's exact ones: no errors in variables).
The truth is β = K θ of the URDF's inertias and the known joint terms.

Calibration: over S = 1500 noise draws the fraction of the r base parameters
whose 95 % interval holds the truth is averaged per draw; each draw's fraction
lies in [0, 1] with mean 0.95 for calibrated intervals, so by Hoeffding's
inequality (valid however the parameters of one draw are correlated) the mean
over draws falls below 0.90 with probability ≤ exp(−2 S 0.05²) = 5.5e-4. The
intervals of one draw are those of ``rr.fit_inertial_parameters`` (checked
equal); the many draws reuse its closed form with one factorisation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _identification_models import N_STATES, basis, robot, urdf_text
from rbx_experiments._mujoco_robot import measure

import rbx.robots as rr
from rbx.identification import FourierCoefficients, fourier_trajectory

SIGMA_TAU = 0.2  # N·m
DRAWS = 1500
Z95 = 1.959963984540054


def _truth_and_data(name):
    rob = robot(name)
    n = rob.n_q
    rng = np.random.default_rng(5)
    mid = 0.5 * (np.clip(rob.limits.lower, -3, 3) + np.clip(rob.limits.upper, -3, 3))
    coeffs = FourierCoefficients(
        jnp.asarray(mid),
        jnp.asarray(rng.normal(0, 0.3, (n, 3))),
        jnp.asarray(rng.normal(0, 0.3, (n, 3))),
    )
    t = jnp.arange(10 * N_STATES) * 1e-3  # 1 kHz steps, every 10th recorded
    reference = fourier_trajectory(coeffs, t, base_frequency=0.25)
    d, f, a = rng.uniform(0.2, 1.0, n), rng.uniform(0.5, 2.0, n), rng.uniform(0.01, 0.1, n)
    meas = measure(urdf_text(name), rob.joint_names, reference, damping=d, friction=f, armature=a)
    truth = rob.params.replace(
        damping=jnp.asarray(d), friction=jnp.asarray(f), armature=jnp.asarray(a)
    )
    return rob, meas, truth


@pytest.fixture(scope="module", params=["ur5", "panda_arm"])
def identified(request):
    name = request.param
    rob, meas, truth = _truth_and_data(name)
    return name, rob, basis(name), meas, truth


@pytest.mark.slow
def test_identified_from_mujoco_within_calibrated_intervals(identified):
    name, rob, bp, meas, truth = identified
    q, qd, qdd, tau = (meas[k] for k in ("q", "qd", "qdd", "tau"))
    assert q.shape == (N_STATES, rob.n_q)
    assert np.all(q >= rob.limits.lower) and np.all(q <= rob.limits.upper)
    # MuJoCo's torque is rbx's model torque of the truth (independent simulators agree)
    tau_rbx = jax.vmap(lambda *s: rr.motor_torque(rob, truth, *s))(q, qd, qdd)
    assert np.abs(np.asarray(tau_rbx) - tau).max() <= 1e-9 * np.abs(tau).max(), name
    beta = np.asarray(bp.base(rr.parameter_vector(rob, truth)))

    # one fit, from a wrong prior (masses +30 %, centres of mass −20 %)
    prior = rob.params.replace(mass=rob.params.mass * 1.3, com=rob.params.com * 0.8)
    noise = SIGMA_TAU * np.random.default_rng(0).normal(size=(DRAWS, *tau.shape))
    fit = rr.fit_inertial_parameters(rob, bp, q, qd, qdd, tau + noise[0], prior=prior)
    nb = len(rob.bodies) - 1
    th = np.asarray(fit.theta_consistent)
    assert rr.is_physically_consistent(th[: 10 * nb].reshape(nb, 10)).all(), name
    assert np.all(th[10 * nb :] >= 0)
    assert float(fit.rms_consistent) <= 1.01 * float(fit.rms_ls), name
    assert abs(float(fit.rms_ls) / SIGMA_TAU - 1) < 0.05

    # the many draws: β̂ = W_b⁺ τ, se = σ̂ √diag (W_bᵀ W_b)⁻¹ (as the fit computes)
    Wb = np.asarray(bp.base_regressor(rr.stacked_regressor(rob, rob.params, q, qd, qdd)))
    T = tau.reshape(-1)[:, None] + noise.reshape(DRAWS, -1).T
    B = np.linalg.lstsq(Wb, T, rcond=None)[0]
    s2 = np.sum((T - Wb @ B) ** 2, 0) / (Wb.shape[0] - Wb.shape[1])
    se = np.sqrt(s2[None, :] * np.diag(np.linalg.inv(Wb.T @ Wb))[:, None])
    assert np.abs(B[:, 0] - np.asarray(fit.estimate.theta)).max() <= 1e-8 * np.abs(beta).max()
    assert np.allclose(se[:, 0], np.asarray(fit.estimate.std_error), rtol=1e-6)
    assert np.allclose(np.asarray(fit.upper - fit.lower), 2 * Z95 * se[:, 0], rtol=1e-6)
    covered = np.abs(B - beta[:, None]) <= Z95 * se
    assert covered.mean(0).mean() >= 0.90, (name, covered.mean())
    fric = [i for i, nm in enumerate(bp.base_names) if nm.startswith(("friction[", "damping["))]
    assert len(fric) == 2 * rob.n_q, bp.base_names  # joint damping and friction: identifiable
    assert covered[fric].mean(0).mean() >= 0.90, (name, covered[fric].mean())
