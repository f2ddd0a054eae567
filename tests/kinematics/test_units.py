"""rbx.units: exact conversion factors and the pose-convention round trip."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from rbx import kinematics as rot
from rbx import kinematics as units


def test_factors():
    assert units.METRE_PER_INCH == 0.0254
    np.testing.assert_allclose(units.metres_to_inches(1.0), 39.37007874015748, rtol=1e-15)
    np.testing.assert_allclose(units.inches_to_metres(100.0), 2.54, rtol=1e-15)
    np.testing.assert_allclose(units.radians_to_degrees(np.pi), 180.0, rtol=1e-15)
    np.testing.assert_allclose(units.radians_to_degrees(1.0), 57.29577951308232, rtol=1e-15)
    np.testing.assert_allclose(units.degrees_to_radians(90.0), np.pi / 2, rtol=1e-15)
    np.testing.assert_allclose(units.joules_to_foot_pounds(1.0), 0.737562149, rtol=1e-9)
    # 1 ft·lbf = 0.3048 m × 0.45359237 kg × 9.80665 m/s² (exact definitions)
    np.testing.assert_allclose(
        units.foot_pounds_to_joules(1.0), 0.3048 * 0.45359237 * 9.80665, rtol=1e-10
    )
    x = np.linspace(-3, 3, 7)
    np.testing.assert_allclose(units.inches_to_metres(units.metres_to_inches(x)), x, rtol=1e-15)
    assert units.metres_to_inches(2).dtype == jnp.result_type(float)  # ints become floats


def test_pose_round_trip():
    rng = np.random.default_rng(3)
    quats = rng.normal(size=(200, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    lock = Rotation.from_euler("xyz", [[0.4, np.pi / 2, -1.0], [1.0, -np.pi / 2, 2.0]]).as_quat()
    near = Rotation.from_euler("xyz", [[0.4, np.pi / 2 - 1e-8, -1.0]]).as_quat()
    quats = np.concatenate([quats, lock[:, [3, 0, 1, 2]], near[:, [3, 0, 1, 2]], [[1, 0, 0, 0]]])
    pos = rng.normal(size=(len(quats), 3))
    f = jax.jit(jax.vmap(units.pose_to_inches_rpy_degrees))
    g = jax.jit(jax.vmap(units.pose_from_inches_rpy_degrees))
    p_in, rpy_deg = f(pos, quats)
    np.testing.assert_allclose(p_in, pos / 0.0254, rtol=1e-15)
    # the degrees describe the same rotation (SciPy, extrinsic xyz)
    R_ref = Rotation.from_quat(quats[:, [1, 2, 3, 0]]).as_matrix()
    R_deg = Rotation.from_euler("xyz", np.asarray(rpy_deg), degrees=True).as_matrix()
    np.testing.assert_allclose(R_deg, R_ref, atol=1e-14)
    p_back, q_back = g(p_in, rpy_deg)
    np.testing.assert_allclose(p_back, pos, atol=1e-12, rtol=0)
    err = np.minimum(
        np.linalg.norm(np.asarray(q_back) - quats, axis=1),
        np.linalg.norm(np.asarray(q_back) + quats, axis=1),
    )
    assert err.max() <= 1e-12, err.max()
    assert np.all(jax.vmap(lambda a, b: rot.quat_allclose(a, b, atol=1e-12))(q_back, quats))
    # and the other way round: (inches, degrees) → (m, quaternion) → (inches, degrees)
    p2, rpy2 = f(p_back, q_back)
    np.testing.assert_allclose(p2, p_in, atol=1e-12, rtol=0)
    regular = np.abs(np.cos(np.radians(np.asarray(rpy_deg)[:, 1]))) > 1e-6
    np.testing.assert_allclose(np.asarray(rpy2)[regular], np.asarray(rpy_deg)[regular], atol=1e-10)


def test_float32_keeps_dtype():
    p = jnp.ones(3, jnp.float32)
    q = jnp.array([1.0, 0, 0, 0], jnp.float32)
    a, b = units.pose_to_inches_rpy_degrees(p, q)
    assert a.dtype == b.dtype == jnp.float32
    c, d = units.pose_from_inches_rpy_degrees(a, b)
    assert c.dtype == d.dtype == jnp.float32
    for f in (units.metres_to_inches, units.radians_to_degrees, units.joules_to_foot_pounds):
        assert f(p).dtype == jnp.float32


def test_foot_pound_force_is_the_exact_product_of_its_definitions():
    """1 ft·lbf = 0.3048 m × 0.45359237 kg × 9.80665 m/s², exactly 1.3558179483314004 J."""
    from fractions import Fraction

    exact = Fraction("0.3048") * Fraction("0.45359237") * Fraction("9.80665")
    assert exact == Fraction("1.3558179483314004")
    assert units.JOULE_PER_FOOT_POUND_FORCE == float(exact)  # the nearest double
    assert float(units.foot_pounds_to_joules(1.0)) == float(exact)
    assert float(units.joules_to_foot_pounds(float(exact))) == 1.0
