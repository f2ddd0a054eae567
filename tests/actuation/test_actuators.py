"""DC motor curves, gearbox identities, saturation envelope and reflected rotor inertia."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum, planar_2r

MOTOR = rbx.actuation.DCMotor(
    stall_torque=0.8,
    no_load_speed=500.0,
    torque_constant=0.05,
    gear_ratio=12.0,
    efficiency=0.85,
    rotor_inertia=3e-5,
    torque_limit=0.5,
    speed_limit=450.0,
)


def envelope_reference(m, qd):
    """Hand-written four-quadrant envelope, case by case (numpy, scalar qd)."""
    wm = m.gear_ratio * qd
    line_up = m.stall_torque * (1 - wm / m.no_load_speed)  # full +V
    line_dn = -m.stall_torque * (1 + wm / m.no_load_speed)  # full -V
    hi = min(m.torque_limit, line_up)
    lo = max(-m.torque_limit, line_dn)
    hi, lo = max(hi, 0.0), min(lo, 0.0)
    if wm >= m.speed_limit:
        hi = 0.0
    if wm <= -m.speed_limit:
        lo = 0.0
    return gear_reference(m, lo, qd), gear_reference(m, hi, qd)


def gear_reference(m, tm, qd):
    """Joint torque of motor torque tm: N η tm when driving (tm q̇ ≥ 0), N tm / η when braking."""
    N, eta = m.gear_ratio, m.efficiency
    return N * eta * tm if tm * qd >= 0 else N * tm / eta


def test_torque_speed_line_and_gearbox_identities():
    qd = np.linspace(-50, 50, 11)
    line = np.asarray(rbx.actuation.torque_speed_line(MOTOR, qd))
    N = MOTOR.gear_ratio
    tm = 0.8 * (1 - N * qd / 500.0)
    ref = [gear_reference(MOTOR, a, v) for a, v in zip(tm, qd, strict=True)]
    np.testing.assert_allclose(line, ref, rtol=1e-14)
    # at the output: stall torque × N·η, no-load speed ÷ N (coursework Ex 9.2, corrected)
    assert float(rbx.actuation.output_stall_torque(MOTOR)) == pytest.approx(
        0.8 * 12 * 0.85, rel=1e-15
    )
    assert float(rbx.actuation.output_no_load_speed(MOTOR)) == pytest.approx(500.0 / 12, rel=1e-15)
    assert float(rbx.actuation.torque_speed_line(MOTOR, 500.0 / 12)) == pytest.approx(
        0.0, abs=1e-12
    )
    assert float(rbx.actuation.output_torque_limit(MOTOR)) == pytest.approx(0.5 * 12 * 0.85)
    assert float(rbx.actuation.output_speed_limit(MOTOR)) == pytest.approx(450.0 / 12)
    # direct drive: the output equals the motor
    dd = MOTOR.replace(gear_ratio=1.0, efficiency=1.0)
    assert float(rbx.actuation.output_stall_torque(dd)) == 0.8


def test_from_electrical_constants():
    kt, R, V = 0.04, 1.3, 24.0
    m = rbx.actuation.dc_motor_from_electrical(
        torque_constant=kt, resistance=R, voltage=V, gear_ratio=5.0, current_limit=3.0
    )
    assert m.stall_torque == pytest.approx(kt * V / R)
    assert m.no_load_speed == pytest.approx(V / kt)
    assert m.torque_limit == pytest.approx(kt * 3.0)
    assert float(rbx.actuation._motors.resistance(m)) == pytest.approx(R)
    assert float(rbx.actuation._motors.voltage(m)) == pytest.approx(V)
    # at stall the current is V/R; at no load the voltage is all back-EMF
    op = rbx.actuation.operating_point(m, rbx.actuation.output_stall_torque(m), 0.0)
    assert float(op.current) == pytest.approx(V / R)
    assert float(op.voltage) == pytest.approx(V)
    op = rbx.actuation.operating_point(m, 0.0, rbx.actuation.output_no_load_speed(m))
    assert float(op.current) == 0.0 and float(op.voltage) == pytest.approx(V)


def test_operating_point_power_balance():
    rng = np.random.default_rng(0)
    tau, qd = rng.normal(size=50) * 3, rng.normal(size=50) * 20
    op = rbx.actuation.operating_point(MOTOR, tau, qd)
    R = MOTOR.torque_constant**2 * MOTOR.no_load_speed / MOTOR.stall_torque
    driving = tau * qd >= 0
    assert 10 < driving.sum() < 40  # both directions of power flow are sampled
    tm = np.where(driving, tau / (12 * 0.85), 0.85 * tau / 12)
    i = tm / 0.05
    np.testing.assert_allclose(op.motor_torque, tm, rtol=1e-13)
    np.testing.assert_allclose(op.current, i, rtol=1e-13)
    np.testing.assert_allclose(op.motor_speed, 12 * qd, rtol=1e-15)
    np.testing.assert_allclose(op.motor_power, tm * 12 * qd, rtol=1e-13)
    gear_loss = (1 - 0.85) * np.abs(np.where(driving, tm * 12 * qd, tau * qd))
    losses = R * i**2 + gear_loss
    np.testing.assert_allclose(op.electrical_power - op.mechanical_power, losses, rtol=1e-10)
    np.testing.assert_allclose(op.mechanical_power, tau * qd, rtol=1e-15)
    # output_torque inverts motor_torque
    back = rbx.actuation.output_torque(MOTOR, op.motor_torque, qd)
    np.testing.assert_allclose(back, tau, rtol=1e-14)


@pytest.mark.parametrize("motor", [MOTOR, MOTOR.replace(efficiency=0.6, gear_ratio=40.0)])
def test_gearbox_creates_no_energy_in_any_quadrant(motor):
    """On a grid over all four quadrants of (τ, q̇): the gearbox only loses power.

    Driving (τ q̇ > 0): load power τ q̇ ≤ motor-shaft power τ_m ω_m ≤ electrical V i.
    Braking (τ q̇ < 0): power reaching the motor −τ_m ω_m ≤ power the load gives −τ q̇.
    In both cases the gear loss is exactly (1 − η) × the power entering the gearbox.
    """
    T, W = np.meshgrid(np.linspace(-20, 20, 81), np.linspace(-40, 40, 81), indexing="ij")
    op = rbx.actuation.operating_point(motor, T.ravel(), W.ravel())
    p_load = np.asarray(op.mechanical_power)
    p_motor = np.asarray(op.motor_power)
    p_elec = np.asarray(op.electrical_power)
    eta = motor.efficiency
    tol = 1e-12 * (1 + np.abs(p_load))
    driving, braking = p_load > 0, p_load < 0
    assert driving.sum() > 2000 and braking.sum() > 2000
    assert np.all(p_load[driving] <= p_motor[driving] + tol[driving])
    assert np.all(p_motor[driving] <= p_elec[driving] + tol[driving])
    assert np.all(-p_motor[braking] <= -p_load[braking] + tol[braking])
    np.testing.assert_allclose(p_load[driving], eta * p_motor[driving], rtol=1e-12)
    np.testing.assert_allclose(p_motor[braking], eta * p_load[braking], rtol=1e-12)
    # the braking example: τ = −2 N·m at q̇ = 10 rad/s gives the motor η · 20 W, not 20/η W
    op = rbx.actuation.operating_point(motor, -2.0, 10.0)
    assert float(op.motor_power) == pytest.approx(-eta * 20.0, rel=1e-13)


@pytest.mark.parametrize(
    "motor", [MOTOR, rbx.actuation.ak80_6(), rbx.actuation.ak80_6(gear_ratio=32.0)]
)
def test_envelope_is_what_the_motor_can_do(motor):
    """Every non-zero bound of torque_limits needs |i| ≤ i_max and |V| ≤ V at the motor, and
    is tight: the current or the voltage limit is reached there. (Zero torque, coasting with
    the amplifier off, is always allowed.) Checked for |ω_m| ≤ ω_0, where the model holds."""
    vmax = float(rbx.actuation.output_no_load_speed(motor))
    qd = np.linspace(-vmax, vmax, 241)
    lo, hi = (np.asarray(x) for x in rbx.actuation.torque_limits(motor, qd))
    i_max = float(motor.torque_limit / motor.torque_constant)
    v_max = float(rbx.actuation._motors.voltage(motor))
    for bound in (lo, hi):
        op = rbx.actuation.operating_point(motor, bound, qd)
        i, v = np.abs(np.asarray(op.current)), np.abs(np.asarray(op.voltage))
        nonzero = np.abs(bound) > 1e-12
        assert nonzero.sum() > 100
        assert np.all(i <= i_max * (1 + 1e-12))
        assert np.all(v[nonzero] <= v_max * (1 + 1e-12))
        at_limit = np.isclose(i, i_max, rtol=1e-12) | np.isclose(v, v_max, rtol=1e-12)
        assert np.all(at_limit[nonzero])
    # 5 % beyond a non-zero bound is infeasible
    for bound in (lo, hi):
        nonzero = np.abs(bound) > 1e-9
        op = rbx.actuation.operating_point(motor, 1.05 * bound[nonzero], qd[nonzero])
        over = (np.abs(np.asarray(op.current)) > i_max * (1 + 1e-9)) | (
            np.abs(np.asarray(op.voltage)) > v_max * (1 + 1e-9)
        )
        assert np.all(over)


@pytest.mark.parametrize(
    "motor", [MOTOR, MOTOR.replace(torque_limit=math.inf), rbx.actuation.ak80_6()]
)
def test_envelope_matches_case_by_case_reference(motor):
    vmax = 1.3 * float(rbx.actuation.output_no_load_speed(motor))
    qd = np.concatenate([np.linspace(-vmax, vmax, 201), [0.0]])
    lo, hi = rbx.actuation.torque_limits(motor, qd)
    ref = np.array([envelope_reference(motor, v) for v in qd])
    np.testing.assert_allclose(lo, ref[:, 0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(hi, ref[:, 1], rtol=1e-13, atol=1e-13)
    # odd symmetry (four-quadrant, symmetric) and 0 always feasible
    lo_m, hi_m = rbx.actuation.torque_limits(motor, -qd)
    np.testing.assert_allclose(lo_m, -np.asarray(hi), atol=1e-13)
    assert np.all(np.asarray(lo) <= 0) and np.all(np.asarray(hi) >= 0)
    # saturation is the clip to the envelope
    tau = np.linspace(-20, 20, qd.size)
    np.testing.assert_allclose(
        rbx.actuation.clip_to_motor_envelope(motor, tau, qd),
        np.clip(tau, ref[:, 0], ref[:, 1]),
        rtol=1e-13,
        atol=1e-13,
    )


def test_envelope_braking_quadrant_value():
    # driving at +q̇ below the current limit knee: the voltage line limits;
    # braking at the same speed: the current limit (back-EMF assists)
    m = MOTOR.replace(speed_limit=math.inf)
    qd = 30.0  # ω_m = 360 rad/s
    lo, hi = rbx.actuation.torque_limits(m, qd)
    assert float(hi) == pytest.approx(12 * 0.85 * 0.8 * (1 - 360 / 500))  # driving: × N η
    assert float(lo) == pytest.approx(-12 / 0.85 * 0.5)  # braking: × N / η


def test_ak80_6_consistent_with_its_data_sheet():
    """The model's implied constants are the published ones (k_t, R, ω_0, peaks, limits)."""
    m = rbx.actuation.ak80_6()
    assert float(rbx.actuation._motors.resistance(m)) == pytest.approx(0.170, rel=1e-12)
    assert float(m.torque_constant) == 0.091
    assert float(m.no_load_speed) == pytest.approx(2400 * 2 * math.pi / 60, rel=1e-3)
    assert float(m.torque_limit / m.torque_constant) == pytest.approx(24.0)  # peak current [A]
    # the output speed limit is 365 rpm after the gearbox
    assert float(rbx.actuation.output_speed_limit(m)) == pytest.approx(
        365 * 2 * math.pi / 60, rel=1e-3
    )
    # stall torque inferred from the line through the published k_t, R and ω_0
    assert float(m.stall_torque) == pytest.approx(0.091**2 * 251.2 / 0.170, rel=1e-12)


def test_ak80_6_published_figures():
    m = rbx.actuation.ak80_6()
    assert float(rbx.actuation.output_torque_limit(m)) == pytest.approx(
        12.0, rel=1e-12
    )  # peak 12 N·m
    assert float(rbx.actuation.output_speed_limit(m)) == pytest.approx(38.2)
    assert float(rbx.actuation.output_no_load_speed(m)) == pytest.approx(251.2 / 6)
    assert m.torque_limit == pytest.approx(2.184)
    assert float(rbx.actuation.reflected_inertia(m)) == pytest.approx(6.0719e-5 * 36)
    m9 = rbx.actuation.ak80_6(gear_ratio=9.0)
    assert float(rbx.actuation.output_torque_limit(m9)) == pytest.approx(12.0 * 9 / 6)
    assert float(rbx.actuation.output_no_load_speed(m9)) == pytest.approx(251.2 / 9)


def test_clip_to_motor_envelope_keeps_dtype_and_is_differentiable():
    tau = jnp.array([5.0, -5.0, 0.1], jnp.float32)
    qd = jnp.array([1.0, 2.0, -3.0], jnp.float32)
    out = rbx.actuation.clip_to_motor_envelope(MOTOR, tau, qd)
    assert out.dtype == jnp.float32
    lo, hi = rbx.actuation.torque_limits(MOTOR, qd)
    assert lo.dtype == jnp.float32 and hi.dtype == jnp.float32
    g = jax.grad(
        lambda m: jnp.sum(
            rbx.actuation.clip_to_motor_envelope(m, tau.astype(float), qd.astype(float))
        )
    )(MOTOR)
    assert all(np.isfinite(x) for x in jax.tree.leaves(g))


# ---------------------------------------------------------------- reflected inertia

SYS_P = rbx.actuation.with_rotor_inertia(pendulum.system)
SYS_2R = rbx.actuation.with_rotor_inertia(planar_2r.system)


def test_with_rotor_inertia_is_hash_stable():
    assert rbx.actuation.with_rotor_inertia(pendulum.system) == SYS_P
    assert hash(rbx.actuation.with_rotor_inertia(pendulum.system)) == hash(SYS_P)


def test_pendulum_mass_grows_by_IN2():
    rng = np.random.default_rng(1)
    for _ in range(5):
        m, l, Im, N = (
            rng.uniform(0.2, 2),
            rng.uniform(0.2, 1),
            rng.uniform(1e-5, 1e-3),
            rng.uniform(1, 50),
        )
        base = pendulum.Params(mass=m, length=l, damping=0.1)
        motor = rbx.actuation.DCMotor(rotor_inertia=Im, gear_ratio=N)
        q = jnp.array([rng.uniform(-3, 3)])
        M0 = rbx.mass_matrix(pendulum.system, base, q)
        M1 = rbx.mass_matrix(SYS_P, rbx.actuation.WithRotor(base, motor), q)
        np.testing.assert_allclose(M1 - M0, [[Im * N**2]], rtol=1e-12)
        np.testing.assert_allclose(M1, [[m * l**2 + Im * N**2]], rtol=1e-12)
        # forward dynamics vs the closed form θ̈ = (τ − bθ̇ − mgl sin θ)/(ml² + I N²)
        qd, tau = jnp.array([0.7]), jnp.array([0.3])
        qdd = rbx.forward_dynamics(SYS_P, rbx.actuation.WithRotor(base, motor), q, qd, tau)
        ref = (0.3 - 0.1 * 0.7 - m * 9.81 * l * np.sin(q[0])) / (m * l**2 + Im * N**2)
        np.testing.assert_allclose(qdd, [ref], rtol=1e-12)


def test_planar_2r_diagonal_grows_and_C_G_unchanged():
    base = planar_2r.Params(damping=(0.1, 0.2))
    motors = rbx.actuation.DCMotor(
        rotor_inertia=jnp.array([2e-4, 5e-5]), gear_ratio=jnp.array([50.0, 20.0])
    )
    params = rbx.actuation.WithRotor(base, motors)
    rng = np.random.default_rng(2)
    qs = jnp.asarray(rng.uniform(-3, 3, (16, 2)))
    qds = jnp.asarray(rng.normal(size=(16, 2)))
    dM = jax.vmap(
        lambda q: rbx.mass_matrix(SYS_2R, params, q) - rbx.mass_matrix(planar_2r.system, base, q)
    )(qs)
    np.testing.assert_allclose(
        dM, np.broadcast_to(np.diag([2e-4 * 2500, 5e-5 * 400]), dM.shape), atol=1e-13
    )
    C1 = jax.vmap(lambda q, v: rbx.coriolis_matrix(SYS_2R, params, q, v))(qs, qds)
    C0 = jax.vmap(lambda q, v: rbx.coriolis_matrix(planar_2r.system, base, q, v))(qs, qds)
    np.testing.assert_allclose(C1, C0, atol=1e-13)
    G1 = jax.vmap(lambda q: rbx.gravity_vector(SYS_2R, params, q))(qs)
    G0 = jax.vmap(lambda q: rbx.gravity_vector(planar_2r.system, base, q))(qs)
    np.testing.assert_allclose(G1, G0, atol=1e-13)
    Q1 = jax.vmap(lambda q, v: rbx.generalized_force(SYS_2R, params, q, v))(qs, qds)
    np.testing.assert_allclose(Q1, -np.asarray(qds) * np.array([0.1, 0.2]), atol=1e-14)

    # engine properties: M SPD, Ṁ − 2C skew-symmetric
    def skew_residual(q, v):
        Mdot = jax.jvp(lambda q_: rbx.mass_matrix(SYS_2R, params, q_), (q,), (v,))[1]
        S = Mdot - 2 * rbx.coriolis_matrix(SYS_2R, params, q, v)
        return S + S.T

    np.testing.assert_allclose(jax.vmap(skew_residual)(qs, qds), 0.0, atol=1e-12)
    eig = jax.vmap(lambda q: jnp.linalg.eigvalsh(rbx.mass_matrix(SYS_2R, params, q)))(qs)
    assert np.all(np.asarray(eig) > 0)


def test_rotor_energy_conserved_without_damping():
    base = planar_2r.Params()
    motors = rbx.actuation.DCMotor(
        rotor_inertia=jnp.array([2e-4, 5e-5]), gear_ratio=jnp.array([30.0, 20.0])
    )
    params = rbx.actuation.WithRotor(base, motors)
    tr = rbx.simulate(
        SYS_2R,
        params,
        jnp.array([0.3, -0.5]),
        jnp.array([1.0, 0.0]),
        dt=1e-3,
        steps=2000,
        save_every=100,
    )
    E = jax.vmap(lambda q, v: rbx.total_energy(SYS_2R, params, q, v))(tr.q, tr.qd)
    T_rot = 0.5 * (2e-4 * 900 * 1.0)
    assert float(E[0]) == pytest.approx(
        float(rbx.total_energy(planar_2r.system, base, tr.q[0], tr.qd[0])) + T_rot
    )
    assert np.max(np.abs(np.asarray(E) - float(E[0]))) < 1e-9


def test_rotor_inertia_float32():
    base = pendulum.Params(mass=0.5, length=0.5)
    motor = rbx.actuation.ak80_6()
    q = jnp.array([0.3], jnp.float32)
    M = rbx.mass_matrix(SYS_P, rbx.actuation.WithRotor(base, motor), q)
    assert M.dtype == jnp.float32
    np.testing.assert_allclose(M, [[0.125 + 6.0719e-5 * 36]], rtol=1e-6)


def test_rotor_kinetic_energy_closed_form():
    motors = rbx.actuation.DCMotor(
        rotor_inertia=jnp.array([2e-4, 5e-5]), gear_ratio=jnp.array([30.0, 20.0])
    )
    qd = jnp.array([1.5, -2.0])
    T = rbx.actuation.rotor_kinetic_energy(motors, qd)
    assert float(T) == pytest.approx(0.5 * (2e-4 * (30 * 1.5) ** 2 + 5e-5 * (20 * 2.0) ** 2))
    sys_2r = rbx.actuation.with_rotor_inertia(planar_2r.system)
    base = planar_2r.Params()
    q = jnp.array([0.2, 0.3])
    params = rbx.actuation.WithRotor(base, motors)
    T_sum = rbx.kinetic_energy(planar_2r.system, base, q, qd) + T
    assert float(rbx.kinetic_energy(sys_2r, params, q, qd)) == pytest.approx(float(T_sum))
