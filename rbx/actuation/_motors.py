"""DC motors behind gearboxes: torque-speed envelopes, saturation, reflected inertia.

A brushed (or field-oriented brushless) DC motor driven by a voltage-limited,
current-limited amplifier obeys, at the motor shaft,

    V = R i + k_t ω_m,   τ_m = k_t i      (k_v = k_t in SI units, thermal-free)

so at full supply voltage the torque falls linearly with speed,

    τ_m(ω_m) = τ_s (1 − ω_m / ω_0),   τ_s = k_t V / R,   ω_0 = V / k_t,

the *torque-speed line* from the stall torque τ_s to the no-load speed ω_0.
A gearbox of ratio N (motor turns per output turn) and efficiency η maps the
motor to the joint (backlash-free, the same η in every quadrant):

    τ = N η τ_m,   q̇ = ω_m / N,   ω_m = N q̇.

So at the output the stall torque scales by N·η and the no-load speed by 1/N.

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

from ..core._system import System, params_dataclass
from ..core._types import Array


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


# Published figures of the T-Motor AK80-6 (DFKI torque_limited_simple_pendulum,
# docs/reference.md, "Physical Parameters of the Actuator" / "Motor Constants";
# see also data/dfki_pendulum/README.md): 24 V supply, peak current 24 A,
# k_t = 0.091 N·m/A, peak motor torque 2.184 N·m, peak output torque 12 N·m,
# gear 6:1, phase-to-phase resistance 0.170 Ω, "max. velocity at 24 V" at the
# motor 251.2 rad/s (2400 rpm), max. output velocity 38.2 rad/s, rotor inertia
# 6.0719e-5 kg·m².
_AK80_6 = dict(
    voltage=24.0,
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

    Values (sources: the DFKI torque_limited_simple_pendulum documentation,
    ``docs/reference.md``, and ``data/dfki_pendulum/README.md``):

    - no-load speed ω_0 = 251.2 rad/s at the motor (published "max. velocity
      at 24 V", 2400 rpm; 41.9 rad/s at the 6:1 output);
    - stall torque τ_s = k_t V / R = 0.091 · 24 / 0.170 = 12.85 N·m at the
      motor (the voltage line; never reached because of the current limit);
    - torque limit k_t · 24 A = 2.184 N·m at the motor (published peak);
    - efficiency η = 12 / (6 · 2.184) = 0.916, the ratio of the published
      peak output torque (12 N·m) to N times the peak motor torque
      (an assumption: the data sheet gives no efficiency);
    - speed limit 38.2 rad/s at the output (published), i.e. 229.2 rad/s at
      the motor for the stock 6:1 gear; kept at the motor side when re-geared;
    - rotor inertia I_m = 6.0719e-5 kg·m².

    Args:
        gear_ratio: N; 6 is the product, other values model the same motor
            behind another gearbox (same η).
    """
    d = _AK80_6
    peak_motor = d["torque_constant"] * d["peak_current"]
    return DCMotor(
        stall_torque=d["torque_constant"] * d["voltage"] / d["resistance"],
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


def output_stall_torque(motor: DCMotor):
    """Stall torque at the joint, N η τ_s [N·m]."""
    return motor.gear_ratio * motor.efficiency * motor.stall_torque


def output_no_load_speed(motor: DCMotor):
    """No-load speed at the joint, ω_0 / N [rad/s]."""
    return motor.no_load_speed / motor.gear_ratio


def output_torque_limit(motor: DCMotor):
    """Peak (current-limited) torque at the joint, N η τ_limit [N·m]."""
    return motor.gear_ratio * motor.efficiency * motor.torque_limit


def output_speed_limit(motor: DCMotor):
    """Speed limit at the joint, ω_limit / N [rad/s]."""
    return motor.speed_limit / motor.gear_ratio


def torque_speed_line(motor: DCMotor, qd: Array) -> Array:
    """The full-voltage torque-speed line at the joint, τ(q̇) = N η τ_s (1 − N q̇ / ω_0) [N·m].

    ``qd``: joint speed [rad/s], any shape. No current or speed limit applied.
    """
    qd = jnp.asarray(qd)
    wm = motor.gear_ratio * qd
    return output_stall_torque(motor) * (1.0 - wm / motor.no_load_speed)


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
    (coasting) is always allowed. Both bounds are then scaled to the joint
    by N η. The envelope is odd: τ_min(−q̇) = −τ_max(q̇).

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
    scale = cast(motor.gear_ratio) * cast(motor.efficiency)
    return scale * lo, scale * hi


def saturate(motor: DCMotor, tau: Array, qd: Array) -> Array:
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
        motor_torque: τ_m = τ / (N η) [N·m].
        motor_speed: ω_m = N q̇ [rad/s].
        current: i = τ_m / k_t [A].
        voltage: V = R i + k_t ω_m [V].
        mechanical_power: P_out = τ q̇ at the joint [W].
        electrical_power: P_in = V i = R i² + k_t ω_m i [W].
    """

    motor_torque: Array
    motor_speed: Array
    current: Array
    voltage: Array
    mechanical_power: Array
    electrical_power: Array


def operating_point(motor: DCMotor, tau: Array, qd: Array) -> OperatingPoint:
    """Current, voltage and power for joint torque τ at joint speed q̇.

        τ_m = τ/(N η),  ω_m = N q̇,  i = τ_m/k_t,  V = R i + k_t ω_m,
        P_out = τ q̇,   P_in = V i = R i² + τ_m ω_m

    (P_in − P_out = R i² + (1 − η) τ_m ω_m: copper and gear losses.)
    """
    tau = jnp.asarray(tau)
    qd = jnp.asarray(qd, tau.dtype)
    tm = tau / (motor.gear_ratio * motor.efficiency)
    wm = motor.gear_ratio * qd
    i = tm / motor.torque_constant
    v = resistance(motor) * i + motor.torque_constant * wm
    return OperatingPoint(tm, wm, i, v, tau * qd, v * i)


# ---------------------------------------------------------------- reflected inertia


@dataclasses.dataclass(frozen=True)
class _RotorKineticEnergy:
    base: object

    def __call__(self, params, q, qd):
        base_params, rotor = params
        return self.base(base_params, q, qd) + rotor_kinetic_energy(rotor, qd)


@dataclasses.dataclass(frozen=True)
class _OnBase:
    """Call ``fn`` with the base params of a ``(base_params, extra)`` pair."""

    fn: object

    def __call__(self, params, *args):
        return self.fn(params[0], *args)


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

    The new system's params are the pair ``(base_params, rotor)`` with
    ``rotor`` a :class:`DCMotor` (fields scalar or shape ``(n,)``), e.g.::

        sys_m = rbx.actuation.with_rotor_inertia(pendulum.system)
        params = (pendulum.Params(...), rbx.actuation.ak80_6())

    Calling it twice on the same system gives equal (hash-equal) systems,
    so jitted rollouts are not recompiled.
    """
    gf = None if system.generalized_force is None else _OnBase(system.generalized_force)
    return System(
        kinetic_energy=_RotorKineticEnergy(system.kinetic_energy),
        potential_energy=_OnBase(system.potential_energy),
        n_q=system.n_q,
        coordinate_names=system.coordinate_names,
        generalized_force=gf,
        name=f"{system.name}+rotor",
    )


def reflected_inertia(motor: DCMotor):
    """Rotor inertia seen at the joint, I_m N² [kg·m²]."""
    return motor.rotor_inertia * motor.gear_ratio**2


__all__ = [
    "DCMotor",
    "OperatingPoint",
    "ak80_6",
    "dc_motor_from_electrical",
    "operating_point",
    "output_no_load_speed",
    "output_speed_limit",
    "output_stall_torque",
    "output_torque_limit",
    "reflected_inertia",
    "resistance",
    "rotor_kinetic_energy",
    "saturate",
    "torque_limits",
    "torque_speed_line",
    "voltage",
    "with_rotor_inertia",
]
