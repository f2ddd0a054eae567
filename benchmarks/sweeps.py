"""Sweep throughput: rbx vs vectorised NumPy, MuJoCo rollout and scipy solve_ivp.

Run: ``.venv/bin/python benchmarks/sweeps.py`` (a few minutes). Every measurement
runs in a fresh subprocess, so compile times are first-call times and the peak
resident memory (``ru_maxrss``) is that measurement's alone. Times are medians
over ``--reps`` repetitions after a warm-up call; the 1M sweep runs once.

Rows (RK4, dt = 0.01 s, 1,000 steps, final state only unless stated):
  pendulum 10,000 trajectories, float64 and float32: rbx on 1 CPU device and
  on all cores (one CPU device per core), NumPy (one vectorised array
  program), MuJoCo ``rollout`` (all threads, same pendulum as MJCF, RK4;
  sampled and extrapolated), scipy ``solve_ivp`` RK45 per trajectory
  (sampled, extrapolated); pendulum 1,000,000 trajectories (time, peak RSS);
  2R arm 100,000 trajectories: rbx vs MuJoCo rollout (both sampled and
  extrapolated linearly in the number of trajectories when stated).

``--ab PATH`` instead times this checkout's rbx against the rbx package found
in the source tree PATH (e.g. an older commit unpacked with ``git archive``),
the two alternating run by run (pendulum 10,000 trajectories float64 and
float32 on 1 CPU device, 2R arm 2,000 trajectories), and prints the medians
and their ratio: a regression check that stays fair on a loaded machine.
With ``--ab PATH --cost`` it prints XLA's cost analysis (flops, bytes
accessed, HLO size) of the compiled sweep chunk for both trees instead: a
comparison of the compiled code that no machine load can disturb.
``os.getloadavg()`` is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

STEPS, DT = 1000, 0.01


# ------------------------------------------------------------------------ workers


def _states(n, nq, dtype):
    import numpy as np

    q = np.random.default_rng(0).uniform(-3, 3, (n, nq)).astype(dtype)
    return q, np.random.default_rng(1).uniform(-2, 2, (n, nq)).astype(dtype)


def _timed(fn, reps):
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    med = statistics.median(ts) if ts else first
    return {"time_s": med, "first_call_s": first, "compile_s": max(first - med, 0.0)}


def worker_rbx(system_name, n, dtype, reps, out_n):
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import numpy as np

    import rbx
    from rbx.systems import pendulum, planar_2r

    if system_name == "pendulum":
        system, params = pendulum.system, pendulum.Params(damping=0.1)
    else:
        system, params = planar_2r.system, planar_2r.Params(damping=(0.1, 0.1))
    q0, qd0 = _states(n, system.n_q, dtype)
    res = {}

    def go():
        res["r"] = rbx.sweep(system, params, q0, qd0, dt=DT, steps=STEPS, chunk_size=65536)

    out = _timed(go, reps)
    out["devices"] = len(jax.devices())
    np.save(out_n, np.concatenate([res["r"].q[:8], res["r"].qd[:8]], axis=1).astype(float))
    return out


def _numpy_rk4(q, v, b, dtype):
    import numpy as np

    dt = dtype(DT)
    h2, s = dtype(DT / 2), dtype(DT / 6)
    g, b = dtype(9.81), dtype(b)

    def acc(q, v):
        return -b * v - g * np.sin(q)

    for _ in range(STEPS):
        k1v = acc(q, v)
        k2q = v + h2 * k1v
        k2v = acc(q + h2 * v, k2q)
        k3q = v + h2 * k2v
        k3v = acc(q + h2 * k2q, k3q)
        k4q = v + dt * k3v
        k4v = acc(q + dt * k3q, k4q)
        q = q + s * (v + 2 * k2q + 2 * k3q + k4q)
        v = v + s * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, v


def worker_numpy(n, dtype, reps, out_n):
    import numpy as np

    q0, qd0 = _states(n, 1, dtype)
    res = {}

    def go():
        res["r"] = _numpy_rk4(q0[:, 0], qd0[:, 0], 0.1, np.dtype(dtype).type)

    out = _timed(go, reps)
    q, v = res["r"]
    np.save(out_n, np.stack([q[:8], v[:8]], axis=1).astype(float))
    return out


PENDULUM_MJCF = """
<mujoco>
  <option timestep="{dt}" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body>
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <inertial pos="0 0 -1" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
    </body>
  </worldbody>
</mujoco>
"""

ARM_MJCF = """
<mujoco>
  <option timestep="{dt}" integrator="RK4" gravity="0 -9.81 0"/>
  <worldbody>
    <body>
      <joint name="j1" type="hinge" axis="0 0 1" damping="0.1"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.0833333333 0.0833333333 0.0833333333"/>
      <body pos="1 0 0">
        <joint name="j2" type="hinge" axis="0 0 1" damping="0.1"/>
        <inertial pos="0.5 0 0" mass="1" diaginertia="0.0833333333 0.0833333333 0.0833333333"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def worker_mujoco(system_name, n, reps, out_n):
    import mujoco
    import numpy as np
    from mujoco import rollout

    xml = (PENDULUM_MJCF if system_name == "pendulum" else ARM_MJCF).format(dt=DT)
    model = mujoco.MjModel.from_xml_string(xml)
    nq = model.nq
    q0, qd0 = _states(n, nq, "float64")
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(model, spec)
    init = np.zeros((n, size))
    d = mujoco.MjData(model)
    for i in range(n):
        d.qpos[:], d.qvel[:] = q0[i], qd0[i]
        mujoco.mj_getState(model, d, init[i], spec)
    res = {}

    def go():
        res["s"], _ = rollout.rollout(model, datas, init, nstep=STEPS, persistent_pool=True)

    out = _timed(go, reps)
    last = res["s"][:8, -1]  # FULLPHYSICS: [time, qpos, qvel, ...]
    np.save(out_n, np.concatenate([last[:, 1 : 1 + nq], last[:, 1 + nq : 1 + 2 * nq]], axis=1))
    out["threads"] = nthread
    return out


def worker_scipy(n, reps, out_n):
    import numpy as np
    from scipy.integrate import solve_ivp

    q0, qd0 = _states(n, 1, "float64")

    def rhs(t, x):
        return [x[1], -0.1 * x[1] - 9.81 * np.sin(x[0])]

    res = {}

    def go():
        res["y"] = [
            solve_ivp(rhs, (0, STEPS * DT), [q0[i, 0], qd0[i, 0]], rtol=1e-8, atol=1e-8).y[:, -1]
            for i in range(n)
        ]

    out = _timed(go, reps)
    np.save(out_n, np.asarray(res["y"][:8]))
    return out


def worker(args):
    kind, rest = args[0], args[1:]
    if kind == "cost":
        out = worker_cost(rest[0])
    elif kind == "rbx":
        out = worker_rbx(rest[0], int(rest[1]), rest[2], int(rest[3]), rest[4])
    elif kind == "numpy":
        out = worker_numpy(int(rest[0]), rest[1], int(rest[2]), rest[3])
    elif kind == "mujoco":
        out = worker_mujoco(rest[0], int(rest[1]), int(rest[2]), rest[3])
    else:
        out = worker_scipy(int(rest[0]), int(rest[1]), rest[2])
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("RESULT " + json.dumps(out))


def worker_cost(dtype):
    """XLA's cost analysis of the compiled sweep chunk (1,024 rollouts × STEPS RK4 steps)."""
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import numpy as np
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    import rbx
    import rbx.sim._sweep as sw
    from rbx.systems import pendulum, planar_2r

    try:  # the step as (h_hi, h_lo), where the rbx under test splits it
        from rbx.sim._rollout import split_step
    except ImportError:
        split_step = lambda h, dt: np.asarray(h, dt)  # noqa: E731
    out = {"rbx": rbx.__file__}
    sharding = NamedSharding(Mesh(np.asarray(jax.devices()[:1]), ("batch",)), P("batch"))
    for name, system, params in (
        ("pendulum", pendulum.system, pendulum.Params(damping=0.1)),
        ("planar_2r", planar_2r.system, planar_2r.Params(damping=(0.1, 0.1))),
    ):
        q0 = np.full((1024, system.n_q), 0.3, dtype)
        fn = sw._chunk_fn(system, STEPS, "rk4", None, sharding, sw._constant_or_none(params))
        args = (None, None, np.zeros(1024, np.int32), q0, q0, split_step(DT, q0.dtype))
        compiled = fn.lower(*args, np.asarray(0.0, dtype), None, None, None).compile()
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        out[name] = {
            "flops": ca.get("flops"),
            "bytes": ca.get("bytes accessed"),
            "hlo_lines": compiled.as_text().count("\n"),
        }
    return out


# ------------------------------------------------------------------------ driver


def run_worker(argv, *, devices=1, tmp="/tmp", source=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    if source is not None:  # import rbx from another source tree
        env["PYTHONPATH"] = os.pathsep.join([str(source), env.get("PYTHONPATH", "")])
    argv = [str(a) for a in argv]
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", *argv], env=env, capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise RuntimeError(f"worker {argv} failed:\n{proc.stderr[-3000:]}")
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--worker", nargs=argparse.REMAINDER)
    ap.add_argument("--quick", action="store_true", help="smaller samples (smoke test)")
    ap.add_argument("--ab", metavar="PATH", help="compare with the rbx of another source tree")
    ap.add_argument(
        "--cost", action="store_true", help="with --ab: XLA cost analysis of both, no timing"
    )
    args = ap.parse_args()
    if args.worker:
        return worker(args.worker)
    if args.ab and args.cost:
        return cost_compare(args.ab)
    if args.ab:
        return ab_compare(args.ab, args.reps)
    import numpy as np

    print(f"load average before: {os.getloadavg()}", flush=True)

    ncpu = os.cpu_count() or 1
    tmp = f"/tmp/rbx_bench_{os.getpid()}"
    os.makedirs(tmp, exist_ok=True)
    reps = args.reps
    rows = []

    def add(name, traj, res, sampled=None):
        scale = traj / sampled if sampled else 1.0
        t = res["time_s"] * scale
        rows.append(
            dict(
                name=name,
                traj=traj,
                time_s=t,
                steps_per_s=traj * STEPS / t,
                compile_s=res.get("compile_s"),
                rss=res["peak_rss_mb"],
                note=f"sampled {sampled:,}, extrapolated" if sampled else "",
            )
        )
        print(f"  {name:44s} {t:9.3f} s", flush=True)
        return rows[-1]

    N = 10_000
    ref = {}
    print(f"pendulum RK4, {N:,} × {STEPS:,} steps", flush=True)
    for dtype in ("float64", "float32"):
        f = f"{tmp}/rbx1_{dtype}.npy"
        r1 = add(
            f"rbx {dtype}, 1 CPU device", N, run_worker(["rbx", "pendulum", N, dtype, reps, f])
        )
        ref[dtype] = np.load(f)
        f2 = f"{tmp}/rbxN_{dtype}.npy"
        res = run_worker(["rbx", "pendulum", N, dtype, reps, f2], devices=ncpu)
        add(f"rbx {dtype}, {ncpu} CPU devices (sharded)", N, res)
        fn = f"{tmp}/np_{dtype}.npy"
        add(f"NumPy vectorised {dtype}", N, run_worker(["numpy", N, dtype, reps, fn]))
        agree = np.max(np.abs(np.load(fn) - ref[dtype]))
        print(f"    |rbx − NumPy| final states: {agree:.2e}")
        del r1
    fm = f"{tmp}/mj.npy"
    mj_n = 500 if args.quick else 2000
    add(
        "MuJoCo rollout float64 (all threads)",
        N,
        run_worker(["mujoco", "pendulum", mj_n, reps, fm]),
        sampled=mj_n,
    )
    print(f"    |rbx − MuJoCo| final states: {np.max(np.abs(np.load(fm) - ref['float64'])):.2e}")
    sc_n = 10 if args.quick else 20
    fs = f"{tmp}/sc.npy"
    add(
        "scipy solve_ivp RK45 (rtol 1e-8) per traj",
        N,
        run_worker(["scipy", sc_n, 1, fs]),
        sampled=sc_n,
    )

    big = 100_000 if args.quick else 1_000_000
    print(f"pendulum RK4, {big:,} × {STEPS:,} steps, final state only", flush=True)
    fb = f"{tmp}/big.npy"
    add(
        f"rbx float64, {ncpu} CPU devices, final only",
        big,
        run_worker(["rbx", "pendulum", big, "float64", 0, fb], devices=ncpu),
    )

    arm_n = 100_000
    rbx_arm = 2_000 if args.quick else 10_000
    mj_arm = 500 if args.quick else 2_000
    print(f"2R arm RK4, {arm_n:,} × {STEPS:,} steps", flush=True)
    fa = f"{tmp}/arm.npy"
    add(
        f"rbx float64, {ncpu} CPU devices",
        arm_n,
        run_worker(["rbx", "planar_2r", rbx_arm, "float64", reps, fa], devices=ncpu),
        sampled=rbx_arm,
    )
    fma = f"{tmp}/arm_mj.npy"
    add(
        "MuJoCo rollout float64 (all threads)",
        arm_n,
        run_worker(["mujoco", "planar_2r", mj_arm, reps, fma]),
        sampled=mj_arm,
    )
    print(f"    |rbx − MuJoCo| 2R final states: {np.max(np.abs(np.load(fma) - np.load(fa))):.2e}")

    # ---------------------------------------------------------------- table
    print()
    print(f"machine: {ncpu} CPU cores; {STEPS} RK4 steps of {DT} s per trajectory")
    hdr = "| case | trajectories | time [s] | steps/s | first-call compile [s] | peak RSS [MB] |"
    hdr += " note |"
    print(hdr)
    print("|" + "---|" * 7)
    for r in rows:
        c = "" if r["compile_s"] is None or r["note"] else f"{r['compile_s']:.2f}"
        print(
            f"| {r['name']} | {r['traj']:,} | {r['time_s']:.3f} | {r['steps_per_s']:.3g} | {c} "
            f"| {r['rss']:.0f} | {r['note']} |"
        )
    by = {r["name"]: r for r in rows}

    def ratio(a, b):
        return by[a]["steps_per_s"] / by[b]["steps_per_s"]

    print()
    for dt_ in ("float64", "float32"):
        for dev in ("1 CPU device", f"{ncpu} CPU devices (sharded)"):
            a = f"rbx {dt_}, {dev}"
            print(
                f"{a}: {ratio(a, f'NumPy vectorised {dt_}'):.2f}× NumPy, "
                f"{ratio(a, 'MuJoCo rollout float64 (all threads)'):.1f}× MuJoCo rollout, "
                f"{ratio(a, 'scipy solve_ivp RK45 (rtol 1e-8) per traj'):.0f}× scipy"
            )
    arm = [r for r in rows if r["traj"] == arm_n]
    print(f"2R arm: rbx {arm[0]['steps_per_s'] / arm[1]['steps_per_s']:.2f}× MuJoCo rollout")
    print(f"load average after: {os.getloadavg()}")


def cost_compare(other: str):
    """Compiled sweep chunk of this rbx vs the rbx in ``other``: flops, bytes, HLO size."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print("| chunk | flops other → this | bytes accessed other → this | HLO lines other → this |")
    print("|---|---|---|---|")
    for dtype in ("float64", "float32"):
        a = run_worker(["cost", dtype], source=here)
        b = run_worker(["cost", dtype], source=other)
        for name in ("pendulum", "planar_2r"):
            x, y = b[name], a[name]
            print(
                f"| {name} {dtype} | {x['flops']:,.0f} → {y['flops']:,.0f} "
                f"| {x['bytes']:,.0f} → {y['bytes']:,.0f} | {x['hlo_lines']} → {y['hlo_lines']} |"
            )
    print(f"this: {a['rbx']}; other: {b['rbx']}")


def ab_compare(other: str, rounds: int):
    """This rbx vs the rbx in ``other``, alternating worker runs; medians and ratios."""
    import numpy as np

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cases = [
        ("pendulum 10,000 float64", ["rbx", "pendulum", 10_000, "float64"]),
        ("pendulum 10,000 float32", ["rbx", "pendulum", 10_000, "float32"]),
        ("2R arm 2,000 float64", ["rbx", "planar_2r", 2_000, "float64"]),
    ]
    times = {(c, t): [] for c, _ in cases for t in ("this", "other")}
    compiles = {(c, t): [] for c, _ in cases for t in ("this", "other")}
    print(f"load average before: {os.getloadavg()}", flush=True)
    for r in range(rounds):
        for name, argv in cases:
            order = ("this", "other") if r % 2 == 0 else ("other", "this")
            for tree in order:
                src = here if tree == "this" else other
                res = run_worker([*argv, 3, f"/tmp/rbx_ab_{os.getpid()}.npy"], source=src)
                times[(name, tree)].append(res["time_s"])
                compiles[(name, tree)].append(res["compile_s"])
        print(f"  round {r + 1}/{rounds} done, load {os.getloadavg()}", flush=True)
    print()
    print(f"this tree: {here}; other tree: {other}; {rounds} alternating rounds")
    print("| case | this: time [s] | other: time [s] | this / other | this: compile [s] |")
    print("|---|---|---|---|---|")
    for name, _ in cases:
        a, b = (float(np.median(times[(name, t)])) for t in ("this", "other"))
        ca = float(np.median(compiles[(name, "this")]))
        print(f"| {name} | {a:.3f} | {b:.3f} | {a / b:.2f} | {ca:.2f} |")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
