"""Measured trajectories (recordings): loading and validation.

A :class:`Recording` holds samples at (possibly nonuniform) times t_k:
positions q_k, optionally measured velocities q̇_k, and the applied torques
τ_k (held constant on [t_k, t_{k+1}) by the output-error simulator). Every
constructor validates its input and raises :class:`DataError`, naming the
problem, instead of letting a fit run on bad data.

CSV layout: a header line, then one row per sample. Columns ``time``,
``position``, ``velocity`` (optional), ``torque`` for one joint; for n joints
``position_1 … position_n`` (likewise ``velocity_i``, ``torque_i``). The file is
UTF-8 text; a leading byte-order mark (as spreadsheet programs write it) is
ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np


class DataError(ValueError):
    """A recording that cannot be used for identification (the message says why)."""


class Recording(NamedTuple):
    """A measured trajectory.

    Attributes:
        t: sample times [s], shape ``(T,)``, strictly increasing.
        q: positions [rad], shape ``(T, n)``.
        qd: measured velocities [rad/s], shape ``(T, n)``, or ``None``.
        tau: applied torques [N·m], shape ``(T, n)``.
        name: a label (the file stem for loaded files).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    tau: np.ndarray
    name: str = "recording"

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_q(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def median_dt(self) -> float:
        return float(np.median(np.diff(self.t)))


def _as_2d(x, name: str, T: int, label: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != T:
        raise DataError(f"{label}: {name} must have shape (T,) or (T, n) with T={T}, got {a.shape}")
    return a


def make_recording(t, q, tau, qd=None, *, name: str = "recording", min_samples: int = 2):
    """Build and validate a :class:`Recording`.

    Checks: time 1-D and strictly increasing, all values finite (the rows with
    NaN/inf are named), matching shapes, at least ``min_samples`` samples.

    Args:
        t: times [s], shape ``(T,)``.
        q: positions, shape ``(T,)`` or ``(T, n)``.
        tau: torques, same shape as ``q``.
        qd: optional measured velocities, same shape as ``q``.
        name: label used in error messages.
        min_samples: the fewest samples accepted.

    Raises:
        DataError: naming what is wrong (and where).
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise DataError(f"{name}: time must be 1-D, got shape {t.shape}")
    T = t.shape[0]
    q = _as_2d(q, "position", T, name)
    tau = _as_2d(tau, "torque", T, name)
    if tau.shape != q.shape:
        raise DataError(f"{name}: torque shape {tau.shape} differs from position shape {q.shape}")
    if qd is not None:
        qd = _as_2d(qd, "velocity", T, name)
        if qd.shape != q.shape:
            raise DataError(f"{name}: velocity shape {qd.shape} differs from position {q.shape}")
    cols = [("time", t[:, None]), ("position", q), ("torque", tau)]
    if qd is not None:
        cols.append(("velocity", qd))
    for col, a in cols:
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size:
            rows = ", ".join(str(int(i)) for i in bad[:5]) + (" …" if bad.size > 5 else "")
            raise DataError(
                f"{name}: {bad.size} row(s) with NaN or infinite {col} (sample indices {rows})"
            )
    if T < min_samples:
        raise DataError(f"{name}: only {T} samples, need at least {min_samples}")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        raise DataError(
            f"{name}: time is not strictly increasing at sample {i + 1} "
            f"(t[{i}] = {t[i]:.9g} s, t[{i + 1}] = {t[i + 1]:.9g} s; {bad.size} such place(s))"
        )
    return Recording(t=t, q=q, qd=qd, tau=tau, name=name)


def _pick(header: list[str], prefix: str, n_q: int | None, path: str, required: bool):
    if prefix in header and (n_q in (None, 1)):
        return [header.index(prefix)]
    idx = []
    i = 1
    while f"{prefix}_{i}" in header:
        idx.append(header.index(f"{prefix}_{i}"))
        i += 1
    if idx and (n_q is None or len(idx) == n_q):
        return idx
    if not required:
        return None
    want = prefix if n_q in (None, 1) else ", ".join(f"{prefix}_{j + 1}" for j in range(n_q))
    raise DataError(f"{path}: column(s) {want} missing; the header has {', '.join(header)}")


def load_recording(path, *, n_q: int | None = None, min_samples: int = 2) -> Recording:
    """Read a CSV recording (see the module docstring for the columns).

    Args:
        path: CSV file.
        n_q: expected number of joints (``None``: from the header).
        min_samples: the fewest samples accepted.

    Raises:
        DataError: the file is missing, unreadable or not UTF-8, a column is
            missing, or the data fail :func:`make_recording`'s checks.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"recording not found: {path}")
    try:  # utf-8-sig: a byte-order mark (as spreadsheet programs write it) is not a name
        with path.open(encoding="utf-8-sig") as f:
            header = [h.strip() for h in f.readline().strip().split(",")]
    except UnicodeDecodeError as e:
        raise DataError(f"{path}: not a UTF-8 text file ({e.reason} at byte {e.start})") from e
    if "time" not in header:
        raise DataError(f"{path}: column time missing; the header has {', '.join(header)}")
    try:
        data = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=float, ndmin=2)
    except ValueError as e:
        raise DataError(f"{path}: cannot parse as numeric CSV: {e}") from e
    if data.size == 0:
        raise DataError(f"{path}: no data rows")
    if data.shape[1] != len(header):
        raise DataError(f"{path}: {data.shape[1]} columns of data but {len(header)} in the header")
    iq = _pick(header, "position", n_q, str(path), True)
    n = len(iq)
    itau = _pick(header, "torque", n, str(path), True)
    iqd = _pick(header, "velocity", n, str(path), False)
    return make_recording(
        data[:, header.index("time")],
        data[:, iq],
        data[:, itau],
        None if iqd is None else data[:, iqd],
        name=path.stem,
        min_samples=min_samples,
    )
