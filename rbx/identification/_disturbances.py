"""Unmeasured forces in recordings: the torque a motion needs against the torque measured.

For a recording and a model, the generalized force the motion needs is the
model's inverse dynamics on the Savitzky–Golay q, q̇, q̈ (the same filter as an
equation-error fit), and the **imbalance** is what the measured torque leaves
unexplained:

    e(t) = ID(q, q̇, q̈; θ) − τ_m(t)                       [N·m], shape (T, n)

Model error, derivative noise and quantisation make e scatter around zero
everywhere; an external push, a collision, a cable snag or a torque the sensor
did not report makes it large *and sustained*. The rule (declared, the same
for every recording and model):

    z_j(t) = |e_j(t) − c_j| / s_j,   c = median e,  s = 1.4826 · median |e − c|

(a robust centre and standard deviation, per joint, taken over the reference
recordings — the training data of a fit), and a sample is **disturbed** when
max_j z_j(t) > z* for at least ``min_duration`` seconds without a break. A
quantisation step through the differentiating filter, a chattering controller
or a vibration (its imbalance changes sign every half period) is not a force
that moves the state; a push, a collision through a compliant contact or a
snag is, and so is a sensor glitch large enough to stand out after the filter
has spread it over its window. Defaults z* = 4 and 50 ms; their detection
rate and false alarms on simulated recordings with injected pushes are
measured in the docs (identification, "Disturbances").
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import numpy as np

from ..core import MAD_TO_SIGMA
from ..core.internal import System, inverse_dynamics
from ._data import Recording
from ._effects import friction_torque, input_torque, split_params
from ._filters import differentiate
from ._windows import Windows, complete_windows


class Disturbances(NamedTuple):
    """The imbalance of one recording and the spans where an unmeasured force acts.

    Attributes:
        t: uniform sample times [s], shape ``(T,)``.
        needed: ID(q, q̇, q̈; θ), the torque the motion needs, ``(T, n)`` [N·m].
        measured: the measured (smoothed) torque, ``(T, n)`` [N·m].
        centre, scale: c and s of the rule, ``(n,)`` [N·m].
        threshold: z*; min_duration: the shortest disturbance [s].
        disturbed: samples inside a disturbance, ``(T,)`` bool.
        spans: ``(start, end, peak)`` of each disturbance: its first and last
            disturbed sample [s] and the largest |e| inside it [N·m].
    """

    t: np.ndarray
    needed: np.ndarray
    measured: np.ndarray
    centre: np.ndarray
    scale: np.ndarray
    threshold: float
    min_duration: float
    disturbed: np.ndarray
    spans: tuple

    @property
    def imbalance(self) -> np.ndarray:
        """e = needed − measured, ``(T, n)`` [N·m]."""
        return self.needed - self.measured


def torque_imbalance(
    system: System,
    params,
    rec: Recording,
    *,
    filter_window: int = 15,
    filter_order: int = 3,
    recording: int = 0,
):
    """``(t, needed, measured)`` of a recording: ID(q, q̇, q̈; θ) on the Savitzky–Golay
    derivatives (window ``filter_window`` samples, degree ``filter_order``) and the torque
    smoothed by the same filter; shapes ``(T,)``, ``(T, n)``, ``(T, n)``.

    With actuator and sensor effects (:class:`rbx.identification.ModelParams`) the needed
    torque adds their friction (Stribeck, asymmetry) and the measured one is
    g ⊙ τ_m + τ_off (+ the offset of recording index ``recording``); a delay and a lag
    are left out (the imbalance compares the two at the same instant)."""
    d = differentiate(rec, window=filter_window, order=filter_order)
    q, qd, qdd, tau = (np.asarray(x) for x in (d.q, d.qd, d.qdd, d.tau))
    needed, measured = _torques(system, params, q, qd, qdd, tau, recording)
    return np.asarray(d.t), np.asarray(needed, float), np.asarray(measured, float)


@functools.partial(jax.jit, static_argnames=("system",))
def _torques(system, params, q, qd, qdd, tau, recording):
    """(needed, measured) of :func:`torque_imbalance`, compiled once per system and shape."""
    sys_params, effects = split_params(params)
    needed = jax.vmap(lambda a, b, c: inverse_dynamics(system, sys_params, a, b, c))(q, qd, qdd)
    return needed + friction_torque(effects, qd), input_torque(effects, tau, recording)


def imbalance_scale(imbalances) -> tuple[np.ndarray, np.ndarray]:
    """Robust centre c = median and scale s = 1.4826 · MAD of stacked imbalances, per joint.

    Args:
        imbalances: a sequence of ``(T_i, n)`` arrays (one per recording) [N·m].

    Returns:
        ``(c, s)``, each ``(n,)`` [N·m]; s is at least 1e-12.
    """
    e = np.concatenate([np.asarray(x, float) for x in imbalances])
    c = np.median(e, axis=0)
    s = MAD_TO_SIGMA * np.median(np.abs(e - c), axis=0)
    return c, np.maximum(s, 1e-12)


def detect_disturbances(
    system: System,
    params,
    rec: Recording,
    *,
    centre=None,
    scale=None,
    threshold: float = 4.0,
    min_duration: float = 0.05,
    filter_window: int = 15,
    filter_order: int = 3,
    recording: int = 0,
) -> Disturbances:
    """Spans of ``rec`` where the torque its motion needs departs from the measured torque
    by more than ``threshold`` robust standard deviations for ``min_duration`` seconds.

    Args:
        system, params: the model (e.g. a fit on training data).
        rec: the recording examined.
        centre, scale: c and s of the rule, ``(n,)`` [N·m], e.g. from
            :func:`imbalance_scale` on the training recordings (``None``: from
            ``rec`` itself).
        threshold: z* > 0.
        min_duration: the shortest disturbance [s] (≥ 0; 0: any single sample).
        filter_window, filter_order: the Savitzky–Golay filter.
        recording: index of ``rec`` for a per-recording offset (see
            :func:`torque_imbalance`).

    Raises:
        ValueError: ``threshold`` ≤ 0, ``min_duration`` < 0, or a scale ≤ 0.
    """
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0 (robust standard deviations), got {threshold}")
    if not min_duration >= 0:
        raise ValueError(f"min_duration must be >= 0 [s], got {min_duration}")
    t, needed, measured = torque_imbalance(
        system,
        params,
        rec,
        filter_window=filter_window,
        filter_order=filter_order,
        recording=recording,
    )
    e = needed - measured
    if centre is None or scale is None:
        c, s = imbalance_scale([e])
        centre = c if centre is None else centre
        scale = s if scale is None else scale
    centre = np.broadcast_to(np.asarray(centre, float), e.shape[1:])
    scale = np.broadcast_to(np.asarray(scale, float), e.shape[1:])
    if np.any(scale <= 0):
        raise ValueError(f"scale must be > 0 [N·m], got {scale}")
    z = np.max(np.abs(e - centre) / scale, axis=1)
    over = z > threshold
    edges = np.flatnonzero(np.diff(np.r_[0, over.astype(np.int8), 0]))
    disturbed = np.zeros_like(over)
    spans = []
    h = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if (b - a) * h >= min_duration:  # b − a samples cover (b − a) sample intervals
            disturbed[a:b] = True
            spans.append((float(t[a]), float(t[b - 1]), float(np.max(np.abs(e[a:b])))))
    return Disturbances(
        t,
        needed,
        measured,
        centre,
        scale,
        float(threshold),
        float(min_duration),
        disturbed,
        tuple(spans),
    )


def disturbed_windows(windows: Windows, disturbances) -> np.ndarray:
    """Windows that overlap a disturbance of their recording, shape ``(W,)`` bool.

    Args:
        windows: shooting windows; ``windows.recording[w]`` indexes ``disturbances``.
        disturbances: one :class:`Disturbances` per recording, in recording order.

    Raises:
        ValueError: a window's recording has no entry in ``disturbances``.
    """
    w = complete_windows(windows)
    t = np.asarray(w.t)  # padding repeats a window's last sample: t[:, -1] is its last time
    rec = np.asarray(w.recording)
    if rec.size and int(rec.max()) >= len(disturbances):
        raise ValueError(
            f"windows of recording index {int(rec.max())}, but {len(disturbances)} "
            "Disturbances given (one per recording, in recording order)"
        )
    out = np.zeros(t.shape[0], bool)
    for i, d in enumerate(disturbances):
        mine = rec == i
        for a, b, _ in d.spans:
            out |= mine & (t[:, 0] <= b) & (t[:, -1] >= a)
    return out
