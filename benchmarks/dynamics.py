"""Forward-dynamics throughput of the 2R arm: rbx autodiff vs hand-written closed form vs Pinocchio.

    .venv/bin/python benchmarks/dynamics.py [--states 100000] [--reps 7]

One run, float64, this machine. Reports the median of several repetitions of
jit+vmap forward dynamics over a batch of random states, the first-call
(trace + compile) time separately, and Pinocchio's ``aba`` called per state in
a Python loop (timed on a sample and extrapolated to the batch).
Targets: autodiff within 1.4× of the closed form; ≥ 5× Pinocchio's rate.
"""

from __future__ import annotations

import argparse
import functools
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import rbx  # noqa: E402
from rbx.systems import planar_2r  # noqa: E402

M1 = 2.0  # body 1's mass (Pinocchio needs one; it does not enter the dynamics)
PARAMS = planar_2r.Params(l1=0.7, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35, damping=(0.0, 0.0))


def closed_form_fd(p, q, qd, tau, *, sin=rbx.core.sin, cos=rbx.core.cos):
    """Hand-written 2R forward dynamics (Exercise 5, corrected), 2×2 solve by Cramer's rule.

    ``sin``/``cos`` default to the ones rbx's systems use, so that the ratio to
    the autodiff version measures the cost of autodiff alone; the benchmark also
    times it with ``jnp.sin``/``jnp.cos`` (XLA:CPU's scalar libm calls).
    """
    c2, s2 = cos(q[1]), sin(q[1])
    h = p.mx2 * p.l1 * s2
    m11 = p.zz1 + p.zz2 + p.m2 * p.l1**2 + 2 * p.mx2 * p.l1 * c2
    m12 = p.zz2 + p.mx2 * p.l1 * c2
    m22 = p.zz2
    c12 = cos(q[0] + q[1])
    g1 = p.gravity * (p.mx1 + p.m2 * p.l1) * cos(q[0]) + p.gravity * p.mx2 * c12
    g2 = p.gravity * p.mx2 * c12
    b = jnp.asarray(p.damping, q.dtype)
    r1 = tau[0] - b[0] * qd[0] - (-h * qd[1] * qd[0] - h * (qd[0] + qd[1]) * qd[1] + g1)
    r2 = tau[1] - b[1] * qd[1] - (h * qd[0] ** 2 + g2)
    det = m11 * m22 - m12 * m12
    return jnp.stack([(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])


def autodiff_fd(p, q, qd, tau):
    return rbx.forward_dynamics(planar_2r.system, p, q, qd, tau)


def pinocchio_model(p):
    import pinocchio as pin

    model = pin.Model()
    model.gravity.linear = np.array([0.0, -p.gravity, 0.0])
    parent = 0
    bodies = [
        (M1, p.mx1 / M1, p.zz1 - p.mx1**2 / M1),
        (p.m2, p.mx2 / p.m2, p.zz2 - p.mx2**2 / p.m2),
    ]
    for j, ((m, c, izz), x) in enumerate(zip(bodies, [0.0, p.l1], strict=True)):
        jid = model.addJoint(
            parent, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([x, 0, 0])), f"j{j}"
        )
        model.appendBodyToJoint(
            jid, pin.Inertia(m, np.array([c, 0, 0]), np.eye(3) * izz), pin.SE3.Identity()
        )
        parent = jid
    return model


def time_jax(fn, args, reps):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return first, float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=100_000)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--pinocchio-sample", type=int, default=20_000)
    args = ap.parse_args()
    n = args.states
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (n, 2))
    qd = rng.normal(0, 2, (n, 2))
    tau = rng.normal(0, 5, (n, 2))
    p = jax.tree_util.tree_map(jnp.asarray, PARAMS)  # params are traced arguments
    batch = (p, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau))

    rows = {}
    results = {}
    jnp_trig = functools.partial(closed_form_fd, sin=jnp.sin, cos=jnp.cos)
    for name, f in (
        ("rbx autodiff", autodiff_fd),
        ("closed form", closed_form_fd),
        ("closed form, jnp trig", jnp_trig),
    ):
        fn = jax.jit(jax.vmap(f, in_axes=(None, 0, 0, 0)))
        first, med = time_jax(fn, batch, args.reps)
        rows[name] = (first, med)
        results[name] = np.asarray(fn(*batch))
    err = np.max(np.abs(results["rbx autodiff"] - results["closed form"]))

    import pinocchio as pin

    model = pinocchio_model(PARAMS)
    data = model.createData()
    k = min(args.pinocchio_sample, n)
    pin.aba(model, data, q[0], qd[0], tau[0])
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(k):
            pin.aba(model, data, q[i], qd[i], tau[i])
        ts.append((time.perf_counter() - t0) / k)
    per_state = float(np.median(ts))
    pin_err = max(
        np.max(np.abs(pin.aba(model, data, q[i], qd[i], tau[i]) - results["rbx autodiff"][i]))
        for i in range(100)
    )

    print(f"2R arm forward dynamics, float64, {n} states, median of {args.reps} reps")
    print(
        f"machine: {platform.processor() or platform.machine()}, jax {jax.__version__}, "
        f"devices {[str(d) for d in jax.devices()]}, pinocchio {pin.__version__}"
    )
    print(f"max |rbx − closed form| = {err:.1e}, max |rbx − pinocchio| = {pin_err:.1e}")
    print()
    print(f"| {'method':33s} | {'first call [s]':>14s} | {'batch [ms]':>10s} | {'states/s':>11s} |")
    print(f"|{'-' * 35}|{'-' * 16}|{'-' * 12}|{'-' * 13}|")
    rate = {}
    for name, (first, med) in rows.items():
        rate[name] = n / med
        print(
            f"| {name + ' (jit+vmap)':33s} | {first:14.3f} | {med * 1e3:10.2f} "
            f"| {rate[name]:11.3e} |"
        )
    rate["pin"] = 1.0 / per_state
    print(
        f"| {'pinocchio aba (loop)':33s} | {'-':>14s} | {per_state * n * 1e3:10.1f} | "
        f"{rate['pin']:11.3e} |"
    )
    print()
    ratio = rate["closed form"] / rate["rbx autodiff"]
    vs_pin = rate["rbx autodiff"] / rate["pin"]
    print(
        f"autodiff time / closed-form time = {ratio:.2f}  (target ≤ 1.4: "
        f"{'met' if ratio <= 1.4 else 'MISSED'})"
    )
    print(
        f"autodiff rate / pinocchio rate   = {vs_pin:.1f}  (target ≥ 5: "
        f"{'met' if vs_pin >= 5 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()
