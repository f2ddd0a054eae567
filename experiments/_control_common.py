"""``[motor]`` tables shared by the control experiments: which actuator, which gear."""

from __future__ import annotations

import dataclasses
import math

import rbx
from rbx.run import ConfigError, option


@dataclasses.dataclass(frozen=True)
class MotorConfig:
    """A DC motor and gearbox (motor-shaft values; see :class:`rbx.actuation.DCMotor`).

    ``kind = "ak80_6"`` uses the published T-Motor AK80-6 (``rbx.actuation.ak80_6``) behind
    ``gear_ratio``; ``"electrical"`` builds the line from k_t, R and V;
    ``"line"`` from stall torque and no-load speed.
    """

    kind: str = option("ak80_6", choices=("ak80_6", "electrical", "line"), doc="motor model")
    label: str = option("", doc="legend label (default from kind and gear)")
    gear_ratio: float = option(6.0, gt=0, doc="N, motor turns per joint turn")
    efficiency: float = option(1.0, gt=0, le=1, doc="gear η (ignored for ak80_6)")
    torque_constant: float = option(0.05, gt=0, doc="k_t [N·m/A] (electrical, line)")
    resistance: float = option(1.0, gt=0, doc="R [Ω] (electrical)")
    voltage: float = option(24.0, gt=0, doc="V [V] (electrical)")
    current_limit: float = option(
        math.inf, gt=0, allow_inf=True, doc="peak current [A] (electrical); inf: none"
    )
    stall_torque: float = option(1.0, gt=0, doc="τ_s at the motor [N·m] (line)")
    no_load_speed: float = option(100.0, gt=0, doc="ω_0 at the motor [rad/s] (line)")
    torque_limit: float = option(
        math.inf, gt=0, allow_inf=True, doc="peak motor torque [N·m] (line); inf: none"
    )
    rotor_inertia: float = option(0.0, ge=0, doc="I_m [kg·m²] (electrical, line)")
    speed_limit: float = option(
        math.inf,
        gt=0,
        allow_inf=True,
        doc="motor speed limit [rad/s] (electrical, line); inf: none",
    )

    def build(self) -> rbx.actuation.DCMotor:
        if self.kind == "ak80_6":
            return rbx.actuation.ak80_6(gear_ratio=self.gear_ratio)
        if self.kind == "electrical":
            return rbx.actuation.dc_motor_from_electrical(
                torque_constant=self.torque_constant,
                resistance=self.resistance,
                voltage=self.voltage,
                gear_ratio=self.gear_ratio,
                efficiency=self.efficiency,
                rotor_inertia=self.rotor_inertia,
                current_limit=self.current_limit,
                speed_limit=self.speed_limit,
            )
        return rbx.actuation.DCMotor(
            stall_torque=self.stall_torque,
            no_load_speed=self.no_load_speed,
            torque_constant=self.torque_constant,
            gear_ratio=self.gear_ratio,
            efficiency=self.efficiency,
            rotor_inertia=self.rotor_inertia,
            torque_limit=self.torque_limit,
            speed_limit=self.speed_limit,
        )

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        base = {"ak80_6": "AK80-6 motor", "electrical": "DC motor", "line": "motor"}[self.kind]
        return f"{base}, N = {self.gear_ratio:g}"


def require_kind(system_cfg, kind: str, experiment: str):
    """Raise ConfigError naming system.kind unless it is ``kind``."""
    if system_cfg.kind != kind:
        raise ConfigError(f"system.kind = {system_cfg.kind!r}: {experiment} needs {kind!r}")


def stack_motors(motors):
    """Stack DCMotors into one DCMotor whose fields have a leading axis (for vmap)."""
    import jax
    import jax.numpy as jnp

    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, float) for x in xs]), *motors)


def unlimited(motor: rbx.actuation.DCMotor) -> rbx.actuation.DCMotor:
    """The same gear and rotor (same reflected inertia) without any torque or speed limit."""
    import numpy as np

    def inf(x):
        return np.full(np.shape(x), np.inf)

    return motor.replace(
        stall_torque=inf(motor.stall_torque),
        no_load_speed=inf(motor.no_load_speed),
        torque_limit=inf(motor.torque_limit),
        speed_limit=inf(motor.speed_limit),
    )


def dwell_success(t, inside, dwell):
    """Swing-up success: inside the upright box at every sample of the final ``dwell`` seconds.

        success ⇔ inside(t_k) for all k with t_k ≥ t_end − dwell

    Args:
        t: sample times (S,) [s]; inside: (S,) booleans; dwell: ≥ 0 [s]
            (0: the last sample only).
    """
    import jax.numpy as jnp

    t = jnp.asarray(t)
    final = t >= t[-1] - dwell - 1e-9 * jnp.maximum(1.0, jnp.abs(t[-1]))
    return jnp.all(inside | ~final)


def swing_up_rollout(
    system, params, motor, *, torque_limit, gain, Q, R, dt, steps, tol_angle, tol_velocity, dwell
):
    """Energy shaping + LQR swing-up of a pendulum from rest at the bottom (vmappable).

    ``system`` is ``rbx.actuation.with_rotor_inertia(pendulum.system)`` and ``params`` the
    ``rbx.actuation.WithRotor(pendulum params, motor)``; the command is clipped to
    ± torque_limit and then to the motor's torque-speed envelope. The upright box is
    |wrap(θ − π)| < tol_angle and |θ̇| < tol_velocity. Returns a dict of arrays: the
    trajectory, ``inside`` (in the box, per sample), ``t_up`` (the first time after
    which the state stays in the box to the end; inf if the last sample is outside),
    ``success`` (:func:`dwell_success`: in the box for the final ``dwell`` seconds)
    and whether the LQR region holds the state at each sample.
    """
    import jax.numpy as jnp

    up = jnp.array([math.pi])
    ctrl, design = rbx.control.swing_up_controller(
        system, params, torque_limit=torque_limit, gain=gain, Q=Q, R=R, q_target=up
    )
    ctrl = rbx.control.motor_limited(ctrl, motor)
    tr = rbx.simulate(
        system, params, jnp.zeros(1), jnp.zeros(1), dt=dt, steps=steps, controller=ctrl
    )
    err = rbx.core.wrap_angle(tr.q[:, 0] - math.pi)
    near = (jnp.abs(err) < tol_angle) & (jnp.abs(tr.qd[:, 0]) < tol_velocity)
    idx = jnp.arange(near.size)
    last_out = jnp.max(jnp.where(~near, idx, -1))
    stays = last_out + 1 < near.size
    t_up = jnp.where(stays, tr.t[jnp.minimum(last_out + 1, near.size - 1)], jnp.inf)
    level = rbx.control.lqr_region_level(design, torque_limit)
    inside_lqr = jax_vmap_region(design.P, up, tr.q, tr.qd) < level
    energy = jax_vmap_energy(system, params, tr.q, tr.qd)
    return dict(
        t=tr.t,
        q=tr.q[:, 0],
        qd=tr.qd[:, 0],
        tau=tr.tau[:, 0],
        inside=near,
        t_up=t_up,
        success=dwell_success(tr.t, near, dwell),
        lqr=inside_lqr,
        energy=energy,
        K=design.K,
        P=design.P,
        level=level,
    )


def jax_vmap_region(P, up, q, qd):
    import jax

    return jax.vmap(lambda a, b: rbx.control.region_value(P, up, rbx.State(a, b)))(q, qd)


def jax_vmap_energy(system, params, q, qd):
    import jax

    return jax.vmap(lambda a, b: rbx.total_energy(system, params, a, b))(q, qd)
