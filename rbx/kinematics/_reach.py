"""What a chain can reach and what a pose target must be: a ball containing every
position within the joint limits (:func:`reach_ball`), and the checks that a target is
a rigid transform."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _safe_norm(x):
    """‖x‖ with a zero (not NaN) derivative at x = 0."""
    xp = _array_module(x)
    n2 = xp.sum(x * x)
    zero = n2 == 0
    return xp.where(zero, 0.0, xp.sqrt(xp.where(zero, 1.0, n2)))


def _array_module(*xs):
    """NumPy when every array given is a NumPy one (host computations: no compile), else
    ``jax.numpy``."""
    host = all(isinstance(x, np.ndarray | np.generic) for x in xs if x is not None)
    return np if host else jnp


def reach_ball(screws, M_home, *, lower=None, upper=None, point=None):
    """A ball that contains the point's position p(q) for every q within the limits.

    Backward over the joints, keeping a centre a and a radius ρ with
    ‖x_k − a‖ ≤ ρ for x_k = exp([S_k]q_k) ⋯ exp([S_n]q_n) p_home:

    - revolute/helical joint (ω ≠ 0): a ← the point of its axis nearest a,
      ρ ← ρ + ‖a_old − a‖ + |ω·v|/‖ω‖ · max|q_k| (the helical translation);
      a rotation about an axis keeps the distance to every point on it;
    - prismatic joint (ω = 0): ρ ← ρ + ‖v‖ · max|q_k|.

    max|q_k| = max(|lower_k|, |upper_k|) (inf without limits, so an unlimited
    prismatic or helical joint gives ρ = inf). A target farther than ρ from a
    is out of reach. Given NumPy arrays only, it computes in NumPy (no compile).

    Args:
        screws: ``(n, 6)``; M_home: ``(4, 4)``; lower, upper: ``(n,)`` or None.
        point: point in end-effector coordinates ``(3,)`` [m]; default the frame origin.

    Returns:
        (centre ``(3,)`` [m], radius [m]).
    """
    xp = _array_module(screws, M_home, lower, upper, point)
    screws = xp.asarray(screws)
    dtype = screws.dtype
    M_home = xp.asarray(M_home, dtype)
    n = screws.shape[0]
    lo = xp.full(n, -xp.inf, dtype) if lower is None else xp.asarray(lower, dtype)
    hi = xp.full(n, xp.inf, dtype) if upper is None else xp.asarray(upper, dtype)
    qmax = xp.maximum(xp.abs(lo), xp.abs(hi))
    a = M_home[:3, 3] if point is None else M_home[:3, :3] @ xp.asarray(point, dtype)
    a = a + (0 if point is None else M_home[:3, 3])
    rho = xp.zeros((), dtype)
    for k in range(n - 1, -1, -1):
        w, v = screws[k, :3], screws[k, 3:]
        w2 = xp.dot(w, w)
        revolute = w2 > 0
        w2s = xp.where(revolute, w2, 1.0)
        w_hat = w / xp.sqrt(w2s)
        c0 = xp.cross(w, v) / w2s
        a_axis = c0 + w_hat * xp.dot(a - c0, w_hat)
        along = xp.abs(xp.dot(w, v)) / xp.sqrt(w2s)  # translation per unit q (helical)
        slide = xp.where(revolute, along, _safe_norm(v))
        with np.errstate(invalid="ignore"):  # 0 · inf of a joint that does not slide
            grow = xp.where(slide > 0, slide * qmax[k], 0.0)
        rho = rho + xp.where(revolute, _safe_norm(a - a_axis), 0.0) + grow
        a = xp.where(revolute, a_axis, a)
    return a, rho


def rigid_tolerance(dtype) -> float:
    """Tolerance of :func:`rigid_transform_errors`: max(1e-6, 1000 ε) (1e-6 in float64,
    1.2e-4 in float32), above the rounding of a pose computed by forward kinematics."""
    return max(1e-6, 1e3 * float(jnp.finfo(dtype).eps))


def rigid_transform_errors(T):
    """How far ``T`` ``(…, 4, 4)`` is from SE(3): (max |RᵀR − I|, det R, max |T₃ − [0,0,0,1]|).

    R is the upper-left 3×3 block and T₃ the bottom row; T ∈ SE(3) has the
    first = 0, the second = 1 and the third = 0. Elementwise (no matrix
    products, whose precision some backends lower for float32); traceable, and
    in NumPy for a NumPy ``T``. Shapes ``(…,)`` each.
    """
    xp = _array_module(T)
    T = xp.asarray(T)
    R = T[..., :3, :3]
    gram = xp.sum(R[..., :, :, None] * R[..., :, None, :], axis=-3)  # RᵀR
    orth = xp.max(xp.abs(gram - xp.eye(3, dtype=T.dtype)), axis=(-2, -1))
    c0, c1, c2 = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    det = xp.sum(c0 * xp.cross(c1, c2), axis=-1)
    bottom = xp.max(xp.abs(T[..., 3, :] - xp.eye(4, dtype=T.dtype)[3]), axis=-1)
    return orth, det, bottom


def is_rigid_transform(T, tol=None):
    """Whether ``T`` ``(…, 4, 4)`` is a rigid transform within ``tol`` (default
    :func:`rigid_tolerance`): RᵀR = I and T₃ = [0, 0, 0, 1] to ``tol``, det R > 0.
    False for non-finite entries. Traceable; shape ``(…,)``."""
    T = jnp.asarray(T)
    tol = rigid_tolerance(T.dtype) if tol is None else tol
    orth, det, bottom = rigid_transform_errors(T)
    return (orth <= tol) & (det > 0) & (bottom <= tol)


def check_rigid_targets(caller: str, name: str, T):
    """ValueError naming ``caller``, ``name``, the (first) batch index and what is wrong
    when a concrete ``T`` ``(4, 4)`` or ``(B, 4, 4)`` holds a finite matrix that is not a
    rigid transform (a scaled, sheared or reflected rotation block, a bottom row other
    than [0, 0, 0, 1]). Does nothing for traced values (the solvers then return
    INVALID_INPUT) and ignores non-finite matrices (the solvers' own checks)."""
    if isinstance(T, jax.core.Tracer):
        return
    a = np.asarray(T)
    if a.ndim < 2 or a.shape[-2:] != (4, 4) or not np.issubdtype(a.dtype, np.number):
        return
    flat = a.reshape(-1, 4, 4)
    if not np.issubdtype(flat.dtype, np.floating):
        flat = flat.astype(np.float64)
    orth, det, bottom = rigid_transform_errors(flat)
    tol = rigid_tolerance(flat.dtype)
    finite = np.all(np.isfinite(flat), axis=(1, 2))
    bad = finite & ~((orth <= tol) & (det > 0) & (bottom <= tol))
    if not bad.any():
        return
    i = int(np.argmax(bad))
    what = []
    if not orth[i] <= tol:
        what.append(
            f"its rotation block is not orthonormal (max |RᵀR − I| = {orth[i]:.3g} > {tol:.3g}: "
            "scaled or sheared)"
        )
    elif not det[i] > 0:
        what.append(f"its rotation block is a reflection (det R = {det[i]:.3g}, must be +1)")
    if not bottom[i] <= tol:
        what.append(f"its bottom row is {flat[i, 3].tolist()}, not [0, 0, 0, 1]")
    where = f"{name}[{i}]" if a.ndim == 3 else name
    more = f" ({int(bad.sum())} of {len(bad)} targets are not)" if a.ndim == 3 else ""
    raise ValueError(
        f"{caller}: {where} is not a rigid transform: {'; '.join(what)}{more}. A pose target "
        "must be [[R, p], [0, 0, 0, 1]] with RᵀR = I, det R = +1 (under jit such a target "
        "gives status INVALID_INPUT)"
    )
