"""The disturbance rule on solve_ivp recordings: pushes of known size and time are found
where they act, model error, vibration and single spikes are not disturbances, windows
follow their recordings, bad arguments are refused."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy_reference as ref

import rbx
from rbx.systems import pendulum

P = ref.PENDULUM
Q_STEP = 0.001  # encoder step [rad]
PUSHES = ((3.0, 0.15, 3.0), (7.0, 0.15, -3.0))  # (t0 [s], D [s], A [N·m])


def _model(scale=(1.0, 1.0, 1.0, 1.0, 1.0)):
    base = pendulum.Params(mass=0.5, length=0.5, gravity=9.81, coulomb_velocity_scale=0.05)
    param = pendulum.parameterization(base)
    theta = [P[n] * f for n, f in zip(param.names, scale, strict=True)]
    return pendulum.system, param.to_params(jnp.asarray(theta))


def _recording(seed, pushes=(), name="rec"):
    t, q, qd, tau = ref.pendulum_recording(
        P, T=2000, dt=0.005, seed=seed, amplitude=0.6, pushes=pushes, rtol=1e-10
    )
    return rbx.identification.make_recording(t, Q_STEP * np.round(q / Q_STEP), tau, qd, name=name)


@pytest.fixture(scope="module")
def pushed():
    return _recording(2, PUSHES, "pushed")


@pytest.fixture(scope="module")
def clean():
    return _recording(3, (), "clean")


@pytest.mark.parametrize("scale", [(1.0,) * 5, (1.2, 0.8, 1.2, 0.8, 1.2)], ids=["true", "off"])
def test_pushes_found_where_they_act_and_nowhere_else(pushed, clean, scale):
    """Two 3 N·m half-sine pushes of 150 ms (16× and 8× the robust σ of the imbalance):
    each is one span inside [t₀ − 20 ms, t₀ + D + 20 ms], with the true model and with a
    model whose every parameter is 20 % off, whose error is no disturbance."""
    system, params = _model(scale)
    c, s = rbx.identification.imbalance_scale(
        [n - m for _, n, m in [rbx.identification.torque_imbalance(system, params, clean)]]
    )
    found = rbx.identification.detect_disturbances(system, params, pushed, centre=c, scale=s)
    assert isinstance(found, rbx.identification.Disturbances)
    np.testing.assert_allclose(found.imbalance, found.needed - found.measured)
    assert len(found.spans) == len(PUSHES), found.spans
    for (a, b, peak), (t0, d, amp) in zip(found.spans, PUSHES, strict=True):
        assert t0 - 0.02 <= a < b <= t0 + d + 0.02, (a, b, t0)
        assert 0.7 * abs(amp) < peak < 1.5 * abs(amp), peak
    assert found.disturbed.sum() >= 2 * 0.05 / 0.005
    assert not rbx.identification.detect_disturbances(
        system, params, clean, centre=c, scale=s
    ).spans


def test_the_needed_torque_is_the_inverse_dynamics_of_the_motion(clean):
    """Without pushes and noise the needed torque is the measured torque up to the
    Savitzky–Golay filter's error: the imbalance is small next to the torque."""
    t, q, qd, tau = ref.pendulum_recording(P, T=600, dt=0.005, seed=5, amplitude=0.6, rtol=1e-10)
    rec = rbx.identification.make_recording(t, q, tau, qd, name="exact")
    system, params = _model()
    tt, needed, measured = rbx.identification.torque_imbalance(system, params, rec)
    assert needed.shape == measured.shape == (tt.size, 1)
    err = np.abs(needed - measured)
    assert np.median(err) < 7.5e-3 * np.max(np.abs(measured)), np.median(err)  # 0.56 %


def test_vibration_and_small_spikes_are_not_disturbances_a_sustained_force_and_a_glitch_are(
    clean,
):
    """A 20 Hz oscillation of the measured torque, up to 3 N·m over 0.3 s (its imbalance
    changes sign every 25 ms), and single-sample 1 N·m spikes (20 robust σ, spread by the
    filter to less than 4 σ) are no disturbance; a 3 N·m torque the motion did not
    receive for 0.2 s is one, and so is a single-sample 10 N·m sensor glitch."""
    system, params = _model()
    c, s = rbx.identification.imbalance_scale(
        [n - m for _, n, m in [rbx.identification.torque_imbalance(system, params, clean)]]
    )
    t = np.asarray(clean.t)
    envelope = np.where((t > 2.0) & (t < 2.3), np.sin(np.pi * (t - 2.0) / 0.3) ** 2, 0.0)
    burst = 3.0 * envelope * np.sin(2 * np.pi * 20 * t)
    spikes = np.zeros_like(t)
    spikes[[300, 900, 1500]] = 1.0

    def spans(extra):
        rec = rbx.identification.make_recording(
            clean.t, clean.q, clean.tau + extra[:, None], clean.qd, name=clean.name
        )
        return rbx.identification.detect_disturbances(system, params, rec, centre=c, scale=s).spans

    assert not spans(burst) and not spans(spikes)
    ((a, b, peak),) = spans(np.where((t > 6.0) & (t < 6.2), 3.0, 0.0))
    assert 5.95 < a < b < 6.25 and peak > 2.0
    ((a, b, _),) = spans(10 * (np.arange(t.size) == 900))
    assert a < t[900] < b


def test_disturbed_windows_follow_each_windows_recording(pushed, clean):
    system, params = _model()
    ws = rbx.identification.concat_windows(
        *(
            rbx.identification.make_windows(r, window=0.25, velocity="filtered")
            for r in (clean, pushed)
        )
    )
    found = [rbx.identification.detect_disturbances(system, params, r) for r in (clean, pushed)]
    flags = rbx.identification.disturbed_windows(ws, found)
    rec = np.asarray(ws.recording)
    t = np.asarray(ws.t)
    assert not flags[rec == 0].any()
    expect = [any(r[0] <= t0 + d and r[-1] >= t0 for t0, d, _ in PUSHES) for r in t[rec == 1]]
    assert flags[rec == 1].tolist() == expect and sum(expect) >= 2
    with pytest.raises(ValueError, match="recording index 1, but 1 Disturbances given"):
        rbx.identification.disturbed_windows(ws, found[:1])


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(threshold=0.0), "threshold must be > 0"),
        (dict(min_duration=-0.1), "min_duration must be >= 0"),
        (dict(centre=0.0, scale=0.0), "scale must be > 0"),
    ],
)
def test_bad_arguments_are_refused(clean, kw, message):
    system, params = _model()
    with pytest.raises(ValueError, match=message):
        rbx.identification.detect_disturbances(system, params, clean, **kw)


def test_the_imbalance_of_a_model_with_effects_counts_their_torques(clean):
    """With a torque gain g and an asymmetric Coulomb term ΔF_c the needed torque adds
    ΔF_c tanh²(q̇/v_s) and the measured one is g τ_m: the same sums written out."""
    base = pendulum.Params(mass=0.5, length=0.5, gravity=9.81, coulomb_velocity_scale=0.05)
    param = rbx.identification.with_effects(
        pendulum.parameterization(base),
        rbx.identification.EffectOptions(gain=True, coulomb_asymmetry=True),
        n_q=1,
    )
    values = {**P, "gain": 0.8, "dFc": 0.07}
    params = param.to_params(jnp.asarray([values[n] for n in param.names]))
    system, plain = _model()
    t, needed, measured = rbx.identification.torque_imbalance(system, params, clean)
    t0, needed0, measured0 = rbx.identification.torque_imbalance(system, plain, clean)
    d = rbx.identification.differentiate(clean, window=15, order=3)
    np.testing.assert_array_equal(t, t0)
    np.testing.assert_allclose(measured, 0.8 * measured0, rtol=1e-12)
    extra = 0.07 * np.tanh(np.asarray(d.qd) / 0.05) ** 2
    np.testing.assert_allclose(needed, needed0 + extra, rtol=1e-12, atol=1e-12)
