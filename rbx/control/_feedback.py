"""Feedback controllers ``controller(params, state, t) -> tau`` built by factories.

Every factory returns a :class:`jax.tree_util.Partial` whose arguments (gains,
references, motors) are pytree leaves, so they are traced: changing a gain,
or ``vmap``-ing over gains, does not recompile a rollout. Static structure
(the model :class:`~rbx.System`, a plain-function reference) is bound into
the Partial's function by a small frozen, hashable wrapper, so two
controllers built alike compare equal and share one compiled rollout.

``params`` in the controller signature are the *simulated* system's params;
model-based controllers use them unless a ``model_params`` is given (model
mismatch). All outputs have the dtype of ``state.qd``.

Gains ``kp``, ``kd`` are scalars, per-joint vectors ``(n,)`` or matrices
``(n, n)``. A reference is a callable ``t -> (q_r, q̇_r, q̈_r)``, each of
shape ``(n,)`` (see :func:`sinusoidal_reference`,
:func:`trajectory_reference`, :func:`constant_reference`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..actuation import DCMotor, clip_to_motor_envelope
from ..core import Array, Controller, PyTree, Reference, as_tree_partial, tree_partial, wrap_angle
from ..core.internal import (
    State,
    System,
    generalized_force,
    gravity_vector,
    inverse_dynamics,
    potential_energy,
    total_energy,
)
from ._lqr import LQR

Partial = jax.tree_util.Partial


def _gain(K, e: Array) -> Array:
    K = jnp.asarray(K, e.dtype)
    return K @ e if K.ndim == 2 else K * e


def _angle_error(dq: Array, wrap) -> Array:
    """dq with its angles (``wrap``: True, or a per-coordinate mask) wrapped to [−π, π)."""
    mask = jnp.broadcast_to(jnp.asarray(wrap, bool), dq.shape)
    return jnp.where(mask, wrap_angle(dq), dq)


def _wrap_mask(wrap, where: str, n: int | None = None):
    """``wrap`` as a bool or a bool array of one entry per coordinate (a pytree leaf)."""
    if isinstance(wrap, bool):
        return wrap
    if isinstance(wrap, jax.Array) and not jnp.issubdtype(wrap.dtype, jnp.bool_):
        raise ValueError(f"{where}: wrap must be a bool or bools, got dtype {wrap.dtype}")
    if not isinstance(wrap, jax.Array):
        try:
            wrap = tuple(bool(w) for w in wrap)
        except TypeError:
            raise ValueError(
                f"{where}: wrap must be a bool or one bool per coordinate, got {wrap!r}"
            ) from None
    mask = jnp.asarray(wrap, bool)
    if mask.ndim > 1 or (n is not None and mask.ndim == 1 and mask.shape[0] != n):
        raise ValueError(
            f"{where}: wrap must be a bool or one bool per coordinate (n = {n}), "
            f"got shape {mask.shape}"
        )
    return mask


# ---------------------------------------------------------------- references


def _constant_ref(q_ref, t):
    del t
    z = jnp.zeros_like(q_ref)
    return q_ref, z, z


def constant_reference(q_ref) -> Partial:
    """A set point: t ↦ (q_r, 0, 0); ``q_ref`` shape ``(n,)`` [rad or m]."""
    return tree_partial(_constant_ref, jnp.atleast_1d(jnp.asarray(q_ref)))


def _sinusoid_ref(offset, amplitude, frequency, phase, t):
    w = 2 * math.pi * frequency
    s, c = jnp.sin(w * t + phase), jnp.cos(w * t + phase)
    return offset + amplitude * s, amplitude * w * c, -amplitude * w**2 * s


def sinusoidal_reference(*, offset, amplitude, frequency, phase=0.0) -> Partial:
    """Per-joint sinusoid q_r(t) = q₀ + a sin(2π f t + φ) with exact q̇_r, q̈_r.

    Args:
        offset: q₀, shape ``(n,)``; amplitude: a, ``(n,)``; frequency: f [Hz],
        ``(n,)`` or scalar; phase: φ [rad], ``(n,)`` or scalar.
    """
    offset = jnp.atleast_1d(jnp.asarray(offset, dtype=float))
    cast = lambda x: jnp.broadcast_to(jnp.asarray(x, offset.dtype), offset.shape)
    return tree_partial(_sinusoid_ref, offset, cast(amplitude), cast(frequency), cast(phase))


def _derivatives(f, args, t):
    g = lambda t_: f(*args, t_)
    dg = lambda t_: jax.jvp(g, (t_,), (jnp.ones_like(t_),))[1]
    q = g(t)
    qd, qdd = jax.jvp(dg, (t,), (jnp.ones_like(t),))
    return q, qd, qdd


def trajectory_reference(f, *args) -> Partial:
    """A reference from a path ``f(*args, t) -> q_r`` (shape ``(n,)``), derivatives by autodiff.

    q̇_r = d f/dt and q̈_r = d² f/dt² are forward-mode derivatives; ``args``
    (pytrees) are traced.
    """
    return tree_partial(_derivatives, args, static=(f,))


# ---------------------------------------------------------------- PD family


def _pd(kp, kd, reference, params, state: State, t):
    del params
    q_r, qd_r, _ = reference(t)
    q_r = jnp.asarray(q_r, state.qd.dtype)
    qd_r = jnp.asarray(qd_r, state.qd.dtype)
    return _gain(kp, q_r - state.q) + _gain(kd, qd_r - state.qd)


def _reference_arg(q_ref, reference):
    if (q_ref is None) == (reference is None):
        raise ValueError("give exactly one of q_ref (a set point) or reference (t -> q, qd, qdd)")
    return constant_reference(q_ref) if reference is None else as_tree_partial(reference)


def pd_controller(*, kp, kd, q_ref=None, reference=None) -> Partial:
    """PD control τ = K_p (q_r − q) + K_d (q̇_r − q̇) [N·m].

    Args:
        kp, kd: gains (scalar, ``(n,)`` or ``(n, n)``) [N·m/rad, N·m·s/rad].
        q_ref: set point ``(n,)``; or
        reference: callable t ↦ (q_r, q̇_r, q̈_r).
    """
    return tree_partial(_pd, kp, kd, _reference_arg(q_ref, reference))


def _pd_gravity(system, kp, kd, reference, model_params, params, state: State, t):
    p = params if model_params is None else model_params
    g = gravity_vector(system, p, state.q)
    return _pd(kp, kd, reference, params, state, t) + g


def pd_gravity_controller(
    system: System, *, kp, kd, q_ref=None, reference=None, model_params=None
) -> Partial:
    """PD with gravity compensation τ = K_p (q_r − q) + K_d (q̇_r − q̇) + G(q) [N·m].

    For a set point and symmetric K_p, K_d ≻ 0 and dissipative Q_nc, the
    Lyapunov function V = ½ q̇ᵀ M q̇ + ½ eᵀ K_p e (e = q_r − q) has
    V̇ = −q̇ᵀ K_d q̇ + q̇ᵀ Q_nc ≤ 0.

    Args:
        system: the model (G from its potential energy).
        kp, kd, q_ref, reference: as in :func:`pd_controller`.
        model_params: params for G (default: the simulated params).
    """
    return tree_partial(
        _pd_gravity, kp, kd, _reference_arg(q_ref, reference), model_params, static=(system,)
    )


def _computed_torque(system, kp, kd, reference, model_params, params, state: State, t):
    p = params if model_params is None else model_params
    q_r, qd_r, qdd_r = (jnp.asarray(x, state.qd.dtype) for x in reference(t))
    v = qdd_r + _gain(kd, qd_r - state.qd) + _gain(kp, q_r - state.q)
    return inverse_dynamics(system, p, state.q, state.qd, v)


def computed_torque_controller(
    system: System, reference: Reference, *, kp, kd, model_params=None
) -> Partial:
    """Computed torque (inverse dynamics) tracking control.

        τ = M(q) (q̈_r + K_d ė + K_p e) + C(q, q̇) q̇ + G(q) − Q_nc(q, q̇),   e = q_r − q

    With an exact model the error obeys ë + K_d ė + K_p e = 0.

    Args:
        system: the model.
        reference: callable t ↦ (q_r, q̇_r, q̈_r) (a Partial is traced).
        kp, kd: gains (scalar, ``(n,)`` or ``(n, n)``) [1/s², 1/s].
        model_params: params of the model (default: the simulated params).
    """
    return tree_partial(
        _computed_torque, kp, kd, as_tree_partial(reference), model_params, static=(system,)
    )


# ---------------------------------------------------------------- swing-up


def _energy_shaping(
    system,
    flags,
    gain,
    torque_limit,
    q_target,
    kick_velocity,
    model_params,
    params,
    state: State,
    t,
):
    del t
    (compensate_friction,) = flags
    p = params if model_params is None else model_params
    q, qd = state
    dtype = qd.dtype
    e_target = potential_energy(system, p, jnp.asarray(q_target, dtype))
    e = total_energy(system, p, q, qd)
    kick = jnp.asarray(kick_velocity, dtype)
    direction = jnp.where(qd >= 0, 1.0, -1.0).astype(dtype)
    qd_eff = jnp.where(jnp.abs(qd) < kick, kick * direction, qd)
    u = jnp.asarray(gain, dtype) * (e_target - e) * qd_eff
    if compensate_friction:
        u = u - generalized_force(system, p, q, qd)
    lim = jnp.asarray(torque_limit, dtype)
    return jnp.clip(u, -lim, lim)


def energy_shaping_controller(
    system: System,
    *,
    gain,
    torque_limit,
    q_target,
    kick_velocity=0.05,
    compensate_friction: bool = True,
    model_params=None,
) -> Partial:
    """Energy-shaping swing-up τ = sat_{u_max}(k (E* − E) q̇ − Q_nc) [N·m].

    E = T + V is the model's total energy and E* = V(q_target) the energy of
    the target at rest (the upright: 2 m g l for the pendulum). Then
    Ė = q̇ᵀ(τ + Q_nc) = k (E* − E) |q̇|² ≥ 0 below E* while unsaturated: the
    controller pumps energy until the homoclinic orbit of the target. To start
    from rest, |q̇| is floored at ``kick_velocity`` (keeping the sign of q̇,
    +1 at q̇ = 0) in that product.

    Args:
        system: the model (any system whose energy reaches E* at the target).
        gain: k [N·m/(J·rad/s)] = [s/rad].
        torque_limit: u_max [N·m] (a symmetric clip; use :func:`motor_limited` for a motor).
        q_target: target configuration, shape ``(n,)``.
        kick_velocity: floor on |q̇| in the pumping law [rad/s].
        compensate_friction: subtract the model's Q_nc (static flag).
        model_params: params of the model (default: the simulated params).
    """
    return tree_partial(
        _energy_shaping,
        gain,
        torque_limit,
        jnp.atleast_1d(jnp.asarray(q_target, dtype=float)),
        kick_velocity,
        model_params,
        static=(system, (bool(compensate_friction),)),
    )


def _lqr(K, q_eq, tau_eq, wrap, params, state: State, t):
    del params, t
    dq = _angle_error(state.q - jnp.asarray(q_eq, state.q.dtype), wrap)
    x = jnp.concatenate([dq, state.qd])
    return jnp.asarray(tau_eq, state.qd.dtype) - jnp.asarray(K, state.qd.dtype) @ x


def lqr_controller(design: LQR, *, wrap=True) -> Partial:
    """Linear state feedback τ = τ_eq − K (w(q − q_eq), q̇) from an :class:`LQR` design.

    ``wrap`` says which coordinates are angles: their error is wrapped to
    [−π, π) (:func:`rbx.core.wrap_angle`), the others (prismatic, in m) are
    used as they are. ``True`` (default: every coordinate is an angle, as in
    the shipped pendulum and 2R arm), ``False`` (none), or one bool per
    coordinate, e.g. ``(False, True)`` for a cart-pole (x, θ).
    """
    return tree_partial(
        _lqr,
        design.K,
        design.q_eq,
        design.tau_eq,
        _wrap_mask(wrap, "lqr_controller", design.K.shape[0]),
    )


def lqr_region_level(design: LQR, torque_limit) -> Array:
    """Largest ρ with |τ_eq − K x̃|_i ≤ u_max on the ellipsoid x̃ᵀ P x̃ ≤ ρ.

    On the ellipsoid max |K_i x̃| = √(ρ K_i P⁻¹ K_iᵀ), so the LQR output stays
    within ± u_max,i while √(ρ d_i) ≤ u_max,i − |τ_eq,i|:

        ρ = min_i (u_max,i − |τ_eq,i|)² / (K_i P⁻¹ K_iᵀ)   (0 if some |τ_eq,i| ≥ u_max,i)

    On that sublevel set the LQR does not saturate, so it is a (linearised)
    region-of-attraction estimate for the switch of :func:`switching_controller`.
    The holding torque τ_eq counts against the limit (it is zero only where
    G(q_eq) = 0, e.g. the upright pendulum).
    """
    Pinv_Kt = jnp.linalg.solve(design.P, design.K.T)
    d = jnp.einsum("ij,ji->i", design.K, Pinv_Kt)
    u = jnp.broadcast_to(jnp.asarray(torque_limit, d.dtype), d.shape)
    margin = jnp.maximum(u - jnp.abs(jnp.asarray(design.tau_eq, d.dtype)), 0.0)
    return jnp.min(margin**2 / d)


def region_value(P, q_target, state: State, *, wrap=True) -> Array:
    """x̃ᵀ P x̃ with x̃ = (w(q − q*), q̇); ``wrap`` as in :func:`lqr_controller`.

    Angles (``wrap`` True, or True in a per-coordinate mask) are wrapped to
    [−π, π); prismatic coordinates are not.
    """
    dq = state.q - jnp.asarray(q_target, state.q.dtype)
    dq = _angle_error(dq, _wrap_mask(wrap, "region_value"))
    x = jnp.concatenate([dq, state.qd])
    return x @ jnp.asarray(P, x.dtype) @ x


def _switch(far, near, P, q_target, level, wrap, params, state: State, t):
    inside = region_value(P, q_target, state, wrap=wrap) < level
    return jnp.where(inside, near(params, state, t), far(params, state, t))


def switching_controller(
    far: Controller, near: Controller, *, P, q_target, level, wrap=True
) -> Partial:
    """Use ``near`` inside the ellipsoid x̃ᵀ P x̃ < ρ about the target, ``far`` outside.

        τ = near(x) if (w(q − q*), q̇)ᵀ P (w(q − q*), q̇) < ρ else far(x)

    Typically ``far`` = energy shaping, ``near`` = LQR, P its Riccati matrix
    and ρ from :func:`lqr_region_level`. ``wrap`` marks the angular
    coordinates as in :func:`lqr_controller`. Memoryless (no hysteresis).
    """
    return tree_partial(
        _switch,
        as_tree_partial(far),
        as_tree_partial(near),
        P,
        jnp.atleast_1d(jnp.asarray(q_target, dtype=float)),
        level,
        _wrap_mask(wrap, "switching_controller"),
    )


# ---------------------------------------------------------------- actuator limits


def _motor_limited(controller, motor, params, state: State, t):
    return clip_to_motor_envelope(motor, controller(params, state, t), state.qd)


def motor_limited(controller: Controller, motor: DCMotor) -> Partial:
    """The controller with its torque clipped to a motor's torque-speed envelope.

        τ = clip(c(x, t), τ_min(q̇), τ_max(q̇))   (see :func:`rbx.actuation.torque_limits`)

    ``motor`` is a :class:`~rbx.actuation.DCMotor` (per-joint fields broadcast; traced).
    """
    return tree_partial(_motor_limited, as_tree_partial(controller), motor)


def _torque_clipped(controller, limit, params, state: State, t):
    tau = controller(params, state, t)
    lim = jnp.asarray(limit, tau.dtype)
    return jnp.clip(tau, -lim, lim)


def torque_clipped(controller: Controller, torque_limit) -> Partial:
    """The controller with a constant symmetric torque limit, τ = clip(c(x, t), −u_max, u_max).

    ``torque_limit``: u_max [N·m], scalar or per joint ``(n,)`` (traced).
    """
    return tree_partial(_torque_clipped, as_tree_partial(controller), torque_limit)


def swing_up_controller(
    system: System,
    params: PyTree,
    *,
    torque_limit,
    gain,
    Q,
    R,
    q_target,
    level=None,
    kick_velocity=0.05,
    wrap=True,
) -> tuple[Partial, LQR]:
    """Energy shaping far from the target, LQR near it (the switch of :func:`switching_controller`).

    The LQR is designed by :func:`rbx.control.lqr_design` at ``params``; the switch
    level defaults to :func:`lqr_region_level` for ``torque_limit``. The
    output is clipped to ± ``torque_limit`` (wrap it in :func:`motor_limited`
    for a motor envelope). ``wrap`` marks the angular coordinates (as in
    :func:`lqr_controller`). Returns (controller, design).
    """
    from ._lqr import lqr_design

    design = lqr_design(system, params, q_eq=q_target, Q=Q, R=R)
    if level is None:
        level = lqr_region_level(design, torque_limit)
    far = energy_shaping_controller(
        system,
        gain=gain,
        torque_limit=torque_limit,
        q_target=q_target,
        kick_velocity=kick_velocity,
    )
    near = lqr_controller(design, wrap=wrap)
    ctrl = switching_controller(far, near, P=design.P, q_target=design.q_eq, level=level, wrap=wrap)
    return torque_clipped(ctrl, torque_limit), design
