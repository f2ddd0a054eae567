"""Differentiating filters for measured positions (numpy/JAX, no scipy).

Equation-error identification needs q̇ and q̈ from sampled positions. The
filter used here is **Savitzky–Golay on a uniform grid**:

1. :func:`resample_uniform` linearly interpolates the samples onto
   t_j = t_0 + j h (h = the median sample interval by default), because the
   recordings' sample times are not exactly uniform; torques, which are held
   between samples, are resampled with a zero-order hold.
2. :func:`savgol_filter` fits, in every window of W = 2r + 1 samples, the
   least-squares polynomial of degree p,  q(t_j + s h) ≈ Σ_k c_k s^k, and
   returns its d-th derivative at the window centre,
   d^d q / dt^d ≈ d! c_d / h^d (a fixed linear filter, zero phase). The first
   and last r samples use the polynomial of the first/last full window,
   evaluated off-centre (no padding artefacts).

The filter's half-power cut-off is roughly f_c ≈ (p + 1) / (3.2 W h) [Hz]
(Schafer 2011); a longer window suppresses more noise (and quantisation)
but flattens fast motion. Filter the torque with the same (d = 0) filter so
both sides of τ = τ̂(q, q̇, q̈) see the same delay and attenuation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ._data import DataError, Recording


def savgol_coefficients(window: int, order: int, deriv: int = 0, *, dt: float = 1.0) -> np.ndarray:
    """Savitzky–Golay weights, shape ``(W, W)``: row i evaluates at offset s = i − r.

        y^(d)(t_c + s h) ≈ Σ_j C[i, j] y_j,   C = E_d(s) (AᵀA)⁻¹Aᵀ / h^d,  A_jk = (j − r)^k

    Args:
        window: W, odd, > order.
        order: polynomial degree p.
        deriv: derivative d (0 smooths).
        dt: sample interval h [s].
    """
    if window % 2 != 1 or window <= order:
        raise ValueError(f"window must be odd and > order={order}, got {window}")
    if deriv > order:
        raise ValueError(f"deriv={deriv} exceeds the polynomial order {order}")
    r = window // 2
    s = np.arange(-r, r + 1, dtype=float)
    A = s[:, None] ** np.arange(order + 1)[None, :]
    pinv = np.linalg.pinv(A)  # (p+1, W)
    k = np.arange(order + 1)
    fact = np.array([math.perm(int(kk), deriv) if kk >= deriv else 0 for kk in k], dtype=float)
    powers = np.clip(k - deriv, 0, None)
    E = fact[None, :] * s[:, None] ** powers[None, :]  # (W, p+1), evaluation at each offset
    return E @ pinv / dt**deriv


def savgol_filter(y, window: int, order: int, deriv: int = 0, *, dt: float = 1.0):
    """Savitzky–Golay smoothing / differentiation along axis 0 (same length).

    Args:
        y: samples on a uniform grid, shape ``(T, ...)``.
        window, order, deriv, dt: see :func:`savgol_coefficients`.

    Returns:
        The filtered d-th derivative, shape ``(T, ...)``, dtype of ``y``.
    """
    y = jnp.asarray(y)
    T = y.shape[0]
    if T < window:
        raise DataError(f"savgol_filter: {T} samples is fewer than the window of {window}")
    C = jnp.asarray(savgol_coefficients(window, order, deriv, dt=dt), dtype=y.dtype)
    r = window // 2
    idx = np.arange(T - window + 1)[:, None] + np.arange(window)[None, :]
    mid = jnp.tensordot(y[idx], C[r], axes=([1], [0]))  # (T-W+1, ...)
    head = jnp.tensordot(C[:r], y[:window], axes=([1], [0]))
    tail = jnp.tensordot(C[r + 1 :], y[T - window :], axes=([1], [0]))
    return jnp.concatenate([head, mid, tail], axis=0)


def resample_uniform(rec: Recording, dt: float | None = None) -> Recording:
    """Resample a recording onto t_j = t_0 + j h (positions/velocities linear, torque ZOH).

    Args:
        rec: the recording.
        dt: grid step h [s]; ``None`` uses the median sample interval.
    """
    h = rec.median_dt if dt is None else float(dt)
    if not h > 0:
        raise DataError(f"{rec.name}: resampling step must be > 0, got {h}")
    n = int(np.floor(rec.duration / h + 1e-9)) + 1
    tu = rec.t[0] + h * np.arange(n)

    def lin(x):
        return np.stack([np.interp(tu, rec.t, x[:, i]) for i in range(x.shape[1])], axis=1)

    k = np.clip(np.searchsorted(rec.t, tu, side="right") - 1, 0, rec.n_samples - 1)
    return Recording(
        t=tu,
        q=lin(rec.q),
        qd=None if rec.qd is None else lin(rec.qd),
        tau=rec.tau[k],
        name=rec.name,
    )


class FilteredData(NamedTuple):
    """Uniformly resampled, filtered data for equation-error fits.

    Attributes:
        t: uniform times [s], shape ``(T,)``.
        q, qd, qdd: filtered q, q̇, q̈, shape ``(T, n)``.
        tau: torque (filtered with the same smoothing when asked), shape ``(T, n)``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


def differentiate(
    rec: Recording,
    *,
    window: int,
    order: int = 3,
    dt: float | None = None,
    smooth_torque: bool = True,
    trim: bool = True,
) -> FilteredData:
    """q, q̇, q̈ from measured positions by Savitzky–Golay on a uniform grid.

    Args:
        rec: recording (only its positions are differentiated).
        window: SG window W in samples of the uniform grid (odd).
        order: polynomial degree p (≥ 2 for q̈).
        dt: grid step [s] (``None``: median sample interval).
        smooth_torque: filter τ with the same d = 0 filter.
        trim: drop the first and last W//2 samples (off-centre edge fits).

    Raises:
        DataError: fewer samples than the window.
    """
    if order < 2:
        raise ValueError(f"order must be >= 2 to estimate accelerations, got {order}")
    u = resample_uniform(rec, dt)
    h = float(u.t[1] - u.t[0]) if u.t.shape[0] > 1 else 1.0
    if u.t.shape[0] < window + (2 * (window // 2) if trim else 0):
        raise DataError(
            f"{rec.name}: {u.t.shape[0]} resampled samples are too few for the "
            f"differentiating window of {window} samples"
        )
    q = np.asarray(savgol_filter(u.q, window, order, 0, dt=h))
    qd = np.asarray(savgol_filter(u.q, window, order, 1, dt=h))
    qdd = np.asarray(savgol_filter(u.q, window, order, 2, dt=h))
    tau = np.asarray(savgol_filter(u.tau, window, order, 0, dt=h)) if smooth_torque else u.tau
    sl = slice(window // 2, u.t.shape[0] - window // 2) if trim else slice(None)
    return FilteredData(t=u.t[sl], q=q[sl], qd=qd[sl], qdd=qdd[sl], tau=tau[sl])
