"""Every system gets the structural checks of ``test_structure.py`` (the shared per-system fixture).

A *case* is a name, a :class:`rbx.System`, its params and a sampler of random
states. Cases come from two places:

1. **Discovery**: every module of :mod:`rbx.systems` that defines both
   ``system`` and ``Params`` (the kinematics-only modules ``rrp_leg`` and
   ``slider_crank`` have no ``system`` and are skipped). Its params are
   ``Params()`` with the overrides of ``DISCOVERED_PARAMS`` (so friction and
   damping terms are exercised), states are drawn by :func:`revolute_states`.
   A new module in ``rbx.systems`` gets the checks with no edit here.
2. **Registration**: :func:`register` adds any other system (user-defined
   energies, combinators, robots built from URDF, chains with n > 6 that take
   the generic engine path). To add one, append a call at the end of this file::

       register(
           "my_robot",                      # test id
           my_robot.system,                 # an rbx.System
           my_robot.Params(...),            # its params pytree
           sample=revolute_states,          # optional: (key, n_q, count) -> (q, q̇, τ)
           tol=1.0,                         # optional: multiplies every tolerance
       )

   (many cases can live in a module beside this file whose ``register_cases(register)``
   is called at the end of this file). Use a sampler that keeps prismatic
   coordinates in their range, e.g. ``box_states(lo, hi)``.

``pytest_generate_tests`` parametrizes every test that takes a ``case``
argument over all cases (as jaxlie's ``@general_group_test`` does for Lie
groups).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import rbx
import rbx.systems


@dataclasses.dataclass(frozen=True)
class SystemCase:
    """One system under test: ``sample(key, n_q, count) -> (q, qd, tau)``, q ``(count, n_q)``,
    q̇ and τ ``(count, n_v)`` (n_v = n_q unless q lives on a manifold)."""

    name: str
    system: rbx.System
    params: Any
    sample: Callable
    tol: float = 1.0

    def states(self, count: int, *, seed: int = 0, dtype=jnp.float64):
        q, qd, tau = self.sample(jax.random.key(seed), self.system.n_q, count)
        return tuple(jnp.asarray(a, dtype) for a in (q, qd, tau))


CASES: list[SystemCase] = []


def revolute_states(key, n_q: int, count: int):
    """q uniform in [−π, π], q̇ ~ N(0, 2²), τ ~ N(0, 3²) (SI units)."""
    k1, k2, k3 = jax.random.split(key, 3)
    q = jax.random.uniform(k1, (count, n_q), minval=-np.pi, maxval=np.pi)
    return q, 2.0 * jax.random.normal(k2, (count, n_q)), 3.0 * jax.random.normal(k3, (count, n_q))


def box_states(lo, hi, *, speed: float = 2.0, torque: float = 3.0):
    """A sampler with q uniform in the box [lo, hi] (per coordinate), q̇ ~ N(0, speed²)."""

    def sample(key, n_q, count):
        k1, k2, k3 = jax.random.split(key, 3)
        lo_, hi_ = (jnp.broadcast_to(jnp.asarray(b, float), (n_q,)) for b in (lo, hi))
        q = lo_ + (hi_ - lo_) * jax.random.uniform(k1, (count, n_q))
        qd = speed * jax.random.normal(k2, (count, n_q))
        return q, qd, torque * jax.random.normal(k3, (count, n_q))

    return sample


def register(name, system, params, *, sample=revolute_states, tol=1.0) -> SystemCase:
    """Add a system to every structural check; returns the case."""
    if any(c.name == name for c in CASES):
        raise ValueError(f"a system case named {name!r} is already registered")
    case = SystemCase(name, system, params, sample, tol)
    CASES.append(case)
    return case


# ---------------------------------------------------------------- discovery

DISCOVERED_PARAMS: dict[str, dict] = {
    "pendulum": dict(
        mass=0.7,
        length=0.3,
        inertia=0.11,
        damping=0.05,
        coulomb_friction=0.1,
        coulomb_velocity_scale=0.05,
        torque_offset=0.02,
    ),
    "planar_2r": dict(l1=0.7, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35, damping=(0.2, 0.1)),
}
"""Non-default params of known shipped systems (fields a module lacks are not set)."""


def _discover():
    for info in sorted(pkgutil.iter_modules(rbx.systems.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"rbx.systems.{info.name}")
        if not (hasattr(module, "system") and hasattr(module, "Params")):
            continue
        params = module.Params()
        fields = {f.name for f in dataclasses.fields(params)}
        overrides = {k: v for k, v in DISCOVERED_PARAMS.get(info.name, {}).items() if k in fields}
        register(info.name, module.system, params.replace(**overrides))


_discover()


# ---------------------------------------------------------------- registered systems


@rbx.params_dataclass
class DoublePendulumParams:
    m1: float = 1.0
    m2: float = 0.8
    l1: float = 0.6
    l2: float = 0.5
    g: float = 9.81
    b: float = 0.1


def _dp_points(p, q):  # point masses, θ from straight down
    x1, y1 = p.l1 * jnp.sin(q[0]), -p.l1 * jnp.cos(q[0])
    return (x1, y1), (x1 + p.l2 * jnp.sin(q[1]), y1 - p.l2 * jnp.cos(q[1]))


def _dp_T(p, q, qd):
    (v1x, v1y), (v2x, v2y) = jax.jvp(lambda q: _dp_points(p, q), (q,), (qd,))[1]
    return 0.5 * p.m1 * (v1x**2 + v1y**2) + 0.5 * p.m2 * (v2x**2 + v2y**2)


def _dp_V(p, q):
    (_, y1), (_, y2) = _dp_points(p, q)
    return p.g * (p.m1 * y1 + p.m2 * y2)


register(
    "double_pendulum",
    rbx.System(_dp_T, _dp_V, n_q=2, generalized_force=lambda p, q, qd: -p.b * qd),
    DoublePendulumParams(),
)


@rbx.params_dataclass
class CartPoleParams:
    mc: float = 1.0
    mp: float = 0.3
    l: float = 0.5  # noqa: E741
    g: float = 9.81


def _cart_pole_T(p, q, qd):
    vx = qd[0] + p.l * jnp.cos(q[1]) * qd[1]
    vy = p.l * jnp.sin(q[1]) * qd[1]
    return 0.5 * p.mc * qd[0] ** 2 + 0.5 * p.mp * (vx**2 + vy**2)


register(
    "cart_pole",
    rbx.System(
        _cart_pole_T,
        lambda p, q: -p.mp * p.g * p.l * jnp.cos(q[1]),
        n_q=2,
        coordinate_names=("x", "theta"),
    ),
    CartPoleParams(),
    sample=box_states([-2.0, -np.pi], [2.0, np.pi]),
)


def _planar_chain(n: int):
    """n point masses on massless links, absolute angles from straight down: coupled, C ≠ 0."""

    def points(p, q):
        x = jnp.cumsum(p["l"] * jnp.sin(q))
        y = -jnp.cumsum(p["l"] * jnp.cos(q))
        return x, y

    def T(p, q, qd):
        vx, vy = jax.jvp(lambda q_: points(p, q_), (q,), (qd,))[1]
        return 0.5 * jnp.sum(p["m"] * (vx**2 + vy**2))

    def V(p, q):
        return p["g"] * jnp.sum(p["m"] * points(p, q)[1])

    params = {"m": jnp.linspace(1.0, 0.3, n), "l": jnp.linspace(0.5, 0.2, n), "g": 9.81}
    return rbx.System(T, V, n_q=n, name=f"planar_chain_{n}"), params


register("planar_chain_8", *_planar_chain(8), tol=10.0)


def _arm_with_actuators():
    from rbx.systems import planar_2r

    system = rbx.actuation.with_friction(rbx.actuation.with_rotor_inertia(planar_2r.system))
    motor = rbx.actuation.DCMotor(
        rotor_inertia=jnp.array([2e-4, 5e-5]), gear_ratio=jnp.array([30.0, 20.0])
    )
    friction = rbx.actuation.FrictionParams(
        viscous=jnp.array([0.1, 0.05]), coulomb=jnp.array([0.2, 0.1]), velocity_scale=0.05
    )
    params = rbx.actuation.WithFriction(
        rbx.actuation.WithRotor(planar_2r.Params(damping=(0.1, 0.1)), motor), friction
    )
    return system, params


register("planar_2r_rotor_friction", *_arm_with_actuators())


def pytest_generate_tests(metafunc):
    if "case" in metafunc.fixturenames:
        metafunc.parametrize("case", CASES, ids=[c.name for c in CASES])


def _register_robots():
    """Shipped URDF robots (rbx.robots): link-twist energies on the generic engine path."""
    import pathlib

    import rbx.robots

    data = pathlib.Path(__file__).resolve().parents[2] / "data" / "robots"
    # robot.system's M is the composite-rigid-body one (System.mass_matrix), so Ṁ and C
    # differentiate it once; FD and ID take the recursive routes, h and E the energies:
    # the identities below tie the routes together.
    for name, path in [
        ("urdf_double_pendulum", data / "double_pendulum" / "double_pendulum_simple.urdf"),
        ("urdf_ur5", data / "ur5" / "ur5_robot.urdf"),
        ("urdf_panda", data / "panda" / "panda.urdf"),  # 7 joints + two fingers (mimic)
    ]:
        robot = rbx.robots.load_urdf(path)
        lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
        hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
        register(name, robot.system, robot.params, sample=box_states(lo, hi), tol=10.0)
    solo = rbx.robots.load_urdf(data / "solo12" / "solo12.urdf", floating_base=True)
    register("urdf_solo12_floating", solo.system, solo.params, sample=floating_states(solo))


def floating_states(robot, *, speed: float = 2.0, torque: float = 3.0):
    """A sampler for a floating-base robot: q = rbx.robots.random_configuration (base in
    the unit cube, uniform orientation, joints within limits), v and τ of size n_v."""

    def sample(key, n_q, count):
        k1, k2, k3 = jax.random.split(key, 3)
        keys = jax.random.split(k1, count)
        q = jax.vmap(lambda k: rbx.robots.random_configuration(robot, k))(keys)
        qd = speed * jax.random.normal(k2, (count, robot.n_v))
        return q, qd, torque * jax.random.normal(k3, (count, robot.n_v))

    return sample


_register_robots()


def _register_contact():
    """A ball (1 kg, r = 0.1 m) on a floating base with its compliant contact against the
    plane z = 0 (rbx.contact), its centre within 5 mm of touching: half the states press
    in, and the identities hold with the contact force in Q_nc."""
    import rbx.contact as rc
    import rbx.robots

    m, r = 1.0, 0.1
    i = 0.4 * m * r * r
    urdf = (
        f'<robot name="ball"><link name="ball"><inertial><mass value="{m}"/><inertia ixx="{i}" '
        f'ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial></link></robot>'
    )
    robot = rbx.robots.load_urdf(urdf, floating_base=True)
    contacts = rc.robot_contacts(robot, [rc.Sphere("ball", r)])
    material = dict(stiffness=1e5, damping=0.4, friction=0.5, slip_speed=0.05)
    params = rc.WithContact(robot.params, rc.contact_params(contacts, **material))

    def sample(key, n_q, count):
        q, qd, tau = floating_states(robot)(key, n_q, count)
        z = r + 0.005 * jax.random.uniform(jax.random.fold_in(key, 1), (count,), minval=-1.0)
        return q.at[:, 2].set(z), qd, tau

    register(
        "ball_contact_floating", rc.with_contact(robot.system, contacts), params, sample=sample
    )


_register_contact()
