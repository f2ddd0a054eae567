"""Forward-dynamics throughput of the 2R arm: rbx autodiff vs a hand-written closed form.

    .venv/bin/python benchmarks/dynamics.py [--states 100000] [--reps 7]

One run, float64, this machine. Reports the median of several repetitions of
jit+vmap forward dynamics over a batch of random states, the first-call
(trace + compile) time separately. The repetitions of the contenders are
interleaved (one of each per round) so that load from other processes hits
them alike; ``os.getloadavg()`` is printed with the figures.

For scale, Pinocchio's ``aba`` is also timed called once per state from a
Python loop (on a sample, extrapolated to the batch): that is the cost a user
pays calling Pinocchio per state from Python, dominated by the per-call
overhead, not the speed of Pinocchio's C++ algorithm, so its ratio is not a
library-vs-library comparison.
"""

from __future__ import annotations

import argparse
import functools
import os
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


def first_call(fn, args):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def time_interleaved(fns, args, reps):
    """Median time of each function, one call of each per round."""
    ts = {name: [] for name in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            ts[name].append(time.perf_counter() - t0)
    return {name: float(np.median(t)) for name, t in ts.items()}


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

    results = {}
    jnp_trig = functools.partial(closed_form_fd, sin=jnp.sin, cos=jnp.cos)
    fns, firsts = {}, {}
    for name, f in (
        ("rbx autodiff", autodiff_fd),
        ("closed form", closed_form_fd),
        ("closed form, jnp trig", jnp_trig),
    ):
        fns[name] = jax.jit(jax.vmap(f, in_axes=(None, 0, 0, 0)))
        firsts[name] = first_call(fns[name], batch)
        results[name] = np.asarray(fns[name](*batch))
    medians = time_interleaved(fns, batch, args.reps)
    rows = {name: (firsts[name], medians[name]) for name in fns}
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

    labels = {
        "rbx autodiff": "rbx autodiff FD (jit+vmap)",
        "closed form": "closed-form FD, rbx.sin/cos (jit+vmap)",
        "closed form, jnp trig": "closed-form FD, jnp.sin/cos (jit+vmap)",
    }
    print(f"2R arm forward dynamics, float64, {n} states, median of {args.reps} interleaved reps")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"jax {jax.__version__}, devices {[str(d) for d in jax.devices()]}, "
        f"pinocchio {pin.__version__}, load average {os.getloadavg()}"
    )
    print(f"max |rbx − closed form| = {err:.1e}, max |rbx − pinocchio| = {pin_err:.1e}")
    print()
    w = 52
    head = ("what is timed", "first call [s]", "batch [ms]", "states/s")
    print(f"| {head[0]:{w}s} | {head[1]:>14s} | {head[2]:>10s} | {head[3]:>9s} |")
    print(f"|{'-' * (w + 2)}|{'-' * 16}|{'-' * 12}|{'-' * 11}|")
    rate = {}
    for name, (first, med) in rows.items():
        rate[name] = n / med
        print(f"| {labels[name]:{w}s} | {first:14.3f} | {med * 1e3:10.2f} | {rate[name]:9.2e} |")
    rate["pin"] = 1.0 / per_state
    label = f"Pinocchio aba, Python per-call loop ({k} sampled)"
    print(f"| {label:{w}s} | {'-':>14s} | {per_state * n * 1e3:10.1f} | {rate['pin']:9.2e} |")
    print()
    same, jnp_ = (rate[k] / rate["rbx autodiff"] for k in ("closed form", "closed form, jnp trig"))
    print(
        f"rbx autodiff time / closed-form time (same rbx.sin/cos) = {same:.2f}; "
        f"/ closed form with jnp.sin/cos = {jnp_:.2f}"
    )
    print(
        "rbx autodiff batch rate / Pinocchio aba per-call Python loop rate = "
        f"{rate['rbx autodiff'] / rate['pin']:.1f} (per-call overhead included; "
        "not Pinocchio's C++ speed)"
    )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
