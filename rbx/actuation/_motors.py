"""DC motors behind gearboxes: torque-speed envelopes, saturation, reflected inertia.

A brushed (or field-oriented brushless) DC motor driven by a voltage-limited,
current-limited amplifier obeys, at the motor shaft,

    V = R i + k_t ω_m,   τ_m = k_t i      (k_v = k_t in SI units, thermal-free)

so at full supply voltage the torque falls linearly with speed,

    τ_m(ω_m) = τ_s (1 − ω_m / ω_0),   τ_s = k_t V / R,   ω_0 = V / k_t,

the *torque-speed line* from the stall torque τ_s to the no-load speed ω_0.
A gearbox of ratio N (motor turns per output turn) and efficiency η maps the
motor to the joint (backlash-free). Its loss always takes power out of the
flow, so which side it is on depends on the direction of the power:

    motoring    (τ q̇ ≥ 0, motor drives the load):   τ = N η τ_m
    back-driven (τ q̇ < 0, load drives the motor):   τ = N τ_m / η
    q̇ = ω_m / N,   ω_m = N q̇

so the motor-side power τ_m ω_m is never below the load power τ q̇ (the
gearbox never creates energy: τ_m ω_m − τ q̇ = (1 − η) |τ_m ω_m| or
(1 − η) |τ q̇| ≥ 0). At the output the stall torque scales by N·η and the
no-load speed by 1/N; when braking, the joint can absorb up to 1/η² times
the torque it can drive with at the same motor current.

All quantities of :class:`DCMotor` are at the *motor shaft*; the functions
here take and return *joint-side* torques [N·m] and speeds [rad/s] unless
their name says otherwise. Everything is elementwise, so a motor whose fields
have shape ``(n,)`` describes one motor per joint.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp

from ..core import Array, PyTree, base_params, on_base
from ..core.internal import System, params_dataclass


@params_dataclass
class DCMotor:
    """A DC motor with a gearbox (motor-shaft quantities, SI units).

    Attributes:
        stall_torque: τ_s at the motor shaft at full voltage and zero speed [N·m].
        no_load_speed: ω_0 at the motor shaft at full voltage and zero torque [rad/s].
        torque_constant: k_t [N·m/A] (= back-EMF constant k_e [V·s/rad]).
        gear_ratio: N, motor turns per joint turn (1 = direct drive).
        efficiency: η ∈ (0, 1] of the gearbox.
        rotor_inertia: I_m of the rotor about its axis [kg·m²].
        torque_limit: |τ_m| bound from the amplifier's peak current, k_t i_max
            [N·m] (``inf``: only the voltage line limits).
        speed_limit: |ω_m| bound [rad/s] (``inf``: none beyond ω_0).
    """

    stall_torque: float = 1.0
    no_load_speed: float = 100.0
    torque_constant: float = 0.1
    gear_ratio: float = 1.0
    efficiency: float = 1.0
    rotor_inertia: float = 0.0
    torque_limit: float = math.inf
    speed_limit: float = math.inf


def dc_motor_from_electrical(
    *,
    torque_constant,
    resistance,
    voltage,
    gear_ratio=1.0,
    efficiency=1.0,
    rotor_inertia=0.0,
    current_limit=math.inf,
    speed_limit=math.inf,
) -> DCMotor:
    """A :class:`DCMotor` from its electrical constants.

        τ_s = k_t V / R,   ω_0 = V / k_t,   τ_limit = k_t i_max

    Args:
        torque_constant: k_t [N·m/A] (k_v = k_t).
        resistance: terminal resistance R [Ω].
        voltage: supply voltage V [V].
        gear_ratio, efficiency, rotor_inertia, speed_limit: as in :class:`DCMotor`.
        current_limit: amplifier peak current i_max [A].
    """
    return DCMotor(
        stall_torque=torque_constant * voltage / resistance,
        no_load_speed=voltage / torque_constant,
        torque_constant=torque_constant,
        gear_ratio=gear_ratio,
        efficiency=efficiency,
        rotor_inertia=rotor_inertia,
        torque_limit=torque_constant * current_limit,
        speed_limit=speed_limit,
    )


# The T-Motor AK80-6 as published in the DFKI torque_limited_simple_pendulum
# documentation (docs/reference.md, "Physical Parameters of the Actuator" and
# "Motor Constants (before the gearbox)"). Published there: 24 V supply; peak
# current 24 A; torque constant k_t = 0.091 N·m/A; peak motor torque 2.184 N·m;
# peak output torque 12 N·m; gear 6:1; phase-to-phase resistance 0.170 Ω;
# "max. velocity at 24 V" 251.2 rad/s (2400 rpm) at the motor; max. output
# velocity 38.2 rad/s (365 rpm, after the gearbox); rotor inertia
# 6.0719e-5 kg·m² (also in data/dfki_pendulum/README.md).
_AK80_6 = dict(
    torque_constant=0.091,
    resistance=0.170,
    peak_current=24.0,
    no_load_speed=251.2,
    peak_output_torque=12.0,
    gear_ratio=6.0,
    max_output_speed=38.2,
    rotor_inertia=6.0719e-5,
)


def ak80_6(*, gear_ratio=6.0) -> DCMotor:
    """The T-Motor AK80-6 quasi-direct-drive actuator (optionally re-geared).

    Published (DFKI torque_limited_simple_pendulum documentation,
    ``docs/reference.md``; the rotor inertia also in
    ``data/dfki_pendulum/README.md``):

    - torque constant k_t = 0.091 N·m/A, taken as the back-EMF constant too;
    - torque limit k_t · 24 A = 2.184 N·m at the motor (the published peak);
    - no-load speed ω_0 = 251.2 rad/s at the motor (published "max. velocity
      at 24 V", 2400 rpm; 41.9 rad/s at the 6:1 output);
    - resistance R = 0.170 Ω (phase to phase);
    - speed limit 38.2 rad/s *at the output* (published "max. velocity after
      the gearbox"), i.e. 229.2 rad/s at the motor for the stock 6:1 gear;
      kept on the motor side when re-geared (7.2 rad/s at the joint for
      N = 32);
    - rotor inertia I_m = 6.0719e-5 kg·m².

    Inferred (the data sheet does not give them):

    - stall torque τ_s = k_t² ω_0 / R = 12.24 N·m at the motor, so that the
      torque-speed line of :class:`DCMotor` has the published k_t, R and ω_0
      (its slope k_t²/R is the back-EMF damping). The implied supply
      V = k_t ω_0 = 22.9 V is 5 % below the published 24 V: the sheet's
      k_e = 0.009524 V/rpm and k_v = 100 rpm/V disagree by that much, and
      ω_0 = 24 V / k_t would be 263.7 rad/s. Never reached in use: the
      current limit (2.184 N·m) binds first;
    - efficiency η = 12 / (6 · 2.184) = 0.916, the ratio of the published
      peak output torque to N times the peak motor torque (the rated
      figures, 6 N·m and 1.092 N·m, give the same ratio); applied as in the
      module docstring (N η τ_m when motoring, N τ_m / η when back-driven).

    Args:
        gear_ratio: N; 6 is the product, other values model the same motor
            behind another gearbox (same η).
    """
    d = _AK80_6
    peak_motor = d["torque_constant"] * d["peak_current"]
    return DCMotor(
        stall_torque=d["torque_constant"] ** 2 * d["no_load_speed"] / d["resistance"],
        no_load_speed=d["no_load_speed"],
        torque_constant=d["torque_constant"],
        gear_ratio=gear_ratio,
        efficiency=d["peak_output_torque"] / (d["gear_ratio"] * peak_motor),
        rotor_inertia=d["rotor_inertia"],
        torque_limit=peak_motor,
        speed_limit=d["max_output_speed"] * d["gear_ratio"],
    )


# ---------------------------------------------------------------- curves


def resistance(motor: DCMotor):
    """Terminal resistance implied by the line, R = k_t² ω_0 / τ_s [Ω]."""
    return motor.torque_constant**2 * motor.no_load_speed / motor.stall_torque


def voltage(motor: DCMotor):
    """Supply voltage implied by the line, V = k_t ω_0 [V]."""
    return motor.torque_constant * motor.no_load_speed


def output_torque(motor: DCMotor, motor_torque: Array, qd: Array) -> Array:
    """Joint torque from the motor torque τ_m at joint speed q̇ through the gearbox [N·m].

        τ = N η τ_m   if τ_m q̇ ≥ 0 (motoring, including q̇ = 0)
        τ = N τ_m / η if τ_m q̇ < 0 (back-driven: the load feeds power to the motor)

    Elementwise; the result has the dtype of ``motor_torque`` (float).
    """
    tm = jnp.asarray(motor_torque)
    dtype = tm.dtype if jnp.issubdtype(tm.dtype, jnp.floating) else jnp.result_type(float)
    tm = tm.astype(dtype)
    qd = jnp.asarray(qd, dtype)
    N, eta = jnp.asarray(motor.gear_ratio, dtype), jnp.asarray(motor.efficiency, dtype)
    return jnp.where(tm * qd >= 0, N * eta * tm, N * tm / eta)


def motor_torque(motor: DCMotor, tau: Array, qd: Array) -> Array:
    """Motor torque τ_m giving the joint torque τ at joint speed q̇ [N·m].

        τ_m = τ / (N η)   if τ q̇ ≥ 0 (motoring),
        τ_m = η τ / N     if τ q̇ < 0 (back-driven)

    The inverse of :func:`output_torque`.
    """
    tau = jnp.asarray(tau)
    dtype = tau.dtype if jnp.issubdtype(tau.dtype, jnp.floating) else jnp.result_type(float)
    tau = tau.astype(dtype)
    qd = jnp.asarray(qd, dtype)
    N, eta = jnp.asarray(motor.gear_ratio, dtype), jnp.asarray(motor.efficiency, dtype)
    return jnp.where(tau * qd >= 0, tau / (N * eta), eta * tau / N)


def output_stall_torque(motor: DCMotor):
    """Stall torque at the joint, N η τ_s [N·m] (q̇ = 0 counts as motoring)."""
    return motor.gear_ratio * motor.efficiency * motor.stall_torque


def output_no_load_speed(motor: DCMotor):
    """No-load speed at the joint, ω_0 / N [rad/s]."""
    return motor.no_load_speed / motor.gear_ratio


def output_torque_limit(motor: DCMotor):
    """Peak (current-limited) driving torque at the joint, N η τ_limit [N·m].

    When back-driven the joint can hold up to N τ_limit / η (see :func:`torque_limits`).
    """
    return motor.gear_ratio * motor.efficiency * motor.torque_limit


def output_speed_limit(motor: DCMotor):
    """Speed limit at the joint, ω_limit / N [rad/s]."""
    return motor.speed_limit / motor.gear_ratio


def torque_speed_line(motor: DCMotor, qd: Array) -> Array:
    """The full-voltage torque-speed line at the joint [N·m].

        τ_m(q̇) = τ_s (1 − N q̇ / ω_0),   τ = output_torque(τ_m, q̇)

    i.e. N η τ_s (1 − N q̇/ω_0) between stall and no-load (motoring), and
    through 1/η beyond (q̇ < 0 or q̇ > ω_0/N, where the load drives the motor).
    ``qd``: joint speed [rad/s], any shape. No current or speed limit applied.
    """
    qd = jnp.asarray(qd)
    if not jnp.issubdtype(qd.dtype, jnp.floating):
        qd = qd.astype(jnp.result_type(float))
    tm = motor.stall_torque * (1.0 - motor.gear_ratio * qd / motor.no_load_speed)
    return output_torque(motor, jnp.asarray(tm, qd.dtype), qd)


def torque_limits(motor: DCMotor, qd: Array) -> tuple[Array, Array]:
    """The joint torques the motor can produce at joint speed q̇: (τ_min, τ_max) [N·m].

    Symmetric four-quadrant envelope (voltage |V| ≤ V_max, current
    |i| ≤ i_max, speed |ω_m| ≤ ω_limit), with ω_m = N q̇, at the motor shaft:

        τ_max(ω_m) = max(0, min(τ_limit, τ_s (1 − ω_m/ω_0)))
        τ_min(ω_m) = min(0, max(−τ_limit, −τ_s (1 + ω_m/ω_0)))

    and τ_max = 0 for ω_m ≥ ω_limit, τ_min = 0 for ω_m ≤ −ω_limit (no drive
    in the direction of motion beyond the speed limit). In the braking
    quadrants (τ ω_m < 0) the back-EMF helps the supply, so more than the
    stall torque is available up to the current limit. Zero torque
    (coasting) is always allowed. Both bounds are then taken to the joint
    by :func:`output_torque`: × N η where the bound drives the motion
    (τ q̇ ≥ 0), × N / η where it brakes it. The envelope is odd:
    τ_min(−q̇) = −τ_max(q̇). Every non-zero bound is feasible (|i| ≤ i_max,
    |V| ≤ V) and tight for |ω_m| ≤ ω_0; far beyond ω_0 braking at the
    current limit would need more than the supply voltage (not modelled).

    Args:
        motor: a :class:`DCMotor` (fields broadcast with ``qd``).
        qd: joint speed(s) [rad/s].

    Returns:
        (τ_min, τ_max), each of ``qd``'s shape and dtype [N·m].
    """
    qd = jnp.asarray(qd)
    dtype = qd.dtype if jnp.issubdtype(qd.dtype, jnp.floating) else jnp.result_type(float)
    qd = qd.astype(dtype)
    cast = lambda x: jnp.asarray(x, dtype)
    ts, w0, lim = cast(motor.stall_torque), cast(motor.no_load_speed), cast(motor.torque_limit)
    wlim = cast(motor.speed_limit)
    wm = cast(motor.gear_ratio) * qd
    zero = jnp.zeros_like(wm)
    hi = jnp.maximum(zero, jnp.minimum(lim, ts * (1.0 - wm / w0)))
    lo = jnp.minimum(zero, jnp.maximum(-lim, -ts * (1.0 + wm / w0)))
    hi = jnp.where(wm >= wlim, zero, hi)
    lo = jnp.where(wm <= -wlim, zero, lo)
    return output_torque(motor, lo, qd), output_torque(motor, hi, qd)


def clip_to_motor_envelope(motor: DCMotor, tau: Array, qd: Array) -> Array:
    """Clip a requested joint torque to the motor's envelope at the current speed.

        τ_applied = clip(τ, τ_min(q̇), τ_max(q̇))   (see :func:`torque_limits`)

    Args:
        motor: a :class:`DCMotor` (scalar fields, or shape ``(n,)`` per joint).
        tau: requested joint torque(s) [N·m], shape ``(n,)``.
        qd: joint speed(s) [rad/s], shape ``(n,)``.

    Returns:
        The applied torque, shape and dtype of ``tau``.
    """
    tau = jnp.asarray(tau)
    lo, hi = torque_limits(motor, jnp.asarray(qd, tau.dtype))
    return jnp.clip(tau, lo, hi).astype(tau.dtype)


class OperatingPoint(NamedTuple):
    """Motor quantities for a joint torque τ at joint speed q̇ (each of their shape).

    Attributes:
        motor_torque: τ_m = τ / (N η) motoring, η τ / N back-driven (:func:`motor_torque`) [N·m].
        motor_speed: ω_m = N q̇ [rad/s].
        current: i = τ_m / k_t [A].
        voltage: V = R i + k_t ω_m [V].
        mechanical_power: P_out = τ q̇ at the joint [W].
        electrical_power: P_in = V i = R i² + k_t ω_m i [W].
        motor_power: P_m = τ_m ω_m at the motor shaft [W].
    """

    motor_torque: Array
    motor_speed: Array
    current: Array
    voltage: Array
    mechanical_power: Array
    electrical_power: Array
    motor_power: Array


def operating_point(motor: DCMotor, tau: Array, qd: Array) -> OperatingPoint:
    """Current, voltage and power for joint torque τ at joint speed q̇.

        τ_m = motor_torque(τ, q̇),  ω_m = N q̇,  i = τ_m/k_t,  V = R i + k_t ω_m,
        P_out = τ q̇,   P_m = τ_m ω_m,   P_in = V i = R i² + P_m

    Copper loss P_in − P_m = R i² ≥ 0 and gear loss P_m − P_out ≥ 0 in every
    quadrant ((1 − η) P_m motoring, (1 − η) |P_out| back-driven).
    """
    tau = jnp.asarray(tau)
    if not jnp.issubdtype(tau.dtype, jnp.floating):
        tau = tau.astype(jnp.result_type(float))
    qd = jnp.asarray(qd, tau.dtype)
    tm = motor_torque(motor, tau, qd)
    wm = motor.gear_ratio * qd
    i = tm / motor.torque_constant
    v = resistance(motor) * i + motor.torque_constant * wm
    return OperatingPoint(tm, wm, i, v, tau * qd, v * i, tm * wm)


# ---------------------------------------------------------------- reflected inertia


class WithRotor(NamedTuple):
    """Params of a system from :func:`with_rotor_inertia`.

    Attributes:
        base: the base system's params.
        motor: a :class:`DCMotor` (its ``rotor_inertia`` and ``gear_ratio``
            are used; fields scalar or shape ``(n,)``).
    """

    base: PyTree
    motor: DCMotor


@dataclasses.dataclass(frozen=True)
class _RotorKineticEnergy:
    base: object

    def __call__(self, params, q, qd):
        return self.base(base_params(params), q, qd) + rotor_kinetic_energy(params.motor, qd)


def rotor_kinetic_energy(rotor, qd: Array) -> Array:
    """Kinetic energy of the rotors, T_m = ½ Σ_i I_m,i (N_i q̇_i)² [J].

    ``rotor`` is anything with ``rotor_inertia`` and ``gear_ratio`` fields
    (a :class:`DCMotor`), scalar or shape ``(n,)``; ``qd`` shape ``(n,)``.
    """
    wm = rotor.gear_ratio * qd
    return 0.5 * jnp.sum(rotor.rotor_inertia * wm**2)


def with_rotor_inertia(system: System) -> System:
    """The system with each joint's motor rotor added to its kinetic energy.

        T'(q, q̇) = T(q, q̇) + ½ Σ_i I_m,i (N_i q̇_i)²,   V' = V,   Q_nc' = Q_nc

    The rotor spins at ω_m = N q̇ (motor speed N times joint speed), so M, C,
    G derived from T' give M' = M + diag(I_m N²) and C, G unchanged. The
    rotor's angular velocity is taken relative to its carrier (the rotor's
    share of the carrier link's motion, i.e. the off-diagonal I_m N coupling
    of Spong's model, is neglected: exact for a ground-mounted motor, the
    usual approximation for N ≫ 1; the rotor's mass belongs to the link).

    The new system's params are a :class:`WithRotor` ``(base, motor)`` with
    ``motor`` a :class:`DCMotor` (fields scalar or shape ``(n,)``), e.g.::

        sys_m = rbx.actuation.with_rotor_inertia(pendulum.system)
        params = rbx.actuation.WithRotor(base=pendulum.Params(...), motor=rbx.actuation.ak80_6())

    Calling it twice on the same system gives equal (hash-equal) systems,
    so jitted rollouts are not recompiled.
    """
    if system.configuration_space is not None:
        raise ValueError(
            f"with_rotor_inertia: {system.name!r} has a configuration manifold (a floating "
            "base); the rotor term ½ Σ I_m (N q̇)² is written for joint coordinates only"
        )
    gf = None if system.generalized_force is None else on_base(system.generalized_force)
    return System(
        kinetic_energy=_RotorKineticEnergy(system.kinetic_energy),
        potential_energy=on_base(system.potential_energy),
        n_q=system.n_q,
        coordinate_names=system.coordinate_names,
        generalized_force=gf,
        name=f"{system.name}+rotor",
    )


def reflected_inertia(motor: DCMotor):
    """Rotor inertia seen at the joint, I_m N² [kg·m²]."""
    return motor.rotor_inertia * motor.gear_ratio**2
