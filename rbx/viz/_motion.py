"""Motion for playback: stick drawings (points joined by segments) over time, batched.

A :class:`Motion` is what the run report and the viewer draw: for each of B
trajectories and T instants, the world positions of P named points (link
frame origins, a pendulum's pivot and bob), the segments between them, and
optional arrows (contact forces). It is built from a robot's link kinematics
(:func:`robot_motion`) or from any function of q that returns points
(:func:`points_motion`, used for the shipped systems), and stored in a run as
``motion.npz`` (:func:`save_motion`, :func:`load_motion`).

Stored motion is bounded (:func:`bounded`): at most :data:`MAX_TRAJECTORIES`
trajectories, evenly spaced over the batch (first and last kept), and at most
:data:`MAX_FRAMES` instants each, every k-th with k = ⌈T / MAX_FRAMES⌉ (the last
instant kept), so a sweep of 10⁴ trajectories stores 16 of them.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

MAX_TRAJECTORIES = 16
"""Trajectories kept in a stored motion (evenly spaced over the batch)."""
MAX_FRAMES = 600
"""Instants kept per stored trajectory (every k-th, the last one kept)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """Points joined by segments, moving: what a report or viewer plays back.

    Attributes:
        t: instants, shape ``(T,)`` [s], non-decreasing.
        points: positions, shape ``(B, T, P, 3)`` [m] (non-finite entries are not drawn).
        segments: index pairs into the P points, shape ``(S, 2)``; each is drawn as a rod.
        names: the P point names.
        labels: the B trajectory labels.
        up: the world's vertical axis, ``"z"`` (robots) or ``"y"`` (the planar systems,
            gravity along −y).
        marked: index of the point drawn highlighted (an end effector), or −1 for none.
        arrows: optional ``(B, T, A, 2, 3)`` start and end points [m] (forces, scaled).
        source_shape: (trajectories, instants) before :func:`bounded` kept a sample.
        trajectory_index: for each kept trajectory, its index in the source batch.
    """

    t: np.ndarray
    points: np.ndarray
    segments: np.ndarray
    names: tuple[str, ...]
    labels: tuple[str, ...]
    up: str = "z"
    marked: int = -1
    arrows: np.ndarray | None = None
    source_shape: tuple[int, int] | None = None
    trajectory_index: np.ndarray | None = None

    def __post_init__(self):
        t = np.asarray(self.t, float).reshape(-1)
        pts = np.asarray(self.points, float)
        if pts.ndim == 3:
            pts = pts[None]
        if pts.ndim != 4 or pts.shape[-1] != 3 or pts.shape[1] != t.shape[0]:
            raise ValueError(
                f"points has shape {pts.shape}: expected (B, T, P, 3) with T = len(t) = "
                f"{t.shape[0]}"
            )
        B, T, P, _ = pts.shape
        if T == 0 or P == 0:
            raise ValueError(f"points has shape {pts.shape}: no instants or no points")
        if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
            raise ValueError("t must be finite and non-decreasing")
        seg = np.asarray(self.segments, int).reshape(-1, 2)
        if seg.size and (seg.min() < 0 or seg.max() >= P):
            raise ValueError(f"segments index points 0…{P - 1}, got {seg.min()}…{seg.max()}")
        names = tuple(str(n) for n in self.names)
        if len(names) != P:
            raise ValueError(f"names has {len(names)} entries for {P} points")
        labels = tuple(str(x) for x in self.labels) or tuple(f"#{i}" for i in range(B))
        if len(labels) != B:
            raise ValueError(f"labels has {len(labels)} entries for {B} trajectories")
        if self.up not in ("y", "z"):
            raise ValueError(f"up = {self.up!r}: must be 'y' or 'z'")
        if not -1 <= int(self.marked) < P:
            raise ValueError(f"marked = {self.marked}: must be −1 or a point index 0…{P - 1}")
        arrows = self.arrows
        if arrows is not None:
            arrows = np.asarray(arrows, float)
            if arrows.ndim != 5 or arrows.shape[:2] != (B, T) or arrows.shape[3:] != (2, 3):
                raise ValueError(f"arrows has shape {arrows.shape}: expected ({B}, {T}, A, 2, 3)")
        index = np.arange(B) if self.trajectory_index is None else self.trajectory_index
        set_ = object.__setattr__
        set_(self, "t", t)
        set_(self, "points", pts)
        set_(self, "segments", seg)
        set_(self, "names", names)
        set_(self, "labels", labels)
        set_(self, "marked", int(self.marked))
        set_(self, "arrows", arrows)
        set_(self, "source_shape", tuple(self.source_shape or (B, T)))
        set_(self, "trajectory_index", np.asarray(index, int))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(trajectories B, instants T, points P)."""
        return self.points.shape[:3]


def bounded(
    motion: Motion, *, max_trajectories: int = MAX_TRAJECTORIES, max_frames: int = MAX_FRAMES
) -> Motion:
    """The sample of ``motion`` that is stored (module docstring): at most
    ``max_trajectories`` evenly spaced trajectories and ``max_frames`` instants each."""
    B, T, _ = motion.shape
    keep_b = np.unique(np.round(np.linspace(0, B - 1, min(B, max_trajectories))).astype(int))
    step = max(1, math.ceil(T / max_frames))
    keep_t = np.arange(0, T, step)
    if keep_t[-1] != T - 1:
        keep_t = np.append(keep_t[: max_frames - 1], T - 1)
    arrows = None if motion.arrows is None else motion.arrows[keep_b][:, keep_t]
    return Motion(
        t=motion.t[keep_t],
        points=motion.points[keep_b][:, keep_t],
        segments=motion.segments,
        names=motion.names,
        labels=[motion.labels[i] for i in keep_b],
        up=motion.up,
        marked=motion.marked,
        arrows=arrows,
        source_shape=motion.source_shape,
        trajectory_index=motion.trajectory_index[keep_b],
    )


def _batched(t, q):
    t = np.asarray(t, float).reshape(-1)
    q = np.asarray(q)
    if q.ndim == 2:
        q = q[None]
    if q.ndim != 3 or q.shape[1] != t.shape[0]:
        raise ValueError(
            f"q has shape {q.shape}: expected (T, n) or (B, T, n) with T = len(t) = {t.shape[0]}"
        )
    return t, q


def points_motion(
    points: Callable,
    t,
    q,
    *,
    names: Sequence[str],
    segments: Sequence[tuple[int, int]],
    labels: Sequence[str] = (),
    up: str = "y",
    marked: int = -1,
) -> Motion:
    """The motion of ``points(q)`` — shape ``(P, 2)`` (a plane, z = 0) or ``(P, 3)`` [m] —
    along q of shape ``(T, n)`` or ``(B, T, n)`` sampled at ``t`` ``(T,)`` [s]."""
    t, q = _batched(t, q)
    flat = np.asarray(jax.jit(jax.vmap(points))(q.reshape(-1, q.shape[-1])))
    if flat.shape[-1] == 2:
        flat = np.concatenate([flat, np.zeros((*flat.shape[:-1], 1))], axis=-1)
    pts = flat.reshape(*q.shape[:2], *flat.shape[1:])
    return Motion(t, pts, segments, names, labels, up=up, marked=marked)


def end_link(robot) -> int:
    """The link with the most ancestors (the last such in ``robot.link_names``): the end of
    the longest chain, which the report marks."""
    depth: list[int] = []
    for p in robot.link_parent:
        depth.append(0 if p < 0 else depth[p] + 1)
    best = max(depth)
    return max(i for i, d in enumerate(depth) if d == best)


@functools.partial(jax.jit, static_argnums=0)
def _link_origins(robot, q):
    """Link frame origins ``(N, L, 3)`` [m] of configurations q ``(N, n_q)`` (compiled once
    per robot and batch size)."""
    from ..robots import link_poses

    return jax.vmap(lambda qi: link_poses(robot, robot.params, qi)[:, :3, 3])(q)


def robot_motion(robot, t, q, *, labels: Sequence[str] = (), marked: str | int | None = None):
    """The motion of a robot's link frame origins along q ``(T, n_q)`` or ``(B, T, n_q)``
    at ``t`` ``(T,)`` [s]: one point per link (:func:`rbx.robots.link_poses`), one segment
    from each link to its parent; ``marked`` (a link name or index) defaults to
    :func:`end_link`."""
    t, q = _batched(t, q)
    if q.shape[-1] != robot.n_q:
        raise ValueError(
            f"q has {q.shape[-1]} coordinates per instant, {robot.name} has {robot.n_q}"
        )
    pts = np.asarray(_link_origins(robot, q.reshape(-1, q.shape[-1])))
    pts = pts.reshape(*q.shape[:2], -1, 3)
    segments = [(p, i) for i, p in enumerate(robot.link_parent) if p >= 0]
    mark = end_link(robot) if marked is None else robot.link_index(marked)
    return Motion(t, pts, segments, robot.link_names, labels, up="z", marked=mark)


def save_motion(motion: Motion) -> bytes:
    """``motion`` as the bytes of a ``motion.npz`` (float32 positions; see :func:`load_motion`)."""
    arrays = dict(
        t=motion.t,
        points=motion.points.astype(np.float32),
        segments=motion.segments,
        names=np.array(motion.names, dtype=str),
        labels=np.array(motion.labels, dtype=str),
        up=np.array(motion.up),
        marked=np.array(motion.marked),
        source_shape=np.array(motion.source_shape),
        trajectory_index=motion.trajectory_index,
    )
    if motion.arrows is not None:
        arrays["arrows"] = motion.arrows.astype(np.float32)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


class MotionFileError(ValueError):
    """A ``motion.npz`` that cannot be read: the message names the file and what is wrong."""


def load_motion(path: str | Path) -> Motion:
    """Read a ``motion.npz`` written by :func:`save_motion`.

    Raises:
        MotionFileError: the file is missing, not an ``.npz``, lacks an entry, or its
            arrays do not fit together (the message names the file and the entry).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise MotionFileError(f"{path}: not a readable motion file ({e})") from None
    missing = [k for k in ("t", "points", "segments", "names") if k not in data]
    if missing:
        raise MotionFileError(f"{path}: no {', '.join(missing)} entry")
    try:
        return Motion(
            t=data["t"],
            points=data["points"],
            segments=data["segments"],
            names=tuple(data["names"].tolist()),
            labels=tuple(data["labels"].tolist()) if "labels" in data else (),
            up=str(data["up"]) if "up" in data else "z",
            marked=int(data["marked"]) if "marked" in data else -1,
            arrows=data.get("arrows"),
            source_shape=tuple(data["source_shape"].tolist()) if "source_shape" in data else None,
            trajectory_index=data.get("trajectory_index"),
        )
    except ValueError as e:
        raise MotionFileError(f"{path}: {e}") from None
