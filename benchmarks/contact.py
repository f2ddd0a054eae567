"""Contact: Solo-12 with four foot spheres, rbx against MuJoCo's C ``rollout``.

    .venv/bin/python benchmarks/contact.py [--batch 4096] [--steps 20] [--threads 2]
        [--stable-steps]

One run, float64, both at RK4 with h = 0.2 ms, the joints holding a crouch by a PD law
(rbx: τ = −k_p (q − q₀) − k_d q̇; MuJoCo: the same as joint springs and dampers), the
robot standing on the ground (the state after 1 s of ``configs/solo12_stand.toml``):

- first call and steady state of ``rbx.simulate`` of 1,000 steps (one robot, eager, the
  path a user gets by default), and of the same rollout under ``jax.jit``;
- a batch: ``jax.jit(jax.vmap(rbx.simulate_final))`` over ``--batch`` robots (states
  perturbed by 1 mm / 0.01 rad), simulation steps/s, against MuJoCo's
  ``mujoco.rollout.rollout`` over the same number of robots and steps with ``--threads``
  ``MjData`` (its thread pool), on the URDF (meshes removed, a free joint on the base, a
  sphere geom of the same radius on each foot, a ground plane).

With ``--stable-steps`` it first measures the largest stable step of the two shipped
contact configs instead: ``configs/solo12_stand.toml`` for 1 s and the solved throw of
``configs/contact_throw.toml`` (1 s, one bounce) at a range of steps h. A step counts as
stable when the state stays finite, the passive energy (T + V + U_contact minus the PD
torques' work, on the stand) never grows by more than 1e-3 of its start between
samples, and the end state is within 1 mm of the finest step's.

The two contact models differ (Hunt–Crossley with regularised Coulomb friction against
MuJoCo's soft constraints with its pyramidal cone): the ratio is a throughput at equal
robot, contact count, integrator and step, not a comparison of trajectories.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import rbx  # noqa: E402
import rbx.contact as rc  # noqa: E402
import rbx.robots as rr  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from experiments._mujoco_robot import stripped_urdf  # noqa: E402

FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
RADIUS = 0.0175
CROUCH = np.array([0.0, 0.8, -1.6, 0.0, 0.8, -1.6, 0.0, -0.8, 1.6, 0.0, -0.8, 1.6])
KP, KD, DT = 5.0, 0.1, 2e-4


def _timed(fn):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t


def rbx_scene():
    robot = rr.load_urdf(ROOT / "data/robots/solo12/solo12.urdf", floating_base=True)
    contacts = rc.robot_contacts(robot, [rc.Sphere(f, RADIUS) for f in FEET])
    system = rc.with_contact(robot.system, contacts)
    cp = rc.contact_params(contacts, stiffness=1e5, damping=2.0, friction=1.0, slip_speed=0.02)
    params = rc.WithContact(robot.params, cp)
    hold = jnp.asarray(CROUCH)

    def pd(params, state, t):
        tau = -KP * (state.q[7:] - hold) - KD * state.qd[6:]
        return jnp.concatenate([jnp.zeros(6, tau.dtype), tau])

    return robot, system, params, pd


def mujoco_scene(robot_text: str, threads: int):
    import mujoco

    root = ET.fromstring(stripped_urdf(robot_text))
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", discardvisual="true", fusestatic="false", balanceinertia="false")
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "solo.xml"
        mujoco.mj_saveLastXML(str(path), model)
        mj = ET.fromstring(path.read_text())
    ET.SubElement(mj, "option", integrator="RK4", timestep=str(DT))
    world = mj.find("worldbody")
    ET.SubElement(world, "geom", type="plane", size="5 5 0.1")
    base = world.find("body")
    base.insert(0, ET.Element("freejoint"))
    for body in mj.iter("body"):
        if body.get("name") in FEET:
            ET.SubElement(body, "geom", type="sphere", size=str(RADIUS))
    for i, joint in enumerate(j for j in mj.iter("joint") if j.get("type") != "free"):
        joint.set("stiffness", str(KP))
        joint.set("damping", str(KD))
        joint.set("springref", str(CROUCH[i]))
    model = mujoco.MjModel.from_xml_string(ET.tostring(mj, encoding="unicode"))
    return model, [mujoco.MjData(model) for _ in range(threads)]


def stable_steps():
    """The largest stable step of the shipped stand and throw configs (module docstring)."""
    import tomllib

    from experiments import contact_stand, contact_throw
    from rbx.run import from_dict

    def config(module, name, **changes):
        raw = tomllib.loads((ROOT / "configs" / name).read_text())
        for key in ("experiment", "seed", "precision"):
            raw.pop(key, None)
        return from_dict(module.Config, {**raw, **changes})

    print("stand (configs/solo12_stand.toml, 1 s):")
    ref = None
    for h in (1e-4, 2e-4, 5e-4, 1e-3, 2e-3):
        r = contact_stand.compute(
            config(contact_stand, "solo12_stand.toml", dt=h, duration=1.0, save_every=1)
        )
        a = r.arrays
        finite = bool(np.all(np.isfinite(a["v"])))
        passive = a["energy"] - a["pd_work"]
        growth = float(np.max(np.diff(passive)) / passive[0]) if finite else float("nan")
        end = a["q"][-1, :3]
        ref = end if ref is None else ref
        gap = float(np.max(np.abs(end - ref))) if finite else float("nan")
        ok = finite and growth <= 1e-3 and gap <= 1e-3
        print(
            f"  h = {h:g} s: finite {finite}, passive-energy growth {growth:.1e} E0, "
            f"end base position vs h = 1e-4: {gap:.1e} m -> {'stable' if ok else 'NOT stable'}"
        )

    cfg = config(contact_throw, "contact_throw.toml")
    throw = jnp.array([1.8063333427364106, 1.1775270168369343])  # the shipped solution
    robot = rr.load_urdf(contact_throw._ball_urdf(cfg.mass, cfg.radius), floating_base=True)
    contacts = rc.robot_contacts(robot, [rc.Sphere("ball", cfg.radius)])
    system = rc.with_contact(robot.system, contacts)
    cp = rc.contact_params(
        contacts,
        stiffness=cfg.stiffness,
        damping=cfg.damping,
        friction=cfg.friction,
        slip_speed=cfg.slip_speed,
    )
    params = rc.WithContact(robot.params, cp)
    q0 = jnp.array([0.0, 0.0, cfg.height, 0.0, 0.0, 0.0, 1.0])
    v0 = jnp.array([throw[0], 0.0, throw[1], 0.0, cfg.spin, 0.0])
    print("throw (configs/contact_throw.toml's solution, 1 s):")
    ref = None
    for h in (5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3):
        n = int(round(cfg.duration / h))
        tr = rbx.simulate(system, params, q0, v0, dt=h, steps=n)
        z = np.asarray(tr.q[:, 2])
        finite = bool(np.all(np.isfinite(np.asarray(tr.qd))))
        touching = z < cfg.radius
        bounces = int(np.sum(touching[1:] & ~touching[:-1]))
        end = np.asarray(tr.q[-1, :3])
        ref = end if ref is None else ref
        gap = float(np.max(np.abs(end - ref))) if finite else float("nan")
        ok = finite and bounces == 1 and gap <= 1e-3
        print(
            f"  h = {h:g} s: finite {finite}, {bounces} bounce(s), end vs h = 5e-5: "
            f"{gap:.1e} m -> {'stable' if ok else 'NOT stable'}"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--stable-steps", action="store_true", help="the step-size sweep only")
    args = ap.parse_args()
    print(f"jax {jax.__version__}, rbx {rbx.__version__}, float64, h = {DT} s, RK4")
    if args.stable_steps:
        stable_steps()
        return

    robot, system, params, pd = rbx_scene()
    q0 = np.r_[0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 1.0, CROUCH]
    v0 = np.zeros(18)
    kw = dict(dt=DT, controller=pd, method="rk4")
    settle = rbx.simulate(system, params, q0, v0, steps=5000, save_every=5000, **kw)
    qs, vs = np.asarray(settle.q[-1]), np.asarray(settle.qd[-1])
    print(f"standing state: base height {qs[2]:.4f} m (after 1 s from 0.25 m)")

    eager = lambda: rbx.simulate(system, params, qs, vs, steps=1000, **kw).q  # noqa: E731
    _, first = _timed(eager)
    _, second = _timed(eager)
    print(
        f"eager rbx.simulate, 1,000 steps: first call {first:.2f} s, repeated {second:.3f} s "
        f"({1000 / second:,.0f} steps/s)"
    )
    jitted = jax.jit(lambda q, v: rbx.simulate(system, params, q, v, steps=1000, **kw).q)
    _, first = _timed(lambda: jitted(qs, vs))
    _, second = _timed(lambda: jitted(qs, vs))
    print(
        f"jit rbx.simulate, 1,000 steps: first call {first:.2f} s, repeated {second:.3f} s "
        f"({1000 / second:,.0f} steps/s)"
    )

    B, N = args.batch, args.steps
    rng = np.random.default_rng(0)
    Q = np.tile(qs, (B, 1))
    Q[:, :3] += 1e-3 * rng.standard_normal((B, 3))
    Q[:, 7:] += 1e-2 * rng.standard_normal((B, 12))
    V = np.tile(vs, (B, 1))
    batched = jax.jit(
        jax.vmap(lambda q, v: rbx.sim.simulate_final(system, params, q, v, steps=N, **kw).q)
    )
    _, first = _timed(lambda: batched(Q, V))
    second = min(_timed(lambda: batched(Q, V))[1] for _ in range(3))
    rbx_rate = B * N / second
    print(
        f"rbx batch {B} x {N} steps: first call {first:.1f} s, repeated {second:.2f} s "
        f"(best of 3), {rbx_rate:,.0f} steps/s"
    )

    import mujoco
    from mujoco import rollout

    model, datas = mujoco_scene((ROOT / "data/robots/solo12/solo12.urdf").read_text(), args.threads)
    d = datas[0]
    # MuJoCo's own qpos: (x, y, z, qw, qx, qy, qz, joints); rbx's quaternion is (x, y, z, w)
    qpos = np.tile(np.r_[qs[:3], qs[6], qs[3:6], qs[7:]], (B, 1))
    qpos[:, :3] = Q[:, :3]
    qpos[:, 7:] = Q[:, 7:]
    state = np.zeros((B, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    for b in range(B):
        d.qpos[:] = qpos[b]
        d.qvel[:] = 0.0
        mujoco.mj_forward(model, d)
        mujoco.mj_getState(model, d, state[b], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d.qpos[:] = qpos[0]
    d.qvel[:] = 0.0
    mujoco.mj_forward(model, d)
    print(f"MuJoCo model: nq {model.nq}, nv {model.nv}, {d.ncon} contacts at the start")
    control = np.zeros((B, N, model.nu))
    rollout.rollout(model, datas, state, control, nstep=N)  # warm-up (thread pool)
    mj_s = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        rollout.rollout(model, datas, state, control, nstep=N)
        mj_s = min(mj_s, time.perf_counter() - t)
    mj_rate = B * N / mj_s
    print(
        f"MuJoCo {mujoco.__version__} rollout, {args.threads} threads, batch {B} x {N}: "
        f"{mj_s:.2f} s (best of 3), {mj_rate:,.0f} steps/s"
    )
    print(f"ratio rbx / MuJoCo C (steps/s): {rbx_rate / mj_rate:.2f}")


if __name__ == "__main__":
    main()
