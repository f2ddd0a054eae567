"""SO(3) and SE(3): hat/vee, closed-form exp and log (Rodrigues), adjoint, screw axes.

Conventions follow Lynch & Park, *Modern Robotics* (and the ``modern_robotics``
package): a twist / screw axis is a 6-vector ordered ``(ω, v)``; a pose is a
4×4 homogeneous matrix ``T = [[R, p], [0, 1]]``.

Every function is written for one example (batch with ``jax.vmap``), keeps the
input dtype, and is safe under ``jit``/``vmap``/``grad``: the trigonometric
coefficients switch to Taylor series near θ = 0, and the logarithm goes
through a branch-wise (Shepperd) quaternion so that values *and* derivatives
stay finite and exact at the identity and at rotation angle θ = π.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._rotations import matrix_to_quat

# θ² below which the Taylor series are used. The series are carried to θ⁸, so
# their truncation error there is < 1e-19 and the closed forms, used above,
# lose at most ~1e-13 to cancellation.
_SMALL_THETA2 = 1e-2
# ‖q_v‖² = sin²(θ/2) below which log_so3 uses its series (see there).
_LOG_SERIES_N2 = 1e-8


def _safe_theta2(theta2):
    """θ² with the small values replaced by 1 (the 'double where' for safe gradients)."""
    small = theta2 < _SMALL_THETA2
    return small, jnp.where(small, jnp.ones_like(theta2), theta2)


def _rodrigues_coefficients(theta2):
    """A = sin θ/θ, B = (1 − cos θ)/θ², C = (θ − sin θ)/θ³ as smooth functions of θ²."""
    small, t2 = _safe_theta2(theta2)
    t = jnp.sqrt(t2)
    half = jnp.sin(0.5 * t) / (0.5 * t)
    A = jnp.sin(t) / t
    B = 0.5 * half * half  # 2 sin²(θ/2)/θ², no cancellation
    C = (t - jnp.sin(t)) / (t2 * t)
    x = theta2
    A_s = 1 - x / 6 * (1 - x / 20 * (1 - x / 42 * (1 - x / 72)))
    B_s = 0.5 * (1 - x / 12 * (1 - x / 30 * (1 - x / 56 * (1 - x / 90))))
    C_s = (1 - x / 20 * (1 - x / 42 * (1 - x / 72 * (1 - x / 110)))) / 6
    return jnp.where(small, A_s, A), jnp.where(small, B_s, B), jnp.where(small, C_s, C)


def _mm(A, B):
    """A @ B for small matrices as broadcast multiply-adds (fuses across a vmapped batch)."""
    if B.ndim == 1:
        return jnp.sum(A * B[None, :], axis=1)
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def hat(x):
    """The matrix form of a vector: so(3) for shape ``(3,)``, se(3) for shape ``(6,)``.

        [ω] = [[0, −ω_z, ω_y], [ω_z, 0, −ω_x], [−ω_y, ω_x, 0]],
        [V] = [[[ω], v], [0, 0]]  for V = (ω, v).

    Args:
        x: ω, shape ``(3,)``, or a twist (ω, v), shape ``(6,)``.

    Returns:
        shape ``(3, 3)`` (skew-symmetric) or ``(4, 4)``.
    """
    x = jnp.asarray(x)
    if x.shape == (3,):
        z = jnp.zeros_like(x[0])
        return jnp.stack(
            [
                jnp.stack([z, -x[2], x[1]]),
                jnp.stack([x[2], z, -x[0]]),
                jnp.stack([-x[1], x[0], z]),
            ]
        )
    if x.shape == (6,):
        top = jnp.concatenate([hat(x[:3]), x[3:, None]], axis=1)
        return jnp.concatenate([top, jnp.zeros((1, 4), x.dtype)], axis=0)
    raise ValueError(f"hat expects shape (3,) or (6,), got {x.shape}")


def vee(X):
    """Inverse of :func:`hat`: ``(3, 3)`` → ω ``(3,)``, ``(4, 4)`` → (ω, v) ``(6,)``.

    The skew part is read as ω = (X₂₁, X₀₂, X₁₀) (no symmetrisation).
    """
    X = jnp.asarray(X)
    if X.shape == (3, 3):
        return jnp.stack([X[2, 1], X[0, 2], X[1, 0]])
    if X.shape == (4, 4):
        return jnp.concatenate([vee(X[:3, :3]), X[:3, 3]])
    raise ValueError(f"vee expects shape (3, 3) or (4, 4), got {X.shape}")


def exp_so3(omega):
    """Rotation matrix of a rotation vector ω = θ ω̂ (Rodrigues).

        R = I + (sin θ/θ) [ω] + ((1 − cos θ)/θ²) [ω]²

    Args:
        omega: rotation vector, shape ``(3,)`` [rad].

    Returns:
        R ∈ SO(3), shape ``(3, 3)``.
    """
    omega = jnp.asarray(omega)
    A, B, _ = _rodrigues_coefficients(jnp.dot(omega, omega))
    W = hat(omega)
    return jnp.eye(3, dtype=omega.dtype) + A * W + B * _mm(W, W)


def log_so3(R):
    """Rotation vector ω = θ ω̂ of R ∈ SO(3), with θ ∈ [0, π].

    Computed as ω = 2 atan2(‖q_v‖, q_w) q_v/‖q_v‖ from the unit quaternion
    q = (q_w, q_v) with q_w ≥ 0 (Shepperd's branch-wise extraction), which is
    smooth at θ = 0 and at θ = π. At θ = π the sign of ω is the one of the
    active branch (both ±ω are logarithms there).

    Args:
        R: rotation matrix, shape ``(3, 3)``.

    Returns:
        ω, shape ``(3,)`` [rad].
    """
    return quat_log(matrix_to_quat(R))


def quat_log(q):
    """Rotation vector ω = 2 atan2(‖q_v‖, q_w) q_v/‖q_v‖ of a unit quaternion q = (q_w, q_v)
    with q_w ≥ 0, shape ``(3,)`` [rad] (smooth at θ = 0 and θ = π; see :func:`log_so3`)."""
    w, v = q[0], q[1:]
    n2 = jnp.dot(v, v)
    # 2 atan2(n, w)/n is accurate to an ulp for every n > 0 (atan2 has no cancellation), so the
    # series of 2 atan(u)/u, u = n/w, is needed only where n is tiny (u² < 1e-8: its first
    # omitted term u⁶/7 is < 1e-24) and to keep the gradient finite at n = 0.
    small = n2 < _LOG_SERIES_N2
    n = jnp.sqrt(jnp.where(small, jnp.ones_like(n2), n2))
    scale = 2.0 * jnp.arctan2(n, w) / n
    w_safe = jnp.where(small, w, jnp.ones_like(w))
    u2 = n2 / (w_safe * w_safe)
    scale_s = 2.0 / w_safe * (1 - u2 / 3 + u2 * u2 / 5)
    return jnp.where(small, scale_s, scale) * v


def _g_inverse_coefficient(theta2):
    """D = (1 − (θ/2) cot(θ/2))/θ², the [ω]² coefficient of G(ω)⁻¹ (smooth for θ ∈ [0, π])."""
    small, t2 = _safe_theta2(theta2)
    h = 0.5 * jnp.sqrt(t2)
    D = (1 - h * jnp.cos(h) / jnp.sin(h)) / t2
    x = theta2
    D_s = 1 / 12 + x / 720 + x * x / 30240 + x**3 / 1209600
    return jnp.where(small, D_s, D)


def exp_se3(twist):
    """Homogeneous transform of an exponential coordinate (ω, v) θ (matrix exponential of se(3)).

        T = [[exp([ω]), G(ω) v], [0, 1]],  G(ω) = I + ((1 − cos θ)/θ²)[ω] + ((θ − sin θ)/θ³)[ω]²

    with θ = ‖ω‖ (for ω = 0 this is a pure translation by v).

    Args:
        twist: (ω, v), shape ``(6,)`` [rad, m].

    Returns:
        T ∈ SE(3), shape ``(4, 4)``.
    """
    twist = jnp.asarray(twist)
    omega, v = twist[:3], twist[3:]
    A, B, C = _rodrigues_coefficients(jnp.dot(omega, omega))
    W = hat(omega)
    W2 = _mm(W, W)
    eye = jnp.eye(3, dtype=twist.dtype)
    R = eye + A * W + B * W2
    p = _mm(eye + B * W + C * W2, v)
    return make_transform(R, p)


def log_se3(T):
    """Exponential coordinates (ω, v) θ of T ∈ SE(3) (matrix logarithm), θ = ‖ω‖ ∈ [0, π].

        ω = log(R),  v = G(ω)⁻¹ p,  G(ω)⁻¹ = I − ½[ω] + ((1 − (θ/2) cot(θ/2))/θ²)[ω]²

    Args:
        T: homogeneous transform, shape ``(4, 4)``.

    Returns:
        (ω, v), shape ``(6,)`` [rad, m].
    """
    T = jnp.asarray(T)
    omega = log_so3(T[:3, :3])
    W = hat(omega)
    D = _g_inverse_coefficient(jnp.dot(omega, omega))
    G_inv = jnp.eye(3, dtype=T.dtype) - 0.5 * W + D * _mm(W, W)
    return jnp.concatenate([omega, _mm(G_inv, T[:3, 3])])


def _q_coefficients(theta2):
    """(θ² + 2 cos θ − 2)/(2θ⁴) and (2θ − 3 sin θ + θ cos θ)/(2θ⁵), smooth in θ²."""
    small, t2 = _safe_theta2(theta2)
    t = jnp.sqrt(t2)
    c, s = jnp.cos(t), jnp.sin(t)
    b = (t2 + 2 * c - 2) / (2 * t2 * t2)
    e = (2 * t - 3 * s + t * c) / (2 * t2 * t2 * t)
    x = theta2
    b_s = 1 / 24 - x / 720 + x**2 / 40320 - x**3 / 3628800 + x**4 / 479001600
    e_s = 1 / 120 - x / 2520 + x**2 / 120960 - x**3 / 9979200 + x**4 / 1245404160
    return jnp.where(small, b_s, b), jnp.where(small, e_s, e)


def left_jacobian_inverse_se3(xi):
    """The inverse left Jacobian of SE(3) at ξ = (ω, v), shape ``(6, 6)``:

        log(exp([δ]) exp([ξ])) = ξ + J_l(ξ)⁻¹ δ + O(δ²),
        J_l⁻¹ = [[J⁻¹, 0], [−J⁻¹ Q J⁻¹, J⁻¹]],  J⁻¹ = 𝟙 − ½[ω] + D [ω]²  (G(ω)⁻¹ of log_se3),
        Q = ½[v] + C ([ω][v] + [v][ω] + [ω][v][ω])
            + b ([ω]²[v] + [v][ω]² − 3 [ω][v][ω]) + e ([ω][v][ω]² + [ω]²[v][ω])

    with C = (θ − sin θ)/θ³, b = (θ² + 2 cos θ − 2)/(2θ⁴), e = (2θ − 3 sin θ + θ cos θ)/(2θ⁵)
    and θ = ‖ω‖ < 2π (Barfoot, *State Estimation for Robotics*, the SE(3) left Jacobian, with
    the rotation first). Taylor series near θ = 0 keep values and derivatives finite.

    Args:
        xi: (ω, v), shape ``(6,)`` [rad, m].

    Returns:
        shape ``(6, 6)``.
    """
    xi = jnp.asarray(xi)
    x = jnp.dot(xi[:3], xi[:3])
    W, V = hat(xi[:3]), hat(xi[3:])
    _, _, C = _rodrigues_coefficients(x)
    b, e = _q_coefficients(x)
    WV, VW = _mm(W, V), _mm(V, W)
    WVW = _mm(WV, W)
    WW = _mm(W, W)
    Q = 0.5 * V + C * (WV + VW + WVW) + b * (_mm(W, WV) + _mm(VW, W) - 3 * WVW)
    Q = Q + e * (_mm(WVW, W) + _mm(WW, VW))
    Ji = jnp.eye(3, dtype=xi.dtype) - 0.5 * W + _g_inverse_coefficient(x) * WW
    Z = jnp.zeros_like(Ji)
    return jnp.concatenate(
        [jnp.concatenate([Ji, Z], axis=1), jnp.concatenate([-_mm(_mm(Ji, Q), Ji), Ji], axis=1)]
    )


def make_transform(R, p):
    """T = [[R, p], [0, 1]], shape ``(4, 4)`` from R ``(3, 3)`` and p ``(3,)``."""
    R = jnp.asarray(R)
    p = jnp.asarray(p, R.dtype)
    top = jnp.concatenate([R, p[:, None]], axis=1)
    bottom = jnp.concatenate([jnp.zeros(3, R.dtype), jnp.ones(1, R.dtype)])[None]
    return jnp.concatenate([top, bottom], axis=0)


def inverse_transform(T):
    """T⁻¹ = [[Rᵀ, −Rᵀ p], [0, 1]], shape ``(4, 4)``."""
    R, p = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -_mm(R.T, p))


def adjoint(T):
    """Adjoint representation Ad_T of T = (R, p), mapping twists (ω, v) between frames.

        Ad_T = [[R, 0], [[p] R, R]],  V_a = Ad_{T_ab} V_b

    Args:
        T: homogeneous transform, shape ``(4, 4)``.

    Returns:
        shape ``(6, 6)``.
    """
    R, p = T[:3, :3], T[:3, 3]
    Z = jnp.zeros_like(R)
    return jnp.concatenate(
        [jnp.concatenate([R, Z], axis=1), jnp.concatenate([_mm(hat(p), R), R], axis=1)], axis=0
    )


def ad(twist):
    """Lie bracket matrix ad_V = [[[ω], 0], [[v], [ω]]], shape ``(6, 6)``, for V = (ω, v)."""
    W, Vh = hat(twist[:3]), hat(twist[3:])
    Z = jnp.zeros_like(W)
    return jnp.concatenate(
        [jnp.concatenate([W, Z], axis=1), jnp.concatenate([Vh, W], axis=1)], axis=0
    )


def screw_axis(axis, point, pitch=0.0):
    """Screw axis S = (ŝ, −ŝ × q + h ŝ) of a line through ``point`` along ``axis`` with pitch h.

    (Same as ``modern_robotics.ScrewToAxis(q, s, h)``; −ŝ × q = q × ŝ.) The axis
    is normalised. h = 0 is a revolute joint, h ≠ 0 a helical one [m/rad].

    Args:
        axis: direction ŝ, shape ``(3,)`` (normalised here).
        point: any point q on the axis, shape ``(3,)`` [m].
        pitch: h [m/rad].

    Returns:
        S = (ω, v), shape ``(6,)``.
    """
    axis = jnp.asarray(axis)
    s = axis / jnp.linalg.norm(axis)
    q = jnp.asarray(point, s.dtype)
    return jnp.concatenate([s, jnp.cross(q, s) + pitch * s])


def revolute_screw(axis, point):
    """Screw axis of a revolute joint, (ŝ, q × ŝ), shape ``(6,)``; see :func:`screw_axis`."""
    return screw_axis(axis, point, 0.0)


def helical_screw(axis, point, pitch):
    """Screw axis of a helical joint, (ŝ, q × ŝ + h ŝ), shape ``(6,)``; h [m/rad]."""
    return screw_axis(axis, point, pitch)


def prismatic_screw(axis):
    """Screw axis of a prismatic joint, (0, ŝ), shape ``(6,)`` (ŝ normalised)."""
    axis = jnp.asarray(axis)
    s = axis / jnp.linalg.norm(axis)
    return jnp.concatenate([jnp.zeros_like(s), s])


def body_screws(screws, M_home):
    """Body-frame screw axes B_i = Ad_{M⁻¹} S_i of space-frame axes S_i, shape ``(n, 6)``."""
    Ad = adjoint(inverse_transform(jnp.asarray(M_home)))
    return jnp.asarray(screws) @ Ad.T


def _joint_exps(screws, q):
    screws = jnp.asarray(screws)
    q = jnp.asarray(q)
    return jax.vmap(exp_se3)(screws * q[:, None])


def fk_space(screws, M_home, q):
    """Forward kinematics, space form (product of exponentials).

        T(q) = exp([S_1] q_1) ⋯ exp([S_n] q_n) M

    Args:
        screws: space-frame screw axes S_i, shape ``(n, 6)`` ordered (ω, v).
        M_home: end-effector pose at q = 0, shape ``(4, 4)``.
        q: joint coordinates, shape ``(n,)`` [rad or m].

    Returns:
        T, shape ``(4, 4)``.
    """
    E = _joint_exps(screws, q)
    T = E[0]
    for i in range(1, E.shape[0]):
        T = _mm(T, E[i])
    return _mm(T, jnp.asarray(M_home, T.dtype))


def fk_body(body_screws, M_home, q):
    """Forward kinematics, body form: T(q) = M exp([B_1] q_1) ⋯ exp([B_n] q_n), shape ``(4, 4)``.

    Args:
        body_screws: end-effector-frame screw axes B_i, shape ``(n, 6)``.
        M_home: shape ``(4, 4)``; q: shape ``(n,)``.
    """
    E = _joint_exps(body_screws, q)
    T = jnp.asarray(M_home, E.dtype)
    for i in range(E.shape[0]):
        T = _mm(T, E[i])
    return T


def jacobian_space(screws, q):
    """Space Jacobian J_s(q), shape ``(6, n)``, with V_s = J_s q̇ (columns ordered (ω, v)).

    J_s,1 = S_1,  J_s,i = Ad_{exp([S_1] q_1) ⋯ exp([S_{i−1}] q_{i−1})} S_i
    """
    screws = jnp.asarray(screws)
    E = _joint_exps(screws, q)
    cols = [screws[0]]
    T = jnp.eye(4, dtype=E.dtype)
    for i in range(1, screws.shape[0]):
        T = _mm(T, E[i - 1])
        cols.append(_mm(adjoint(T), screws[i]))
    return jnp.stack(cols, axis=1)


def jacobian_body(body_screws, q):
    """Body Jacobian J_b(q), shape ``(6, n)``, with V_b = J_b q̇.

    J_b,n = B_n,  J_b,i = Ad_{exp(−[B_n] q_n) ⋯ exp(−[B_{i+1}] q_{i+1})} B_i
    """
    B = jnp.asarray(body_screws)
    n = B.shape[0]
    E = jax.vmap(exp_se3)(-B * jnp.asarray(q)[:, None])
    cols = [None] * n
    cols[n - 1] = B[n - 1]
    T = jnp.eye(4, dtype=E.dtype)
    for i in range(n - 2, -1, -1):
        T = _mm(T, E[i + 1])
        cols[i] = _mm(adjoint(T), B[i])
    return jnp.stack(cols, axis=1)


def point_position(screws, M_home, q, *, point=None):
    """World position p(q) = T(q) [r; 1] of a point r fixed in the end-effector frame [m], ``(3,)``.

    Args:
        point: r in end-effector coordinates, shape ``(3,)`` [m]; default the frame origin.
    """
    T = fk_space(screws, M_home, q)
    if point is None:
        return T[:3, 3]
    return _mm(T[:3, :3], jnp.asarray(point, T.dtype)) + T[:3, 3]


def geometric_jacobian(screws, M_home, q, *, point=None):
    """Geometric Jacobian of a point fixed on the end effector, world frame, shape ``(6, n)``.

    Rows are (ω, ṗ): the angular velocity of the end effector and the linear
    velocity of the point p, both in world coordinates,

        [ω; ṗ] = [[I, 0], [−[p], I]] J_s(q) q̇

    (from ṗ = v_s + ω_s × p).

    Args:
        screws: shape ``(n, 6)``; M_home: ``(4, 4)``; q: ``(n,)``.
        point: point in end-effector coordinates, ``(3,)`` [m]; default the frame origin.
    """
    Js = jacobian_space(screws, q)
    p = point_position(screws, M_home, q, point=point)
    return jnp.concatenate([Js[:3], Js[3:] - _mm(hat(p), Js[:3])], axis=0)


def analytic_jacobian(screws, M_home, q, *, point=None):
    """Analytic Jacobian of a point: ∂p/∂q of its world position p(q), shape ``(3, n)`` [m/(rad|m)].

    For a point (no orientation coordinates) this equals the linear rows of
    :func:`geometric_jacobian`; here it is obtained by forward-mode autodiff
    of :func:`point_position`.
    """
    return jax.jacfwd(lambda q_: point_position(screws, M_home, q_, point=point))(jnp.asarray(q))
