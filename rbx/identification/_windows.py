"""Multiple-shooting windows: cut from recordings of any sample rate and length, joined, padded.

A window is K + 1 consecutive samples of one recording (K sample intervals).
Windows of different recordings generally have different K (a 0.25 s window
is 50 intervals at 200 Hz and 83 at 333 Hz); :func:`concat_windows` joins
them by padding every window to the largest K with copies of its last sample
and a zero **sample mask**: a padded interval has zero length, so the
simulation does not move there, and masked samples add nothing to any
residual or error. So one fit — and one compiled solver — covers any number
of recordings of any rates and lengths.

Each window also carries the torque of the ``history`` seconds before its
start (for a model with a transport delay, which needs τ(t − d) at the
window's first instants) and the index of the recording it came from (for
per-recording nuisance parameters such as a torque offset).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array
from ._data import DataError, Recording
from ._filters import savgol_filter


class Windows(NamedTuple):
    """Multiple-shooting windows (a pytree of arrays).

    Attributes:
        t: sample times, shape ``(W, K + 1)`` [s].
        q: measured positions, shape ``(W, K + 1, n)``.
        qd: velocities (measured or filtered), shape ``(W, K + 1, n)``.
        tau: torques, shape ``(W, K + 1, n)``; τ[:, k] acts on [t_k, t_{k+1})
            (zero-order hold) or is the k-th knot of a linear interpolation.
        weight: per-window weight, shape ``(W,)``; 0 drops a window (padding,
            trimmed outliers) without changing shapes (no recompilation).
        mask: per-sample mask, shape ``(W, K + 1)``: 1 for a real sample, 0 for
            padding after the window's end (``None``: all ones).
        recording: index of each window's recording, shape ``(W,)`` int
            (``None``: all 0).
        history_t: times of the H torque samples before each window, ``(W, H)``
            (``None``: H = 0).
        history_tau: those torques, ``(W, H, n)``.
    """

    t: Array
    q: Array
    qd: Array
    tau: Array
    weight: Array
    mask: Array | None = None
    recording: Array | None = None
    history_t: Array | None = None
    history_tau: Array | None = None

    @property
    def n_windows(self) -> int:
        return int(self.q.shape[0])


def complete_windows(w: Windows, *, dtype=None) -> Windows:
    """Fill the optional fields (mask 1, recording 0, no history); a complete set is returned as is.

    Args:
        dtype: also convert the float fields (numpy or JAX, as given) to this dtype.
    """
    if dtype is None and all(x is not None for x in w):
        return w
    W, K1, n = np.shape(w.q)
    xp = jnp if any(isinstance(x, jax.Array) for x in w if x is not None) else np
    dtype = dtype or np.result_type(w.q.dtype, np.float32)
    f = lambda x: xp.asarray(x, dtype)
    return Windows(
        t=f(w.t),
        q=f(w.q),
        qd=f(w.qd),
        tau=f(w.tau),
        weight=f(w.weight),
        mask=f(np.ones((W, K1)) if w.mask is None else w.mask),
        recording=xp.asarray(np.zeros(W, int) if w.recording is None else w.recording, np.int32),
        history_t=f(np.zeros((W, 0)) if w.history_t is None else w.history_t),
        history_tau=f(np.zeros((W, 0, n)) if w.history_tau is None else w.history_tau),
    )


def make_windows(
    rec: Recording,
    *,
    window: float,
    stride: float | None = None,
    velocity: str = "measured",
    filter_window: int = 11,
    filter_order: int = 3,
    history: float = 0.0,
    weight: float = 1.0,
    recording: int = 0,
) -> Windows:
    """Cut a recording into shooting windows of K = round(window / median Δt) intervals.

    Args:
        rec: the recording.
        window: window length [s].
        stride: spacing of window starts [s] (default ``window``: contiguous).
        velocity: initial/compared velocities: "measured" (the recording's
            velocity column) or "filtered" (Savitzky–Golay derivative of q on
            the sample index; assumes near-uniform sampling).
        filter_window, filter_order: the SG filter for "filtered".
        history: torque kept from before each window's start [s] (for delays);
            before the recording's first sample the first torque is repeated.
        weight: every window's weight (e.g. a per-recording weight).
        recording: the recording index stored with each window.

    Raises:
        DataError: fewer samples than one window, or no velocity column for
            ``velocity="measured"``; a bad window, history or weight value.
    """
    if not window > 0 or not np.isfinite(window):
        raise DataError(f"window must be a finite length > 0 s, got {window}")
    if not history >= 0 or not np.isfinite(history):
        raise DataError(f"history must be a finite length >= 0 s, got {history}")
    if not weight >= 0 or not np.isfinite(weight):
        raise DataError(f"weight must be finite and >= 0, got {weight}")
    h = rec.median_dt
    K = max(1, int(round(window / h)))
    S = K if stride is None else max(1, int(round(stride / h)))
    H = int(np.ceil(history / h - 1e-9)) if history > 0 else 0
    T = rec.n_samples
    if T < K + 1:
        raise DataError(
            f"{rec.name}: {T} samples ({rec.duration:.3g} s) are too few for one shooting "
            f"window of {window} s ({K + 1} samples)"
        )
    if velocity == "measured":
        if rec.qd is None:
            raise DataError(f"{rec.name}: velocity='measured' but the recording has no velocity")
        qd = rec.qd
    elif velocity == "filtered":
        if T < filter_window:
            raise DataError(f"{rec.name}: {T} samples are too few for the filter window")
        qd = np.asarray(savgol_filter(rec.q, filter_window, filter_order, 1, dt=h))
    else:
        raise ValueError(f"velocity must be 'measured' or 'filtered', got {velocity!r}")
    starts = np.arange(0, T - K, S)
    idx = starts[:, None] + np.arange(K + 1)[None, :]
    hidx = np.clip(starts[:, None] + np.arange(-H, 0)[None, :], 0, None)
    W = len(starts)
    return Windows(
        t=rec.t[idx],
        q=rec.q[idx],
        qd=qd[idx],
        tau=rec.tau[idx],
        weight=np.full(W, float(weight)),
        mask=np.ones((W, K + 1)),
        recording=np.full(W, int(recording)),
        history_t=rec.t[hidx],
        history_tau=rec.tau[hidx],
    )


def _pad_samples(w: Windows, K1: int, H: int) -> Windows:
    """Pad to K1 samples (repeat the last, mask 0) and H history samples (repeat the first)."""
    w = complete_windows(w)
    _, k1, _ = w.q.shape
    h = w.history_t.shape[1]
    if k1 > K1 or h > H:
        raise ValueError(f"cannot pad windows of {k1} samples / {h} history down to {K1} / {H}")
    end = np.concatenate([np.arange(k1), np.full(K1 - k1, k1 - 1)]).astype(int)
    take = lambda x: np.asarray(x)[:, end]
    mask = np.concatenate([np.asarray(w.mask), np.zeros((w.q.shape[0], K1 - k1))], 1)
    if h:
        ht, hu = np.asarray(w.history_t), np.asarray(w.history_tau)
        front = np.concatenate([np.zeros(H - h, int), np.arange(h)]).astype(int)
        ht, hu = ht[:, front], hu[:, front]
    else:  # no history: repeat the window's first torque just before its start
        ht = np.repeat(np.asarray(w.t)[:, :1], H, 1)
        hu = np.repeat(np.asarray(w.tau)[:, :1], H, 1)
    return w._replace(
        t=take(w.t),
        q=take(w.q),
        qd=take(w.qd),
        tau=take(w.tau),
        mask=mask,
        history_t=ht,
        history_tau=hu,
    )


def concat_windows(*ws: Windows) -> Windows:
    """Join window sets of any K (padded to the largest, masked) along the window axis.

    Recording indices are renumbered so that the sets stay distinct: set i's
    indices are shifted by the number of recordings in the sets before it
    (1 + its largest index each).

    Raises:
        DataError: no window sets, or sets of different joint counts.
    """
    if not ws:
        raise DataError("concat_windows needs at least one window set")
    ns = {np.shape(w.q)[2] for w in ws}
    if len(ns) != 1:
        raise DataError(f"cannot join windows of different joint counts {sorted(ns)}")
    ws = [complete_windows(w) for w in ws]
    K1 = max(w.q.shape[1] for w in ws)
    H = max(w.history_t.shape[1] for w in ws)
    padded, shift = [], 0
    for w in ws:
        p = _pad_samples(w, K1, H)
        rec = np.asarray(p.recording) + shift
        shift = int(rec.max(initial=shift - 1)) + 1
        padded.append(p._replace(recording=rec))
    return Windows(
        *(np.concatenate([np.asarray(x) for x in parts], 0) for parts in zip(*padded, strict=True))
    )


def pad_windows(
    windows: Windows, n_windows: int, *, n_samples: int | None = None, n_history: int | None = None
) -> Windows:
    """Pad to a common shape, so one compiled fit serves every fold and recording set.

    Args:
        n_windows: W' ≥ W; the extra windows are zero-weight copies of the first.
        n_samples: K' + 1 ≥ K + 1 samples per window (masked copies of the last).
        n_history: H' ≥ H history torque samples (copies of the earliest).
    """
    windows = complete_windows(windows)
    W, K1, _ = np.shape(windows.q)
    H = np.shape(windows.history_t)[1]
    if n_windows < W:
        raise ValueError(f"cannot pad {W} windows down to {n_windows}")
    windows = _pad_samples(windows, n_samples or K1, H if n_history is None else n_history)
    idx = np.concatenate([np.arange(W), np.zeros(n_windows - W, int)])
    padded = Windows(*(np.asarray(x)[idx] for x in windows))
    weight = np.concatenate([np.asarray(windows.weight), np.zeros(n_windows - W)])
    return padded._replace(weight=weight.astype(padded.q.dtype))
