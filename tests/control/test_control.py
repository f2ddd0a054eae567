"""Controllers: LQR vs scipy, Lyapunov decrease over a sweep, tracking, torque-limited swing-up."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import rbx
from rbx.systems import pendulum, planar_2r

# DFKI-like pendulum with the AK80-6 rotor reflected through its 6:1 gear
SYS_P = rbx.actuation.with_rotor_inertia(pendulum.system)
MOTOR = rbx.actuation.ak80_6()
PEND = pendulum.Params(mass=0.546, length=0.5, damping=0.05)
MGL = 0.546 * 9.81 * 0.5
UP = jnp.array([math.pi])


# ---------------------------------------------------------------- LQR


def test_linearize_matches_closed_form_upright():
    A, B = rbx.control.linearize(SYS_P, rbx.actuation.WithRotor(PEND, MOTOR), UP)
    J = 0.546 * 0.25 + 6.0719e-5 * 36
    np.testing.assert_allclose(A, [[0, 1], [MGL / J, -0.05 / J]], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(B, [[0], [1 / J]], rtol=1e-12)
    # hanging: stable spring
    A0, _ = rbx.control.linearize(SYS_P, rbx.actuation.WithRotor(PEND, MOTOR), jnp.array([0.0]))
    assert float(A0[1, 0]) == pytest.approx(-MGL / J)


@pytest.mark.parametrize("which", ["pendulum", "planar_2r"])
def test_lqr_matches_scipy(which):
    if which == "pendulum":
        design = rbx.control.lqr_design(
            SYS_P, rbx.actuation.WithRotor(PEND, MOTOR), q_eq=UP, Q=[10.0, 1.0], R=[0.5]
        )
    else:
        p = planar_2r.Params(damping=(0.1, 0.1))
        Q = np.diag([10.0, 5.0, 1.0, 1.0]) + 0.1
        design = rbx.control.lqr_design(
            planar_2r.system, p, q_eq=jnp.array([math.pi / 2, 0.0]), Q=Q, R=[1.0, 2.0]
        )
        # upright arm: the holding torque is zero (G = 0 there)
        np.testing.assert_allclose(design.tau_eq, 0.0, atol=1e-12)
    A, B = np.asarray(design.A), np.asarray(design.B)
    n = B.shape[1]
    Qm = np.diag([10.0, 1.0]) if which == "pendulum" else np.diag([10.0, 5.0, 1.0, 1.0]) + 0.1
    Rm = np.diag([0.5]) if which == "pendulum" else np.diag([1.0, 2.0])
    X = scipy.linalg.solve_continuous_are(A, B, Qm, Rm)
    K = np.linalg.solve(Rm, B.T @ X)
    np.testing.assert_allclose(design.P, X, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(design.K, K, rtol=1e-9, atol=1e-10)
    assert design.K.shape == (n, 2 * n)
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    assert bool(design.converged)


def test_care_without_a_stabilising_solution_raises_or_is_flagged():
    di = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    # Q = 0 on the double integrator: the Hamiltonian's eigenvalues are all 0 (the sign
    # iteration returned NaN); an uncontrollable unstable mode: it returned an indefinite X
    # (eigenvalue −0.5) whose closed loop keeps the eigenvalue +1; R = 0
    cases = [
        (*di, np.zeros((2, 2)), np.eye(1)),
        (np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)),
        (*di, np.eye(2), np.zeros((1, 1))),
    ]
    for A, B, Q, R in cases:
        with pytest.raises(ValueError, match="no stabilising solution"):
            rbx.control.solve_continuous_are(A, B, Q, R)
        with pytest.raises(ValueError, match="no stabilising solution"):
            rbx.control.lqr_gain(A, B, Q, R)
    jax.jit(rbx.control.solve_continuous_are)(*cases[1])  # traced: no check, no raise
    # lqr_design (jitted) flags it instead: R = 0 on the upright pendulum
    bad = rbx.control.lqr_design(
        SYS_P, rbx.actuation.WithRotor(PEND, MOTOR), q_eq=UP, Q=[10.0, 1.0], R=[0.0]
    )
    assert not bool(bad.converged)


def test_care_random_systems_vs_scipy_and_float32():
    rng = np.random.default_rng(3)
    for n, k in [(3, 1), (8, 3)]:
        A = rng.normal(size=(n, n))
        B = rng.normal(size=(n, k))
        L = rng.normal(size=(n, n))
        Q = L @ L.T + 0.1 * np.eye(n)
        R = np.diag(rng.uniform(0.5, 2, k))
        X = rbx.control.solve_continuous_are(A, B, Q, R)
        Xs = scipy.linalg.solve_continuous_are(A, B, Q, R)
        np.testing.assert_allclose(X, Xs, rtol=1e-8, atol=1e-9 * np.abs(Xs).max())
    X32 = rbx.control.solve_continuous_are(*(jnp.asarray(x, jnp.float32) for x in (A, B, Q, R)))
    assert X32.dtype == jnp.float32
    np.testing.assert_allclose(X32, Xs, rtol=2e-3, atol=2e-3 * np.abs(Xs).max())


def test_region_level_keeps_lqr_unsaturated():
    design = rbx.control.lqr_design(
        SYS_P, rbx.actuation.WithRotor(PEND, MOTOR), q_eq=UP, Q=[10.0, 1.0], R=[1.0]
    )
    umax = 0.8
    rho = float(rbx.control.lqr_region_level(design, umax))
    # boundary of the ellipsoid x̃ᵀ P x̃ = ρ: max |K x̃| is exactly u_max
    P, K = np.asarray(design.P), np.asarray(design.K)
    Lc = np.linalg.cholesky(np.linalg.inv(P))
    ang = np.linspace(0, 2 * np.pi, 2001)
    x = np.sqrt(rho) * (Lc @ np.stack([np.cos(ang), np.sin(ang)]))
    np.testing.assert_allclose(np.einsum("ij,ji->i", x.T @ P, x), rho, rtol=1e-10)
    assert np.max(np.abs(K @ x)) == pytest.approx(umax, rel=1e-5)
    st = rbx.State(jnp.asarray(math.pi + x[0]), jnp.asarray(x[1]))
    np.testing.assert_allclose(
        jax.vmap(lambda q, v: rbx.control.region_value(design.P, UP, rbx.State(q[None], v[None])))(
            st.q, st.qd
        ),
        rho,
        rtol=1e-10,
    )


def test_region_level_counts_the_holding_torque():
    """Off the upright the LQR holds τ_eq = G(q_eq) ≠ 0: on the level set of
    lqr_region_level the full output τ_eq − K x̃ stays within ± u_max, and touches it."""
    arm = planar_2r.Params(damping=(0.1, 0.1))
    q_eq = jnp.array([0.3, 0.4])
    design = rbx.control.lqr_design(planar_2r.system, arm, q_eq=q_eq, Q=[10.0] * 4, R=[1.0, 1.0])
    tau_eq = np.asarray(design.tau_eq)
    G = np.asarray(rbx.gravity_vector(planar_2r.system, arm, q_eq))
    np.testing.assert_allclose(tau_eq, G, rtol=1e-12)
    umax = 1.5 * np.max(np.abs(tau_eq))
    rho = float(rbx.control.lqr_region_level(design, umax))
    P, K = np.asarray(design.P), np.asarray(design.K)
    # samples on the boundary x̃ᵀ P x̃ = ρ, plus each row's maximiser ±P⁻¹Kᵢᵀ √(ρ/dᵢ)
    rng = np.random.default_rng(0)
    z = rng.normal(size=(4, 4000))
    L = np.linalg.cholesky(np.linalg.inv(P))
    x = L @ (z / np.linalg.norm(z, axis=0)) * np.sqrt(rho)
    Pinv_Kt = np.linalg.solve(P, K.T)
    d = np.einsum("ij,ji->i", K, Pinv_Kt)
    x = np.concatenate([x, Pinv_Kt * np.sqrt(rho / d), -Pinv_Kt * np.sqrt(rho / d)], axis=1)
    tau = tau_eq[:, None] - K @ x
    assert np.max(np.abs(tau)) == pytest.approx(umax, rel=1e-9)
    # ignoring τ_eq (ρ = min u²/d) would saturate on its own level set
    rho_zero = np.min(umax**2 / d)
    assert rho_zero > rho
    assert np.max(np.abs(tau_eq[:, None] - K @ (x * np.sqrt(rho_zero / rho)))) > 1.1 * umax
    # a torque limit below the holding torque leaves no unsaturated region
    assert float(rbx.control.lqr_region_level(design, 0.5 * np.max(np.abs(tau_eq)))) == 0.0


@rbx.params_dataclass
class CartPoleParams:
    mc: float = 1.0
    mp: float = 0.3
    l: float = 0.5  # noqa: E741
    g: float = 9.81


def _cart_pole_T(p, q, qd):
    vx = qd[0] + p.l * jnp.cos(q[1]) * qd[1]
    vy = p.l * jnp.sin(q[1]) * qd[1]
    return 0.5 * p.mc * qd[0] ** 2 + 0.5 * p.mp * (vx**2 + vy**2)


CART_POLE = rbx.System(
    _cart_pole_T,
    lambda p, q: -p.mp * p.g * p.l * jnp.cos(q[1]),
    n_q=2,
    coordinate_names=("x", "theta"),
    name="cart_pole",
)


def test_prismatic_coordinates_are_not_wrapped():
    """Cart-pole (x [m], θ [rad]) about the upright: with wrap=(False, True) the cart
    error is used as it is and only the angle error is wrapped (numpy reference)."""
    cp = CartPoleParams()
    design = rbx.control.lqr_design(
        CART_POLE, cp, q_eq=jnp.array([0.0, math.pi]), Q=[1.0, 10.0, 1.0, 1.0], R=[0.1]
    )
    # cart 2π + 0.1 m away (a wrap would make it 0.1 m), pole at −π + 0.05 ≡ π + 0.05
    q, qd = np.array([2 * math.pi + 0.1, -math.pi + 0.05]), np.array([0.2, -0.3])
    x_ref = np.array([2 * math.pi + 0.1, 0.05, 0.2, -0.3])
    P, K = np.asarray(design.P), np.asarray(design.K)
    state = rbx.State(jnp.asarray(q), jnp.asarray(qd))
    mask = (False, True)
    np.testing.assert_allclose(
        rbx.control.region_value(design.P, design.q_eq, state, wrap=mask),
        x_ref @ P @ x_ref,
        rtol=1e-12,
    )
    ctrl = rbx.control.lqr_controller(design, wrap=mask)
    np.testing.assert_allclose(
        ctrl(cp, state, 0.0), np.asarray(design.tau_eq) - K @ x_ref, rtol=1e-12, atol=1e-12
    )
    # the switch uses the same mask
    far = rbx.control.pd_controller(kp=0.0, kd=0.0, q_ref=jnp.zeros(2))
    level = float(x_ref @ P @ x_ref)
    inside = rbx.control.switching_controller(
        far, ctrl, P=design.P, q_target=design.q_eq, level=1.01 * level, wrap=mask
    )
    outside = rbx.control.switching_controller(
        far, ctrl, P=design.P, q_target=design.q_eq, level=0.99 * level, wrap=mask
    )
    np.testing.assert_allclose(inside(cp, state, 0.0), ctrl(cp, state, 0.0), rtol=1e-12)
    np.testing.assert_allclose(outside(cp, state, 0.0), 0.0, atol=1e-12)
    # wrap=True wraps every coordinate (the cart error becomes 0.1 m)
    x_all = np.array([0.1, 0.05, 0.2, -0.3])
    np.testing.assert_allclose(
        rbx.control.region_value(design.P, design.q_eq, state), x_all @ P @ x_all, rtol=1e-9
    )
    with pytest.raises(ValueError, match="one bool per coordinate"):
        rbx.control.lqr_controller(design, wrap=(True, True, False))


# ---------------------------------------------------------------- Lyapunov over a sweep

ARM = planar_2r.Params(damping=(0.05, 0.02))
KP = jnp.array([[30.0, 5.0], [5.0, 20.0]])
KD = jnp.array([[8.0, 1.0], [1.0, 6.0]])
Q_REF = jnp.array([0.6, -0.4])


def lyapunov_V(params, state):
    e = Q_REF - state.q
    M = rbx.mass_matrix(planar_2r.system, params, state.q)
    return 0.5 * state.qd @ M @ state.qd + 0.5 * e @ KP @ e


def _max_increase(params, carry, state, t):
    del t
    v_prev, worst = carry
    v = lyapunov_V(params, state)
    return v, jnp.maximum(worst, v - v_prev)


def test_pd_gravity_lyapunov_rate_closed_form():
    ctrl = rbx.control.pd_gravity_controller(planar_2r.system, kp=KP, kd=KD, q_ref=Q_REF)
    accel = rbx.sim.make_accel(planar_2r.system, ARM, ctrl)
    rng = np.random.default_rng(4)
    qs, qds = rng.uniform(-3, 3, (64, 2)), rng.normal(size=(64, 2)) * 2

    def vdot(q, qd):
        return jax.jvp(
            lambda q_, v_: lyapunov_V(ARM, rbx.State(q_, v_)), (q, qd), (qd, accel(q, qd, 0.0))
        )[1]

    ref = -np.einsum("bi,ij,bj->b", qds, KD, qds) - np.einsum(
        "bi,i,bi->b", qds, np.array([0.05, 0.02]), qds
    )
    np.testing.assert_allclose(
        jax.vmap(vdot)(jnp.asarray(qs), jnp.asarray(qds)), ref, rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize("gravity_compensation", [True, False])
def test_pd_gravity_lyapunov_nonincreasing_over_sweep(gravity_compensation):
    """V = ½ q̇ᵀMq̇ + ½ eᵀK_p e is non-increasing along 256 rollouts (RK4, h = 2 ms, 3 s).

    Tolerance: RK4's local error at h = 2 ms is far below 1e-9 J per step here
    (measured: every step decreases V, the largest step change is −4.7e-11 J,
    with V₀ ≤ 300 J), so any step with ΔV > 1e-9 J is a real increase.
    Without gravity compensation the check must find increases (the test
    can fail).
    """
    if gravity_compensation:
        ctrl = rbx.control.pd_gravity_controller(planar_2r.system, kp=KP, kd=KD, q_ref=Q_REF)
    else:
        ctrl = rbx.control.pd_controller(kp=KP, kd=KD, q_ref=Q_REF)
    states = rbx.sim.random_states(jax.random.key(0), [(-np.pi, np.pi)] * 2, [(-3.0, 3.0)] * 2, 256)
    V0 = jax.vmap(lambda q, v: lyapunov_V(ARM, rbx.State(q, v)))(states.q, states.qd)

    reduce = jax.tree_util.Partial(_max_increase)
    # init carry per rollout: the sweep feeds the same init to all; start from +inf
    # so the first comparison (x₀ vs itself) gives −inf and is harmless
    init = (jnp.asarray(jnp.inf), jnp.asarray(-jnp.inf))
    res = rbx.sweep(
        planar_2r.system,
        ARM,
        states.q,
        states.qd,
        dt=2e-3,
        steps=1500,
        controller=ctrl,
        reduce=reduce,
        init=init,
    )
    worst = np.asarray(res.carry[1])
    Vf = np.asarray(res.carry[0])
    if gravity_compensation:
        assert worst.max() <= 1e-9, worst.max()
        assert np.all(Vf <= np.asarray(V0) + 1e-9)
        assert np.median(Vf / np.asarray(V0)) < 0.2
    else:
        assert worst.max() > 1e-3


# ---------------------------------------------------------------- tracking


def test_computed_torque_error_dynamics_closed_form():
    """With an exact model, e = q_r − q obeys ë + 10 ė + 25 e = 0 (critically damped)."""
    sys_m = rbx.actuation.with_friction(rbx.actuation.with_rotor_inertia(planar_2r.system))
    motors = rbx.actuation.DCMotor(
        rotor_inertia=jnp.array([1e-4, 1e-4]), gear_ratio=jnp.array([30.0, 30.0])
    )
    fp = rbx.actuation.FrictionParams(
        viscous=jnp.array([0.1, 0.2]), coulomb=jnp.array([0.1, 0.05]), velocity_scale=0.05
    )
    params = rbx.actuation.WithFriction(rbx.actuation.WithRotor(planar_2r.Params(), motors), fp)
    ref = rbx.control.sinusoidal_reference(
        offset=[0.3, 0.5], amplitude=[0.5, 0.8], frequency=[0.5, 0.8], phase=[0.0, 1.0]
    )
    ctrl = rbx.control.computed_torque_controller(sys_m, ref, kp=25.0, kd=10.0)
    q0, qd0 = jnp.array([0.0, 0.0]), jnp.array([0.0, 0.0])
    tr = rbx.simulate(sys_m, params, q0, qd0, dt=1e-3, steps=3000, controller=ctrl, save_every=50)
    qr, qdr, _ = jax.vmap(ref)(tr.t)
    e0 = np.asarray(ref(0.0)[0]) - np.asarray(q0)
    ed0 = np.asarray(ref(0.0)[1]) - np.asarray(qd0)
    t = np.asarray(tr.t)[:, None]
    e_ref = (e0 + (ed0 + 5 * e0) * t) * np.exp(-5 * t)
    np.testing.assert_allclose(np.asarray(qr - tr.q), e_ref, atol=1e-8)


def test_references():
    f = lambda a, t: a * jnp.stack([jnp.sin(2.0 * t), t**3])
    ref = rbx.control.trajectory_reference(f, 1.5)
    q, qd, qdd = ref(jnp.asarray(0.7))
    np.testing.assert_allclose(q, [1.5 * np.sin(1.4), 1.5 * 0.343], rtol=1e-14)
    np.testing.assert_allclose(qd, [3.0 * np.cos(1.4), 4.5 * 0.49], rtol=1e-14)
    np.testing.assert_allclose(qdd, [-6.0 * np.sin(1.4), 9.0 * 0.7], rtol=1e-14)
    s = rbx.control.sinusoidal_reference(offset=[0.1], amplitude=[0.4], frequency=0.5, phase=0.3)
    auto = rbx.control.trajectory_reference(lambda t: 0.1 + 0.4 * jnp.sin(np.pi * t + 0.3)[None])
    for a, b in zip(s(1.3), auto(jnp.asarray(1.3)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13)


def test_gains_are_traced_and_outputs_keep_float32():
    ctrl = rbx.control.pd_gravity_controller(planar_2r.system, kp=KP, kd=KD, q_ref=Q_REF)
    # vmap over gains: the Partial's leaves are traced
    kps = jnp.stack([KP, 2 * KP])
    st = rbx.State(jnp.array([0.1, 0.2]), jnp.array([0.3, -0.1]))
    taus = jax.vmap(
        lambda kp: rbx.control.pd_gravity_controller(planar_2r.system, kp=kp, kd=KD, q_ref=Q_REF)(
            ARM, st, 0.0
        )
    )(kps)
    G = rbx.gravity_vector(planar_2r.system, ARM, st.q)
    np.testing.assert_allclose(taus[1] - G, 2 * (taus[0] - G) - KD @ (-st.qd), rtol=1e-12)
    # controllers built alike compare equal (one compiled rollout serves both)
    assert jax.tree.structure(ctrl) == jax.tree.structure(
        rbx.control.pd_gravity_controller(planar_2r.system, kp=2 * KP, kd=KD, q_ref=Q_REF)
    )
    st32 = rbx.State(st.q.astype(jnp.float32), st.qd.astype(jnp.float32))
    assert ctrl(ARM, st32, 0.0).dtype == jnp.float32
    sat = rbx.control.motor_limited(
        ctrl, rbx.actuation.DCMotor(stall_torque=0.5, no_load_speed=100.0, gear_ratio=10.0)
    )
    assert sat(ARM, st32, 0.0).dtype == jnp.float32


# ---------------------------------------------------------------- torque-limited swing-up


def _swing_up_metrics(umax, damping, *, motor=MOTOR, t_final=10.0, dt=5e-3):
    params = rbx.actuation.WithRotor(PEND.replace(damping=damping), motor)
    ctrl, _ = rbx.control.swing_up_controller(
        SYS_P, params, torque_limit=umax, gain=1.0, Q=[10.0, 1.0], R=[1.0], q_target=UP
    )
    ctrl = rbx.control.motor_limited(ctrl, motor)
    steps = int(round(t_final / dt))
    tr = rbx.simulate(
        SYS_P, params, jnp.array([0.0]), jnp.array([0.0]), dt=dt, steps=steps, controller=ctrl
    )
    err = jnp.abs(rbx.core.wrap_angle(tr.q[:, 0] - math.pi))
    near = (err < 0.05) & (jnp.abs(tr.qd[:, 0]) < 0.2)
    # swing-up time: first time after which the state stays near the upright
    last_out = jnp.max(jnp.where(~near, jnp.arange(near.size), -1))
    t_up = jnp.where(
        last_out + 1 < near.size, tr.t[jnp.minimum(last_out + 1, near.size - 1)], jnp.inf
    )
    return t_up, jnp.max(jnp.abs(tr.tau)), err[-1], tr.q[:, 0]


def test_swing_up_needs_pumping_and_succeeds_within_10s():
    umaxs = jnp.array([0.25, 0.5, 0.95]) * MGL  # all below m g l = 2.68 N·m
    dampings = jnp.array([0.0, 0.05])
    U, B = jnp.meshgrid(umaxs, dampings, indexing="ij")
    t_up, tau_max, err_end, q = jax.vmap(_swing_up_metrics)(U.ravel(), B.ravel())
    t_up, tau_max = np.asarray(t_up), np.asarray(tau_max)
    assert np.all(np.isfinite(t_up)) and np.all(t_up < 10.0), t_up
    assert np.all(tau_max <= np.asarray(U.ravel()) + 1e-12)
    assert np.all(np.asarray(err_end) < 1e-3)
    # energy pumping was needed: going from rest to the top in one direction
    # takes work ∫τ dθ ≤ u_max π, so for u_max < 2 m g l / π the pendulum must
    # swing back and forth (θ changes sign) before it reaches the top
    qn = np.asarray(q)[np.asarray(U.ravel()) < 2 * MGL / np.pi]
    assert len(qn) == 4
    for row in qn:
        i_top = np.argmax(np.abs(np.cos(row) + 1) < 1e-2)
        assert np.any(row[:i_top] < -0.1) and np.any(row[:i_top] > 0.1)
    # a smaller torque limit takes longer (more pump cycles)
    t_up = t_up.reshape(U.shape)
    assert t_up[0, 0] > t_up[-1, 0]


def test_energy_shaping_alone_pumps_energy_monotonically():
    params = rbx.actuation.WithRotor(PEND.replace(damping=0.05), MOTOR)
    ctrl = rbx.control.energy_shaping_controller(SYS_P, gain=1.0, torque_limit=1.0, q_target=UP)
    tr = rbx.simulate(
        SYS_P,
        params,
        jnp.array([0.0]),
        jnp.array([0.0]),
        dt=5e-3,
        steps=1000,
        controller=ctrl,
        save_every=5,
    )
    E = np.asarray(jax.vmap(lambda q, v: rbx.total_energy(SYS_P, params, q, v))(tr.q, tr.qd))
    E_top = float(rbx.potential_energy(SYS_P, params, UP))
    assert E_top == pytest.approx(2 * MGL)
    # below the target E never decreases (friction compensated); once at E* it
    # stays there (RK4 at h = 5 ms: energy error per step ~1e-6 J at 9 rad/s,
    # hence the 1e-4 J band)
    below = E[:-1] < E_top - 1e-4
    assert np.all(np.diff(E)[below] >= -1e-9)
    reached = np.argmax(E > E_top - 1e-4)
    assert 0 < reached < len(E) - 50
    np.testing.assert_allclose(E[reached:], E_top, atol=1e-4)
    assert np.max(np.abs(np.asarray(tr.tau))) <= 1.0 + 1e-12


def test_constant_reference_lqr_gain_and_torque_clipped():
    q_r, qd_r, qdd_r = rbx.control.constant_reference([0.3, -0.2])(jnp.asarray(4.0))
    np.testing.assert_array_equal(q_r, [0.3, -0.2])
    np.testing.assert_array_equal(qd_r, 0.0)
    np.testing.assert_array_equal(qdd_r, 0.0)
    # lqr_gain on a double integrator against scipy's CARE
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    Q, R = np.diag([4.0, 1.0]), np.array([[0.25]])
    K, X = rbx.control.lqr_gain(A, B, Q, R)
    X_ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(X, X_ref, rtol=1e-12)
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ X_ref), rtol=1e-12)
    # torque_clipped: τ = clip(c(x), −u, u) per joint (u traced, scalar or per joint)
    pd = rbx.control.pd_controller(kp=10.0, kd=0.0, q_ref=jnp.zeros(2))
    state = rbx.State(jnp.array([0.5, -0.05]), jnp.zeros(2))
    np.testing.assert_allclose(rbx.control.torque_clipped(pd, 1.0)(None, state, 0.0), [-1.0, 0.5])
    per_joint = rbx.control.torque_clipped(pd, jnp.array([10.0, 0.2]))
    np.testing.assert_allclose(per_joint(None, state, 0.0), [-5.0, 0.2])
