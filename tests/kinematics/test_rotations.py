"""rbx.rotations against SciPy's Rotation (scalar-last quaternions there) and the closed forms."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from rbx import kinematics as rot

RNG = np.random.default_rng(1)
N = 64


def _to_wxyz(q_xyzw):
    return np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], axis=-1)


RPY = np.concatenate(
    [
        RNG.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], size=(N, 3)),
        [[0.3, np.pi / 2, -0.4], [0.3, -np.pi / 2, 1.2], [0.0, 0.0, 0.0], [np.pi, 0.0, 0.0]],
        [[0.1, np.pi / 2 - 1e-9, 0.2], [-2.0, -np.pi / 2 + 1e-7, 3.0]],
    ]
)
REF = Rotation.from_euler("xyz", RPY)  # extrinsic x-y-z = Rz(yaw) Ry(pitch) Rx(roll)


@jax.jit
def _all(rpy):
    R = jax.vmap(rot.rpy_to_matrix)(rpy)
    q = jax.vmap(rot.rpy_to_quat)(rpy)
    return dict(
        R=R,
        q=q,
        q_from_R=jax.vmap(rot.matrix_to_quat)(R),
        R_from_q=jax.vmap(rot.quat_to_matrix)(q),
        rpy_from_R=jax.vmap(rot.matrix_to_rpy)(R),
        rpy_from_q=jax.vmap(rot.quat_to_rpy)(q),
        aa=jax.vmap(rot.matrix_to_axis_angle)(R),
    )


@functools.cache
def _out():
    """Every conversion of the N draws, computed once per process when a test first asks."""
    return {k: np.asarray(v) if not isinstance(v, tuple) else v for k, v in _all(RPY).items()}


def test_matrix_and_quaternion_match_scipy():
    out = _out()
    np.testing.assert_allclose(out["R"], REF.as_matrix(), atol=1e-15)
    q_ref = _to_wxyz(REF.as_quat())
    for q in (out["q"], out["q_from_R"]):
        assert np.all(q[:, 0] >= 0)  # canonical representative
        assert np.all(jax.vmap(lambda a, b: rot.quat_allclose(a, b, atol=1e-14))(q, q_ref))
    np.testing.assert_allclose(out["R_from_q"], REF.as_matrix(), atol=1e-15)


def test_rpy_round_trip_including_gimbal_lock():
    out = _out()
    for key in ("rpy_from_R", "rpy_from_q"):
        rpy = out[key]
        assert np.all(np.isfinite(rpy))
        np.testing.assert_allclose(jax.vmap(rot.rpy_to_matrix)(rpy), REF.as_matrix(), atol=2e-15)
        regular = np.abs(np.cos(RPY[:, 1])) > 1e-6
        np.testing.assert_allclose(rpy[regular], RPY[regular], atol=1e-13)
        np.testing.assert_allclose(np.abs(rpy[:, 1]), np.abs(RPY[:, 1]), atol=1e-14)


def test_gimbal_lock_conventions():
    for pitch in (np.pi / 2, -np.pi / 2):
        R = rot.rpy_to_matrix(np.array([0.7, pitch, 0.2]))
        rpy = np.asarray(rot.matrix_to_rpy(R))
        assert rpy[2] == 0.0 and np.isclose(rpy[1], pitch, atol=1e-15)
        # only roll − yaw (pitch = +π/2) or roll + yaw (pitch = −π/2) is defined
        expected = 0.7 - 0.2 if pitch > 0 else 0.7 + 0.2
        np.testing.assert_allclose(rpy[0], expected, atol=1e-14)
        assert bool(rot.is_gimbal_locked(rpy))
        g = jax.grad(lambda R_: jnp.sum(rot.matrix_to_rpy(R_)))(R)
        assert np.all(np.isfinite(np.asarray(g)))
    # the report's asin-based pitch overflows its domain by rounding; atan2 needs no clip
    R = Rotation.from_euler("xyz", [0.0, np.pi / 2, 0.0]).as_matrix()
    R[2, 0] = -1.0 - 1e-16 * 4
    assert np.isfinite(np.asarray(rot.matrix_to_rpy(R))).all()


def test_axis_angle():
    out = _out()
    axis, angle = out["aa"]
    rv = REF.as_rotvec()
    np.testing.assert_allclose(np.asarray(angle), np.linalg.norm(rv, axis=1), atol=1e-13)
    big = np.linalg.norm(rv, axis=1) > 1e-6
    np.testing.assert_allclose(
        np.asarray(axis)[big], rv[big] / np.linalg.norm(rv[big], axis=1, keepdims=True), atol=1e-12
    )
    R = jax.vmap(rot.axis_angle_to_matrix)(axis, angle)
    np.testing.assert_allclose(R, REF.as_matrix(), atol=1e-14)
    q = jax.vmap(rot.axis_angle_to_quat)(axis, angle)
    assert np.all(jax.vmap(rot.quat_allclose)(q, out["q"]))
    a, th = rot.quat_to_axis_angle(np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(a, [1, 0, 0])
    assert float(th) == 0.0


def test_quaternion_sign_ambiguity_and_distance():
    out = _out()
    q = out["q"][:8]
    q2 = out["q"][8:16]
    d = np.asarray(jax.vmap(rot.quat_distance)(q, q2))
    d_neg = np.asarray(jax.vmap(rot.quat_distance)(q, -q2))
    np.testing.assert_allclose(d, d_neg, atol=0)
    ref = (Rotation.from_quat(REF.as_quat()[:8]).inv() * REF[8:16]).magnitude()
    np.testing.assert_allclose(d, ref, atol=1e-12)
    assert np.all(jax.vmap(rot.quat_allclose)(q, -q))
    assert not bool(rot.quat_allclose(q[0], q2[0]))
    # precise for nearby rotations (2 arccos|a·b| would lose half the digits)
    small = Rotation.from_rotvec([1e-9, 0, 0])
    a = _to_wxyz((REF[0] * small).as_quat())
    np.testing.assert_allclose(rot.quat_distance(out["q"][0], a), 1e-9, rtol=1e-6)
    np.testing.assert_allclose(rot.quat_canonical(-q[0]), q[0])


def test_quaternion_product_composes_rotations():
    out = _out()
    a, b = out["q"][0], out["q"][1]
    ab = rot.quat_multiply(a, b)
    np.testing.assert_allclose(rot.quat_to_matrix(ab), out["R"][0] @ out["R"][1], atol=1e-15)
    np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_conjugate(a)), out["R"][0].T, atol=1e-15)


def test_vmap_matches_single_and_float32():
    out = _out()
    i = 5
    np.testing.assert_allclose(rot.matrix_to_rpy(out["R"][i]), out["rpy_from_R"][i], atol=1e-15)
    np.testing.assert_allclose(rot.matrix_to_quat(out["R"][i]), out["q_from_R"][i], atol=1e-15)
    r32 = jnp.asarray(RPY[i], jnp.float32)
    for f in (rot.rpy_to_matrix, rot.rpy_to_quat):
        assert f(r32).dtype == jnp.float32
    R32 = rot.rpy_to_matrix(r32)
    for f in (rot.matrix_to_rpy, rot.matrix_to_quat):
        assert f(R32).dtype == jnp.float32
    np.testing.assert_allclose(rot.matrix_to_rpy(R32), RPY[i], atol=1e-5)


def test_log_so3_accuracy_in_ulp_against_mpmath():
    """‖log(R) − ω‖ in ulp of ‖ω‖ for θ ∈ [1e-8, π], R = exp([ω]) evaluated by mpmath at 40
    digits and rounded once to float64 (so ω is its logarithm to ~1 ulp). The series of
    2 atan(u)/u used up to θ ≈ 0.2 cost up to ~400 ulp there; now ≤ 2 ulp measured."""
    import mpmath as mp

    mp.mp.dps = 40
    rng = np.random.default_rng(11)
    thetas = np.concatenate([np.geomspace(1e-8, 3.0, 80), np.pi - np.geomspace(1e-8, 0.1, 12)])
    thetas = np.concatenate([thetas, np.linspace(0.1, 0.3, 20), [np.pi]])
    omegas, Rs = [], []
    for th in thetas:
        a = rng.normal(size=3)
        w = th * a / np.linalg.norm(a)
        W = mp.matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        E = mp.expm(W)
        Rs.append([[float(E[i, j]) for j in range(3)] for i in range(3)])
        omegas.append(w)
    got = np.asarray(jax.jit(jax.vmap(rot.log_so3))(np.array(Rs)))
    ulp = []
    for g, w in zip(got, omegas, strict=True):
        d = [mp.mpf(float(x)) - mp.mpf(float(y)) for x, y in zip(g, w, strict=True)]
        e = mp.sqrt(sum(x * x for x in d))
        if np.pi - np.linalg.norm(w) < 1e-6:  # ±ω are both logarithms at π
            e = min(
                e,
                mp.sqrt(
                    sum(
                        (mp.mpf(float(x)) + mp.mpf(float(y))) ** 2
                        for x, y in zip(g, w, strict=True)
                    )
                ),
            )
        ulp.append(float(e / (np.linalg.norm(w) * 2.0**-52)))
    assert max(ulp) <= 4.0, (thetas[int(np.argmax(ulp))], max(ulp))
