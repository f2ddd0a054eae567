"""The static topology of a robot's body tree, computed once in NumPy.

Bodies are numbered base first (b = 0) and depth first, so a parent precedes its
children; the moving bodies b ≥ 1 are stacked at index b − 1 in every per-body
array here. Each moving body b is placed on its parent by a constant transform
(R⁰_b, p⁰_b) followed by its joint motion about the unit axis a_b (body frame),
with θ_b = multiplier_b · q[coordinate_b] + offset_b:

    R_b = R_parent R⁰_b exp([a_b] θ_b),  p_b = p_parent + R_parent p⁰_b   (revolute)
    R_b = R_parent R⁰_b,                 p_b = p_parent + R_parent p⁰_b + θ_b R_parent R⁰_b a_b
                                                                           (prismatic)

:func:`host_body_frames` is that walk in NumPy for a batch of configurations
(tables built once on the host, checks at load time); the traced walks are in
:mod:`rbx.robots._spatial` (arrays) and :mod:`rbx.robots._kinematics` (fenced scalars).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._spatial import skew


@dataclasses.dataclass(frozen=True, eq=False)
class Topology:
    """Everything about a body tree that does not depend on q (NumPy, read-only).

    Attributes (B bodies, the base included; n_m = B − 1 moving bodies; n coordinates;
    L links):
        parent: parent body of each body, ``(B,)`` (−1 for the base).
        children: the child bodies of each body, a tuple of B tuples.
        path: for each body b, the moving bodies from b down to the base (b first,
            the base left out; ``()`` for the base).
        ancestor_mask: A[i, j] = 1 when moving body j + 1 is body i + 1 or one of its
            ancestors, ``(n_m, n_m)`` (lower triangular in the body order).
        link_mask: the same for links: 1 when moving body j + 1 carries link l
            (is its body or an ancestor), ``(L, n_m)``.
        coordinate, multiplier, offset: θ_b = multiplier · q[coordinate] + offset,
            ``(n_m,)`` each.
        revolute: whether each moving body turns (else it slides), ``(n_m,)`` bool.
        origin_rotation, origin_position: R⁰_b ``(n_m, 3, 3)``, p⁰_b ``(n_m, 3)`` [m].
        axis: a_b in the body frame, ``(n_m, 3)``.
        mimic: E with θ = E q + θ₀, ``(n_m, n)``.
        home_rotation, home_position: world pose of every body at q = 0 (θ = θ₀),
            ``(B, 3, 3)`` and ``(B, 3)`` [m].
        home_screw: world screw axis of every moving body at q = 0, rows (ω, v) with v
            the velocity of the point at the world origin, ``(n_m, 6)``.
    """

    parent: np.ndarray
    children: tuple[tuple[int, ...], ...]
    path: tuple[tuple[int, ...], ...]
    ancestor_mask: np.ndarray
    link_mask: np.ndarray
    coordinate: np.ndarray
    multiplier: np.ndarray
    offset: np.ndarray
    revolute: np.ndarray
    origin_rotation: np.ndarray
    origin_position: np.ndarray
    axis: np.ndarray
    mimic: np.ndarray
    home_rotation: np.ndarray
    home_position: np.ndarray
    home_screw: np.ndarray

    @property
    def n_moving(self) -> int:
        return len(self.coordinate)


def _frozen(a, dtype=None) -> np.ndarray:
    a = np.array(a, dtype)
    a.flags.writeable = False
    return a


def build_topology(bodies, n_q: int, link_body) -> Topology:
    """The :class:`Topology` of ``bodies`` (``Body`` records, base first, parents before
    children) with ``n_q`` coordinates and links attached to ``link_body``."""
    B, nm = len(bodies), len(bodies) - 1
    parent = [b.parent for b in bodies]
    children = [[] for _ in bodies]
    for b in range(1, B):
        children[parent[b]].append(b)
    path = [()]
    mask = np.zeros((nm, nm))
    for b in range(1, B):
        path.append((b, *path[parent[b]]))
        mask[b - 1, [j - 1 for j in path[b]]] = 1.0
    lb = np.asarray(link_body, int)
    link_mask = np.zeros((len(lb), nm))
    link_mask[lb > 0] = mask[lb[lb > 0] - 1]
    moving = bodies[1:]
    coordinate = np.array([b.coordinate for b in moving], int)
    multiplier = np.array([b.multiplier for b in moving], float)
    E = np.zeros((nm, n_q))
    E[np.arange(nm), coordinate] = multiplier
    partial = Topology(
        parent=_frozen(parent, int),
        children=tuple(tuple(c) for c in children),
        path=tuple(path),
        ancestor_mask=_frozen(mask),
        link_mask=_frozen(link_mask),
        coordinate=_frozen(coordinate),
        multiplier=_frozen(multiplier),
        offset=_frozen([b.offset for b in moving], float),
        revolute=_frozen([b.kind != "prismatic" for b in moving], bool),
        origin_rotation=_frozen(np.reshape([b.origin[:3, :3] for b in moving], (nm, 3, 3))),
        origin_position=_frozen(np.reshape([b.origin[:3, 3] for b in moving], (nm, 3))),
        axis=_frozen(np.reshape([b.axis for b in moving], (nm, 3)), float),
        mimic=_frozen(E),
        home_rotation=None,
        home_position=None,
        home_screw=None,
    )
    R, p, a = host_body_frames(partial, np.zeros((1, n_q)))
    R, p, a = R[0], p[0], a[0]
    rev = partial.revolute[:, None]
    screw = np.concatenate([rev * a, np.where(rev, np.cross(p[1:], a), a)], -1)
    return dataclasses.replace(
        partial, home_rotation=_frozen(R), home_position=_frozen(p), home_screw=_frozen(screw)
    )


def host_body_frames(topology: Topology, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose of every body and world axis of every moving body, in NumPy float64.

    The walk of the module docstring, vectorised over a batch and looped over the
    bodies in Python: no compile.

    Args:
        q: configurations, shape ``(K, n)``.

    Returns:
        R ``(K, B, 3, 3)``, p ``(K, B, 3)`` [m], world axes a_w ``(K, n_m, 3)``.
    """
    t = topology
    q = np.asarray(q, np.float64)
    K, nm = q.shape[0], t.n_moving
    theta = t.multiplier * q[:, t.coordinate] + t.offset  # (K, n_m)
    R = np.zeros((K, nm + 1, 3, 3))
    p = np.zeros((K, nm + 1, 3))
    aw = np.zeros((K, nm, 3))
    R[:, 0] = np.eye(3)
    Kx = skew(t.axis)
    for i in range(nm):
        b, par = i + 1, t.parent[i + 1]
        Ro = R[:, par] @ t.origin_rotation[i]
        po = p[:, par] + R[:, par] @ t.origin_position[i]
        aw[:, i] = Ro @ t.axis[i]
        th = theta[:, i]
        if t.revolute[i]:
            c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
            R[:, b] = Ro @ (np.eye(3) + s * Kx[i] + (1.0 - c) * (Kx[i] @ Kx[i]))
            p[:, b] = po
        else:
            R[:, b] = Ro
            p[:, b] = po + th[:, None] * aw[:, i]
    return R, p, aw
