"""Actuator and sensor effects added to any system for identification.

The torque that reaches the joints is modelled from the measured torque
τ_m(t) of each joint as

    u(t)   = g ⊙ τ_m(t − d) + τ_off + τ_off,r             gain g, delay d [s], offsets
    T u̇_f = u − u_f                                        first-order lag, T [s]
    τ      = u_f − F_s e^{−(q̇/v_st)²} tanh(q̇/v_s) − ΔF_c tanh²(q̇/v_s)

(``u_f = u`` without a lag). τ_off,r is an offset of the window's recording
(a per-recording nuisance such as a sensor zero that changes between
sessions). The Stribeck term raises the friction near zero speed by F_s
above the system's Coulomb level, decaying over v_st; the asymmetry ΔF_c
makes the Coulomb level F_c + ΔF_c for q̇ > 0 and F_c − ΔF_c for q̇ < 0 (with
the system's symmetric F_c tanh(q̇/v_s); tanh² is the smooth |tanh|, so the
integrator sees no kink at q̇ = 0). A lag's state at a window's start is the
lag's response to the torque of the window's history (exact for the held or
interpolated torque; start from the earliest history sample). A delay needs the torque between
samples: with a delay the measured torque is interpolated linearly between
its samples (a continuous d, differentiable), otherwise it is held
(zero-order hold). Each effect is optional (a ``None`` field is absent).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp

from ..core import Array, PyTree
from ._parameterization import Parameterization


class Effects(NamedTuple):
    """Values of the actuator/sensor effects (each ``None`` when absent), per joint ``(n,)``.

    Attributes:
        gain: torque gain g (1 = ideal).
        offset: constant torque offset τ_off [N·m].
        recording_offset: per-recording offsets, shape ``(R, n)`` [N·m].
        delay: transport delay d [s].
        lag: first-order time constant T [s] (> 0).
        stribeck: extra static friction F_s [N·m].
        stribeck_velocity: its velocity scale v_st [rad/s].
        coulomb_asymmetry: ΔF_c [N·m].
        velocity_scale: v_s of the tanh in the friction terms [rad/s].
    """

    gain: Array | None = None
    offset: Array | None = None
    recording_offset: Array | None = None
    delay: Array | None = None
    lag: Array | None = None
    stribeck: Array | None = None
    stribeck_velocity: Array | None = None
    coulomb_asymmetry: Array | None = None
    velocity_scale: Array | None = None


class ModelParams(NamedTuple):
    """A system's params with actuator/sensor effects (what simulation functions accept)."""

    system: PyTree
    effects: Effects


def split_params(params) -> tuple[PyTree, Effects]:
    """``(system params, effects)`` of plain params or :class:`ModelParams`."""
    if isinstance(params, ModelParams):
        return params.system, params.effects
    return params, Effects()


def input_torque(e: Effects, tau_meas: Array, recording) -> Array:
    """u = g ⊙ τ_m + τ_off + τ_off,r (before lag and friction), shape ``(n,)``."""
    u = tau_meas if e.gain is None else e.gain * tau_meas
    if e.offset is not None:
        u = u + e.offset
    if e.recording_offset is not None:
        u = u + e.recording_offset[recording]
    return u


def friction_torque(e: Effects, qd: Array) -> Array:
    """Extra friction F_s e^{−(q̇/v_st)²} tanh(q̇/v_s) + ΔF_c tanh²(q̇/v_s) [N·m]."""
    out = jnp.zeros_like(qd)
    if e.stribeck is None and e.coulomb_asymmetry is None:
        return out
    s = jnp.tanh(qd / e.velocity_scale)
    if e.stribeck is not None:
        out = out + e.stribeck * jnp.exp(-((qd / e.stribeck_velocity) ** 2)) * s
    if e.coulomb_asymmetry is not None:
        out = out + e.coulomb_asymmetry * s**2
    return out


@dataclasses.dataclass(frozen=True)
class EffectOptions:
    """Which effects to identify (static; hashable).

    Attributes:
        gain, offset, recording_offsets, delay, lag, stribeck, coulomb_asymmetry:
            switch each effect on (see the module docstring).
        velocity_scale: v_s of the friction terms [rad/s] (fixed, > 0).
    """

    gain: bool = False
    offset: bool = False
    recording_offsets: bool = False
    delay: bool = False
    lag: bool = False
    stribeck: bool = False
    coulomb_asymmetry: bool = False
    velocity_scale: float = 0.05

    def __post_init__(self):
        if not self.velocity_scale > 0:
            raise ValueError(f"velocity_scale must be > 0 rad/s, got {self.velocity_scale}")

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) for f in dataclasses.fields(self) if f.type == "bool")


# name, Effects field, positive, initial value, scale
_SPEC = (
    ("gain", "gain", True, 1.0, 1.0),
    ("offset", "offset", False, 0.0, 0.05),
    ("delay", "delay", False, 0.002, 0.005),
    ("lag", "lag", True, 0.005, 0.005),
    ("stribeck", "stribeck", True, 0.05, 0.05),
    ("stribeck", "stribeck_velocity", True, 0.2, 0.2),
    ("coulomb_asymmetry", "coulomb_asymmetry", False, 0.0, 0.05),
)
_SHORT = dict(
    gain="gain",
    offset="offset",
    delay="delay",
    lag="lag",
    stribeck="Fs",
    stribeck_velocity="v_st",
    coulomb_asymmetry="dFc",
)


def with_effects(
    param: Parameterization,
    options: EffectOptions,
    *,
    n_q: int,
    recordings: tuple[str, ...] = ("0",),
    initial: dict | None = None,
) -> Parameterization:
    """θ = (θ_system, θ_effects) ↦ :class:`ModelParams`.

    Effect parameters are named ``gain, offset, delay, lag, Fs, v_st, dFc``
    (suffixed ``_j`` per joint when n > 1) and ``offset[<recording>]``.

    Args:
        param: the system's parameterisation.
        options: which effects.
        n_q: joints n.
        recordings: recording names (for per-recording offsets).
        initial: starting values by name (default: neutral values, a 2 ms delay,
            a 5 ms lag).
    """
    names, fields, positive, init, scale = list(param.names), [], list(param.positive), [], []
    init = list(param.initial)
    scale = list(param.scale)
    suffix = [""] if n_q == 1 else [f"_{j + 1}" for j in range(n_q)]
    for flag, field, pos, v0, s in _SPEC:
        if getattr(options, flag):
            for j, sx in enumerate(suffix):
                names.append(_SHORT[field] + sx)
                fields.append((field, j, None))
                positive.append(pos), init.append(v0), scale.append(s)
    if options.recording_offsets:
        for r, rn in enumerate(recordings):
            for j, sx in enumerate(suffix):
                names.append(f"offset{sx}[{rn}]")
                fields.append(("recording_offset", j, r))
                positive.append(False), init.append(0.0), scale.append(0.05)
    unknown = sorted(set(initial or {}) - set(names))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {names}")
    for k, v in (initial or {}).items():
        init[names.index(k)] = float(v)
    p_sys, n_rec = param.size, len(recordings)
    vs = float(options.velocity_scale)

    def to_params(theta):
        values: dict = {}
        for i, (field, j, r) in enumerate(fields):
            shape = (n_rec, n_q) if field == "recording_offset" else (n_q,)
            cur = values.get(field, jnp.zeros(shape, theta.dtype))
            values[field] = cur.at[(r, j) if r is not None else j].set(theta[p_sys + i])
        if values.keys() & {"stribeck", "coulomb_asymmetry"}:
            values["velocity_scale"] = jnp.full((n_q,), vs, theta.dtype)
        return ModelParams(param.to_params(theta[:p_sys]), Effects(**values))

    return Parameterization(tuple(names), to_params, tuple(init), tuple(positive), tuple(scale))
