"""First answers: import, load, first and repeated eager calls, each case in a fresh process.

    .venv/bin/python benchmarks/latency.py [--robots ur5 panda chain30] [--cases ...]
        [--warm] [--peers] [--main-job] [--configs] [--json out.json]

Every case runs in a fresh Python process (``--worker``), float64, with JAX's
default XLA flags (what a user gets), the way a new user meets rbx: import,
load the robot, call the function once on concrete arrays (trace + compile +
run: the *first* call), then call it again with new values (the *repeated*
eager call, median of ``--reps``). Cold: no persistent compilation cache.
``--warm``: the same case again in a second fresh process sharing a
persistent compilation cache that a first process filled.

Robots: the UR5 and the Panda (9 coordinates, finger mimic joint) from
``data/robots`` and a 30-link serial chain (``robot_scaling.chain_urdf``).
Peers in the same run (``--peers``): Pinocchio from Python (import, URDF
load, first and repeated ``aba``, ABA derivatives) and, where
``mujoco.mjx`` imports, MJX (``put_model`` + first jitted ``mjx.step``).
``--main-job`` times the README's main job (``rbx run
configs/pendulum_phase_portrait.toml``, cold, install excluded); ``--configs``
every shipped config (cold, ``--no-compile-cache``).

The table ends with every target and whether the measurement meets it.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "robots"
ROBOTS = {
    "ur5": DATA / "ur5" / "ur5_robot.urdf",
    "panda": DATA / "panda" / "panda.urdf",
    "chain30": None,  # built by robot_scaling.chain_urdf(30)
}
CASES = (
    "link_pose",
    "link_poses",
    "link_jacobian",
    "link_jacobians",
    "mass_matrix",
    "bias_force",
    "gravity_vector",
    "forward_dynamics",
    "inverse_dynamics",
    "crba",
    "rnea",
    "recursive_forward_dynamics",
    "simulate",
    "simulate_final",
    "jacfwd_forward_dynamics",
    "solve_ik",
)
# (case, robot) -> (first-call target [s], repeated-call target [s]); None: no target
TARGETS = {
    "import rbx": ("≤ import jax + 0.3 s", None),
    "load_urdf": (0.2, None),
    "link_pose": (0.5, 1e-3),
    "link_jacobian": (0.5, 1e-3),
    "mass_matrix": (1.0, 1e-3),
    "forward_dynamics": (1.0, 1e-3),
    "simulate": (2.0, None),
    "jacfwd_forward_dynamics": (3.0, None),
    "solve_ik": (3.0, 5e-3),
}
REPEAT_ONE_STATE = 1e-3  # every repeated eager call of one state
CHAIN_TARGETS = {"forward_dynamics": 2.0, "simulate": 4.0}


# ----------------------------------------------------------------- worker side


def _worker(robot_name: str, case: str, reps: int) -> dict:
    t0 = time.perf_counter()
    import jax

    t_jax = time.perf_counter() - t0
    jax.config.update("jax_enable_x64", True)
    t1 = time.perf_counter()
    import rbx
    import rbx.robots  # loaded on first use by ``import rbx``; counted with it here

    t_rbx = time.perf_counter() - t1
    import jax.numpy as jnp
    import numpy as np

    path = ROBOTS[robot_name]
    if path is None:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from robot_scaling import chain_urdf

        source = chain_urdf(30)
    else:
        source = path
    t2 = time.perf_counter()
    robot = rbx.robots.load_urdf(source)
    t_load = time.perf_counter() - t2
    p, n, sys_ = robot.params, robot.n_q, robot.system
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -1.0)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, 1.0)

    def q():
        return jnp.asarray(rng.uniform(lo, hi))

    def v():
        return jnp.asarray(rng.normal(size=n))

    link = robot.link_names[-1]
    rr = rbx.robots
    if case == "solve_ik":
        # a reachable target T* = T(q*) of the link that the most joints move
        targets = [np.asarray(rr.link_pose(robot, p, q(), link)) for _ in range(reps + 1)]
    calls = {
        "link_pose": lambda: rr.link_pose(robot, p, q(), link),
        "link_poses": lambda: rr.link_poses(robot, p, q()),
        "link_jacobian": lambda: rr.link_jacobian(robot, p, q(), link),
        "link_jacobians": lambda: rr.link_jacobians(robot, p, q()),
        "mass_matrix": lambda: rbx.mass_matrix(sys_, p, q()),
        "bias_force": lambda: rbx.bias_force(sys_, p, q(), v()),
        "gravity_vector": lambda: rbx.gravity_vector(sys_, p, q()),
        "forward_dynamics": lambda: rbx.forward_dynamics(sys_, p, q(), v(), v()),
        "inverse_dynamics": lambda: rbx.inverse_dynamics(sys_, p, q(), v(), v()),
        "crba": lambda: rr.crba(robot, p, q()),
        "rnea": lambda: rr.rnea(robot, p, q(), v(), v()),
        "recursive_forward_dynamics": lambda: rr.recursive_forward_dynamics(
            robot, p, q(), v(), v()
        ),
        "simulate": lambda: rbx.simulate(sys_, p, q(), v(), dt=1e-3, steps=1000).q,
        "simulate_final": lambda: rbx.sim.simulate_final(sys_, p, q(), v(), dt=1e-3, steps=1000).q,
        "jacfwd_forward_dynamics": lambda: jax.jacfwd(
            lambda x: rbx.forward_dynamics(sys_, p, x, x, x)
        )(q()),
        "solve_ik": lambda: rr.solve_ik(robot, targets.pop(), link).q,
    }
    f = calls[case]
    t3 = time.perf_counter()
    jax.block_until_ready(f())
    first = time.perf_counter() - t3
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(f())
        times.append(time.perf_counter() - t)
    return dict(
        import_jax=t_jax,
        import_rbx=t_rbx,
        load=t_load,
        first=first,
        repeat=float(np.median(times)) if times else None,
    )


def _pinocchio_worker(robot_name: str, reps: int) -> dict:
    t0 = time.perf_counter()
    import pinocchio as pin

    t_import = time.perf_counter() - t0
    import numpy as np

    if ROBOTS[robot_name] is None:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from robot_scaling import chain_urdf

        text = chain_urdf(30)
    else:
        text = ROBOTS[robot_name].read_text()
    t1 = time.perf_counter()
    model = pin.buildModelFromXML(text)
    data = model.createData()
    t_load = time.perf_counter() - t1
    rng = np.random.default_rng(0)
    x = [rng.uniform(-1, 1, model.nq) for _ in range(3 * reps + 3)]
    t2 = time.perf_counter()
    pin.aba(model, data, x[0], x[1], x[2])
    first = time.perf_counter() - t2
    times, dtimes = [], []
    for i in range(1, reps + 1):
        a, b, c = x[3 * i : 3 * i + 3]
        t = time.perf_counter()
        pin.aba(model, data, a, b, c)
        times.append(time.perf_counter() - t)
        t = time.perf_counter()
        pin.computeABADerivatives(model, data, a, b, c)
        dtimes.append(time.perf_counter() - t)
    return dict(
        import_pin=t_import,
        load=t_load,
        first=first,
        repeat=float(np.median(times)),
        derivatives=float(np.median(dtimes)),
    )


def _mjx_worker(robot_name: str) -> dict:
    t0 = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    from mujoco import mjx

    t_import = time.perf_counter() - t0
    from rbx_experiments._mujoco_robot import mujoco_model

    if ROBOTS[robot_name] is None:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from robot_scaling import chain_urdf

        text = chain_urdf(30)
    else:
        text = ROBOTS[robot_name].read_text()
    t1 = time.perf_counter()
    m = mujoco_model(text)
    mx = mjx.put_model(m)
    dx = mjx.make_data(mx)
    t_load = time.perf_counter() - t1
    step = jax.jit(mjx.step)
    t2 = time.perf_counter()
    jax.block_until_ready(step(mx, dx))
    first = time.perf_counter() - t2
    return dict(import_mjx=t_import, load=t_load, first=first)


# ----------------------------------------------------------------- driver side


def _spawn(argv: list[str], env: dict | None = None, timeout: float = 600) -> dict:
    cmd = [sys.executable, __file__, *argv]
    r = subprocess.run(
        cmd, capture_output=True, text=True, env={**os.environ, **(env or {})}, timeout=timeout
    )
    if r.returncode != 0:
        return {"error": (r.stderr or r.stdout).strip().splitlines()[-1:]}
    return json.loads(r.stdout.strip().splitlines()[-1])


def _cache_env(cache: str | None) -> dict:
    if cache is None:
        return {"JAX_ENABLE_COMPILATION_CACHE": "false"}
    return {
        "JAX_ENABLE_COMPILATION_CACHE": "true",
        "JAX_COMPILATION_CACHE_DIR": cache,
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
    }


def _timed_command(cmd: list[str], cwd: pathlib.Path, timeout: float = 900) -> tuple[float, int]:
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    return time.perf_counter() - t, r.returncode


def _rbx_command() -> list[str]:
    exe = pathlib.Path(sys.executable).with_name("rbx")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rbx.run"]


def _fmt(x, unit="s"):
    if x is None:
        return "—"
    if unit != "s":
        return str(x)
    if x >= 0.1:
        return f"{x:.2f} s"
    return f"{x * 1e3:.2f} ms" if x >= 1e-4 else f"{x * 1e6:.0f} µs"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--reps", type=int, default=20, help="repeated eager calls (median)")
    ap.add_argument("--warm", action="store_true", help="also time with a filled persistent cache")
    ap.add_argument("--peers", action="store_true", help="Pinocchio and MJX first answers")
    ap.add_argument("--main-job", action="store_true", help="the README's main job, cold")
    ap.add_argument("--configs", action="store_true", help="every shipped config, cold")
    ap.add_argument("--json", type=pathlib.Path, help="write every measurement here")
    ap.add_argument("--worker", nargs=2, metavar=("ROBOT", "CASE"), help=argparse.SUPPRESS)
    ap.add_argument("--peer", nargs=2, metavar=("PEER", "ROBOT"), help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.worker:
        print(json.dumps(_worker(*args.worker, args.reps)))
        return
    if args.peer:
        peer, robot = args.peer
        out = _pinocchio_worker(robot, args.reps) if peer == "pinocchio" else _mjx_worker(robot)
        print(json.dumps(out))
        return

    import jax
    import jaxlib

    import rbx

    print(
        f"# latency: rbx {rbx.__version__}, jax {jax.__version__}, jaxlib {jaxlib.__version__}, "
        f"{os.cpu_count()} CPUs, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    results: dict = {"rbx": {}, "peers": {}, "commands": {}}
    verdicts = []

    def verdict(what, measured, target, ok):
        verdicts.append((what, measured, target, "met" if ok else "NOT met"))

    cache_root = tempfile.mkdtemp(prefix="rbx-latency-cache-")
    header = f"{'robot':8s} {'case':28s} {'first (cold)':>13s} {'repeated':>10s}"
    header += f" {'first (warm)':>13s}" if args.warm else ""
    print(header)
    imports = []
    for robot in args.robots:
        for case in args.cases:
            cold = _spawn(["--worker", robot, case, "--reps", str(args.reps)], _cache_env(None))
            row = {"cold": cold}
            if args.warm:
                cache = os.path.join(cache_root, f"{robot}-{case}")
                _spawn(["--worker", robot, case, "--reps", "1"], _cache_env(cache))
                row["warm"] = _spawn(["--worker", robot, case, "--reps", "1"], _cache_env(cache))
            results["rbx"][f"{robot}/{case}"] = row
            if "error" in cold:
                print(f"{robot:8s} {case:28s} failed: {cold['error']}")
                continue
            imports.append((cold["import_jax"], cold["import_rbx"], cold["load"], robot))
            line = f"{robot:8s} {case:28s} {_fmt(cold['first']):>13s} {_fmt(cold['repeat']):>10s}"
            if args.warm and "error" not in row["warm"]:
                line += f" {_fmt(row['warm']['first']):>13s}"
            print(line, flush=True)
            label = f"{robot} {case}"
            if robot == "panda" and case in TARGETS:
                first_t, rep_t = TARGETS[case]
                verdict(f"first {label}", cold["first"], f"≤ {first_t} s", cold["first"] <= first_t)
                if rep_t is not None:
                    verdict(
                        f"repeated {label}",
                        cold["repeat"],
                        f"≤ {rep_t * 1e3:g} ms",
                        cold["repeat"] <= rep_t,
                    )
            elif robot == "chain30" and case in CHAIN_TARGETS:
                t = CHAIN_TARGETS[case]
                verdict(f"first {label}", cold["first"], f"≤ {t} s", cold["first"] <= t)
            if case not in ("simulate", "simulate_final", "jacfwd_forward_dynamics", "solve_ik"):
                if not (robot == "panda" and case in TARGETS):
                    ok = cold["repeat"] <= REPEAT_ONE_STATE
                    verdict(f"repeated {label}", cold["repeat"], "≤ 1 ms", ok)
    if imports:
        import numpy as np

        ij = float(np.median([i[0] for i in imports]))
        ir = float(np.median([i[1] for i in imports]))
        print(f"\nimport jax {ij:.2f} s, then import rbx + rbx.robots {ir:.2f} s (medians)")
        verdict("import rbx + rbx.robots beyond import jax", ir, "≤ 0.3 s", ir <= 0.3)
        for robot in args.robots:
            loads = [i[2] for i in imports if i[3] == robot]
            if loads:
                lt = float(np.median(loads))
                print(f"load_urdf {robot}: {lt * 1e3:.1f} ms")
                if robot != "chain30":
                    verdict(f"load_urdf {robot}", lt, "≤ 0.2 s", lt <= 0.2)

    if args.peers:
        print("\npeers (fresh process each):")
        for robot in args.robots:
            pin_ = _spawn(["--peer", "pinocchio", robot, "--reps", str(args.reps)])
            results["peers"][f"pinocchio/{robot}"] = pin_
            if "error" not in pin_:
                print(
                    f"  Pinocchio {robot}: import {_fmt(pin_['import_pin'])}, load "
                    f"{_fmt(pin_['load'])}, first aba {_fmt(pin_['first'])}, repeated aba "
                    f"{_fmt(pin_['repeat'])}, ABA derivatives {_fmt(pin_['derivatives'])}"
                )
            else:
                print(f"  Pinocchio {robot}: {pin_['error']}")
            mjx_ = _spawn(["--peer", "mjx", robot])
            results["peers"][f"mjx/{robot}"] = mjx_
            if "error" not in mjx_:
                print(
                    f"  MJX {robot}: import {_fmt(mjx_['import_mjx'])}, put_model "
                    f"{_fmt(mjx_['load'])}, first jitted step {_fmt(mjx_['first'])}"
                )
            else:
                print(f"  MJX {robot}: skipped ({mjx_['error']})")

    out = pathlib.Path(tempfile.mkdtemp(prefix="rbx-latency-runs-"))
    if args.main_job:
        cmd = [*_rbx_command(), "run", "configs/pendulum_phase_portrait.toml"]
        cmd += ["--out", str(out), "--no-compile-cache"]
        wall, rc = _timed_command(cmd, ROOT)
        results["commands"]["main job"] = dict(wall=wall, rc=rc)
        print(f"\nmain job, cold: {wall:.1f} s (exit {rc})")
        verdict("main job, cold", wall, "≤ 8 s", wall <= 8 and rc == 0)
    if args.configs:
        print("\nshipped configs, cold:")
        for cfg in sorted((ROOT / "configs").glob("*.toml")):
            cmd = [*_rbx_command(), "run", str(cfg), "--out", str(out), "--no-compile-cache"]
            wall, rc = _timed_command(cmd, ROOT)
            results["commands"][cfg.name] = dict(wall=wall, rc=rc)
            print(f"  {cfg.name:44s} {wall:6.1f} s  (exit {rc})", flush=True)
            verdict(f"config {cfg.name}", wall, "≤ 60 s", wall <= 60 and rc == 0)

    print("\ntargets (cold, fresh process, float64):")
    for what, measured, target, ok in verdicts:
        print(f"  {what:46s} {_fmt(measured):>10s}  {target:>12s}  {ok}")
    if args.json:
        results["verdicts"] = verdicts
        args.json.write_text(json.dumps(results, indent=2, default=str))


if __name__ == "__main__":
    main()
