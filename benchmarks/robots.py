"""Robot dynamics throughput: rbx (recursive and Lagrangian) against Pinocchio and MJX.

    .venv/bin/python benchmarks/robots.py [--states 102400] [--reps 5] [--no-cpp]

One run, float64, all CPU cores. Robots: UR5 (6 joints), Panda arm (7: the
fingers welded), full Panda (9: both fingers as coordinates). For each, forward
dynamics (FD) and the mass matrix (M) over a batch of random states:

- rbx default: ``rbx.forward_dynamics`` / ``rbx.mass_matrix`` on ``robot.system``,
  what a user gets without choosing a method (``"auto"``: under this jit + vmap the
  fenced unrolled CRBA, Newton–Euler and LDLᵀ solve, differentiated through the
  loops), and the looped articulated-body algorithm (``method="looped"``) beside it;
  jit + vmap over chunks of ``--chunk`` states (``lax.map``; chunks keep the
  intermediates in cache), the batch split over the host devices (one per core).
- rbx Lagrangian: ``rbx.forward_dynamics`` / ``rbx.mass_matrix`` on the
  robot's energies alone (autodiff of the link-twist energies), same wrapper.
- Pinocchio Python loop: ``pin.aba`` / ``pin.crba`` called once per state
  from Python (timed on a sample, extrapolated): what a Python user pays.
- Pinocchio C++ loop: a one-core C++ program (``benchmarks/pinocchio_loop.cpp``,
  header-only against the headers the ``pin`` wheel ships and Eigen) running
  the same model (joint types, placements and inertias exported from
  ``pin.buildModelFromUrdf``); needs g++ and Eigen headers (``libeigen3-dev``),
  skipped otherwise.
- MJX: FD ``mjx.forward(...).qacc`` and M from MJX's position stages
  (``kinematics``, ``com_pos``, ``crb``, ``full_m``) of the URDF loaded by MuJoCo's
  compiler (visuals, collisions, mimic and joint dynamics stripped; contacts,
  limits and passive forces disabled), ``jax.jit(jax.vmap(...))`` on one device
  over ``--states``/10 states (the shard_map wrapper over two devices hung on the
  full Panda's first call); its q̈ and M are checked against rbx's on 4 states
  (the run stops if they differ by more than 1e-9 relative). Skipped (by name)
  when ``mujoco-mjx`` cannot be imported. ``mujoco-mjx`` needs the ``mujoco`` of
  the same version, which the test extra's ``mujoco`` need not be, so it goes into
  a venv of its own (no Pinocchio there: run the Pinocchio rows from the test
  venv)::

      python3.11 -m venv /tmp/venv-mjx
      /tmp/venv-mjx/bin/pip install mujoco==4.1.0 mujoco-mjx==4.1.0 \
          jax==0.10.2 jaxlib==0.10.2 optax numpy matplotlib
      /tmp/venv-mjx/bin/pip install --no-deps -e .
      /tmp/venv-mjx/bin/python benchmarks/robots.py --no-cpp

  (mujoco-mjx prints "Failed to import warp" on import: its optional Warp
  back end, not used here.)

The rounds of the contenders are interleaved so that load from other
processes hits them alike; the median of ``--reps`` rounds is reported, and
``os.getloadavg()`` is printed. First-call (trace + compile) times are reported
separately. ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` is set before JAX
starts (unless XLA_FLAGS is already set): scalarised dynamics runs far faster
with XLA:CPU's older emitters.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import shutil
import subprocess
import sys
import tempfile
import time

os.environ.setdefault(
    "XLA_FLAGS",
    f"--xla_cpu_use_fusion_emitters=false --xla_force_host_platform_device_count={os.cpu_count()}",
)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

import rbx  # noqa: E402
import rbx.robots as rr  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "robots"
CHUNK = 1024  # states per vmap inside each device's loop (--chunk)


def robot_texts():
    panda = (DATA / "panda" / "panda.urdf").read_text()
    return {
        "UR5 (6)": ((DATA / "ur5" / "ur5_robot.urdf").read_text(), True),
        "Panda arm (7)": (panda.replace('type="prismatic"', 'type="fixed"'), True),
        "Panda (9)": (panda, False),
    }


def batched(fn, n_devices, chunk=CHUNK):
    """jit of fn over a batch split over devices (shard_map), each device looping over
    chunks of ``chunk`` states (lax.map of a vmap)."""
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("b",))
    spec = PartitionSpec("b")
    shard = NamedSharding(mesh, spec)

    def local(*xs):
        chunks = [x.reshape(-1, chunk, x.shape[-1]) for x in xs]
        out = jax.lax.map(lambda c: jax.vmap(fn)(*c), chunks)
        return out.reshape(xs[0].shape[0], *out.shape[2:])

    run = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec)
    return jax.jit(run), shard


def time_first_call(f, *args):
    t0 = time.perf_counter()
    lowered = f.lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    return compiled, t1 - t0, t2 - t1


def pinocchio_contenders(text, sample):
    try:
        import pinocchio as pin
    except ImportError:
        print("  skipped: Pinocchio (pinocchio not importable)")
        return {}, None
    model = pin.buildModelFromXML(text)
    data = model.createData()
    q, qd, tau = (np.ascontiguousarray(x) for x in sample)

    def aba_loop():
        for i in range(q.shape[0]):
            pin.aba(model, data, q[i], qd[i], tau[i])

    def crba_loop():
        for i in range(q.shape[0]):
            pin.crba(model, data, q[i])

    return {
        "FD: Pinocchio aba, Python loop": aba_loop,
        "M: Pinocchio crba, Python loop": crba_loop,
    }, model


def export_model(model, path):
    """The joint types, placements and inertias of a Pinocchio model, one line per joint."""
    lines = []
    for i in range(1, model.njoints):
        j, X, inertia = model.joints[i], model.jointPlacements[i], model.inertias[i]
        axis = getattr(j, "axis", np.zeros(3))
        I = inertia.inertia
        vals = [
            str(model.parents[i]),
            j.shortname(),
            *np.ravel(axis),
            *np.ravel(X.rotation),
            *X.translation,
        ]
        vals += [inertia.mass, *inertia.lever, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]]
        lines.append(" ".join(repr(float(v)) if not isinstance(v, str) else v for v in vals))
    path.write_text("\n".join(lines) + "\n")


def build_cpp_loop():
    gxx = shutil.which("g++")
    import importlib.util

    spec = importlib.util.find_spec("pinocchio")
    if gxx is None or spec is None:
        return None, "g++ or pinocchio missing"
    inc = pathlib.Path(spec.origin).parents[4] / "include"  # cmeel.prefix/include
    eigen = pathlib.Path("/usr/include/eigen3")
    if not (inc / "pinocchio").is_dir() or not eigen.is_dir():
        return None, f"headers missing ({inc / 'pinocchio'} or {eigen})"
    exe = ROOT / "build" / "pinocchio_loop"
    src = ROOT / "benchmarks" / "pinocchio_loop.cpp"
    if not exe.exists() or exe.stat().st_mtime < src.stat().st_mtime:
        exe.parent.mkdir(exist_ok=True)
        flags = [
            "-O3",
            "-march=native",
            "-DNDEBUG",
            "-std=c++17",
            "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
        ]
        flags += ["-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30"]
        print("  compiling the Pinocchio C++ loop (once; minutes) ...", flush=True)
        r = subprocess.run(
            [gxx, *flags, f"-I{inc}", f"-I{eigen}", str(src), "-o", str(exe)],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            return None, "compile failed: " + r.stderr[-300:]
    return exe, None


def cpp_contender(exe, model, n):
    tmp = pathlib.Path(tempfile.mkdtemp()) / "model.txt"
    export_model(model, tmp)
    out = {}

    def run():
        r = subprocess.run([str(exe), str(tmp), str(n)], capture_output=True, text=True, check=True)
        w = r.stdout.split()
        out["aba"], out["crba"] = float(w[1]) * 1e-9 * n, float(w[3]) * 1e-9 * n

    return run, out


def mjx_contender(text, robot):
    """MJX forward dynamics and mass matrix of one state, in rbx's coordinate order, on
    the URDF (visuals, collisions, mimic and joint dynamics stripped; constraints,
    springs and dampers disabled): q̈ = mjx.forward(...).qacc and M from MJX's own
    position stages (kinematics, com_pos, crb, full_m); None (printed) when mujoco-mjx
    is missing."""
    try:
        import mujoco
        from mujoco import mjx
    except ImportError as e:
        print(f"  skipped: MJX (mujoco-mjx not importable: {e})")
        return None
    from rbx_experiments._mujoco_robot import stripped_urdf

    m = mujoco.MjModel.from_xml_string(stripped_urdf(text, joint_tags=("mimic", "dynamics")))
    bits = mujoco.mjtDisableBit
    # No contacts, limits or other constraints; no passive forces (one PASSIVE bit before
    # MuJoCo 3.3, SPRING and DAMPER after).
    for name in ("mjDSBL_CONSTRAINT", "mjDSBL_PASSIVE", "mjDSBL_SPRING", "mjDSBL_DAMPER"):
        if hasattr(bits, name):
            m.opt.disableflags |= getattr(bits, name)
    mj_names = [m.joint(i).name for i in range(m.njnt)]
    if sorted(mj_names) != sorted(robot.joint_names) or m.nq != m.nv:
        print(f"  skipped: MJX (joints {mj_names} do not match rbx's {robot.joint_names})")
        return None
    to_mj = np.array([robot.joint_names.index(k) for k in mj_names])
    to_rbx = np.argsort(to_mj)
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)

    def fd(q, qd, tau):
        d = d0.replace(qpos=q[to_mj], qvel=qd[to_mj], qfrc_applied=tau[to_mj])
        return mjx.forward(mx, d).qacc[to_rbx]

    def mass(q, qd, tau):
        d = d0.replace(qpos=q[to_mj])
        d = mjx.crb(mx, mjx.com_pos(mx, mjx.kinematics(mx, d)))
        return mjx.full_m(mx, d)[to_rbx][:, to_rbx]

    return fd, mass


def check_against_rbx(qdd_mjx, robot, P, q, qd, tau, *, rel_tol=1e-9):
    """MJX's q̈ against rbx recursive FD on a few states; exits if they disagree."""
    fd = jax.vmap(lambda q, qd, t: rr.recursive_forward_dynamics(robot, P, q, qd, t))
    qdd_rbx = np.asarray(fd(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau)))
    err = float(np.max(np.abs(np.asarray(qdd_mjx) - qdd_rbx)))
    rel = err / float(np.max(np.abs(qdd_rbx)))
    print(
        f"  MJX vs rbx recursive FD on {len(q)} states: max |Δq̈| = {err:.1e} (relative {rel:.1e})"
    )
    if not rel <= rel_tol:
        sys.exit(f"MJX and rbx forward dynamics disagree (relative {rel:.1e} > {rel_tol:.0e})")


def check_mass_against_rbx(M_mjx, robot, P, q, *, rel_tol=1e-9):
    """MJX's M against rbx's CRBA on a few states; exits if they disagree."""
    M_rbx = np.asarray(jax.vmap(lambda q: rr.crba(robot, P, q))(jnp.asarray(q)))
    rel = float(np.max(np.abs(np.asarray(M_mjx) - M_rbx))) / float(np.max(np.abs(M_rbx)))
    print(f"  MJX vs rbx CRBA on {len(q)} states: max |ΔM| relative {rel:.1e}")
    if not rel <= rel_tol:
        sys.exit(f"MJX and rbx mass matrices disagree (relative {rel:.1e} > {rel_tol:.0e})")


def median_rounds(contenders, reps):
    times = {k: [] for k in contenders}
    for _ in range(reps):
        for k, f in contenders.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def bench_robot(label, text, mimic, args, n_dev):
    robot = rr.load_urdf(text, mimic=mimic)
    z = jnp.zeros_like(robot.params.damping)
    P = robot.params.replace(damping=z, friction=z)
    rng = np.random.default_rng(0)
    N, n = args.states, robot.n_q
    q, qd, tau = (rng.uniform(-1, 1, (N, n)) for _ in range(3))
    lag = robot.system.without_shortcuts()  # energies only
    system = robot.system
    fns = {
        "FD: rbx default (robot.system)": lambda q, qd, t: rbx.forward_dynamics(
            system, P, q, qd, t
        ),
        "FD: rbx looped (articulated bodies)": lambda q, qd, t: rr.recursive_forward_dynamics(
            robot, P, q, qd, t, method="looped"
        ),
        "FD: rbx Lagrangian": lambda q, qd, t: rbx.forward_dynamics(lag, P, q, qd, t),
        "M: rbx default (robot.system, CRBA)": lambda q, qd, t: rbx.mass_matrix(system, P, q),
        "M: rbx Lagrangian": lambda q, qd, t: rbx.mass_matrix(lag, P, q),
    }
    if not args.lagrangian:
        fns = {k: v for k, v in fns.items() if "Lagrangian" not in k}
    contenders, per_state = {}, {}
    print(f"\n{label}: n = {n}, {N} states", flush=True)
    for k, fn in fns.items():
        f, shard = batched(fn, n_dev, args.chunk)
        xs = [jax.device_put(jnp.asarray(x), shard) for x in (q, qd, tau)]
        compiled, t_trace, t_comp = time_first_call(f, *xs)
        print(f"  first call {k}: trace {t_trace:.2f} s + compile {t_comp:.2f} s", flush=True)
        contenders[k] = lambda c=compiled, xs=xs: jax.block_until_ready(c(*xs))
        per_state[k] = N
    sample = args.states // 10
    pins, model = pinocchio_contenders(text, (q[:sample], qd[:sample], tau[:sample]))
    for k, f in pins.items():
        contenders[k] = f
        per_state[k] = sample
    cpp = None
    if model is not None and args.cpp:
        exe, why = build_cpp_loop()
        if exe is None:
            print(f"  skipped: Pinocchio C++ loop ({why})")
        else:
            run, cpp = cpp_contender(exe, model, N)
            contenders["C++ loop"] = run
    mjx_fns = mjx_contender(text, robot) if args.mjx else None
    if mjx_fns is not None:
        # One device, over the sample: split over devices with shard_map, the full
        # Panda's first call never returned here (every thread asleep).
        xs = [jnp.asarray(x[:sample]) for x in (q, qd, tau)]
        for k, fn in zip(
            ("FD: MJX vmap(forward), 1 device", "M: MJX vmap(crb + full_m), 1 device"),
            mjx_fns,
            strict=True,
        ):
            compiled, t_trace, t_comp = time_first_call(jax.jit(jax.vmap(fn)), *xs)
            print(f"  first call {k}: trace {t_trace:.2f} s + compile {t_comp:.2f} s", flush=True)
            got = np.asarray(compiled(*xs))[:4]
            if k.startswith("FD"):
                check_against_rbx(got, robot, P, q[:4], qd[:4], tau[:4])
            else:
                check_mass_against_rbx(got, robot, P, q[:4])
            contenders[k] = lambda c=compiled, xs=xs: jax.block_until_ready(c(*xs))
            per_state[k] = sample
    t = median_rounds(contenders, args.reps)
    rate = {k: per_state[k] / t[k] for k in t if k != "C++ loop"}
    if cpp is not None:
        rate["FD: Pinocchio aba, C++ loop (1 core)"] = N / cpp["aba"]
        rate["M: Pinocchio crba, C++ loop (1 core)"] = N / cpp["crba"]
    for kind in ("FD", "M"):
        ref = next(r for k, r in rate.items() if k.startswith(f"{kind}: rbx default"))
        for k, r in rate.items():
            if k.startswith(kind + ":"):
                print(f"  {k:42s} {r:10.3g} states/s   rbx default / this = {ref / r:6.2f}")
    return rate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=102_400)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--chunk", type=int, default=CHUNK, help="states per vmap on each device")
    ap.add_argument("--no-cpp", dest="cpp", action="store_false")
    ap.add_argument("--no-mjx", dest="mjx", action="store_false")
    ap.add_argument(
        "--no-lagrangian", dest="lagrangian", action="store_false", help="skip its long compiles"
    )
    ap.add_argument("--robots", nargs="*", default=None)
    args = ap.parse_args(argv)
    if args.states % (args.chunk * jax.device_count()):
        sys.exit(
            f"--states must be a multiple of --chunk × devices = {args.chunk * jax.device_count()}"
        )
    vers = {"jax": jax.__version__}
    for mod in ("pinocchio", "mujoco"):
        try:
            vers[mod] = __import__(mod).__version__
        except ImportError:
            pass
    print(f"rbx robots benchmark  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    cpu = platform.processor() or platform.machine()
    print(f"{cpu}, {os.cpu_count()} cores, {jax.device_count()} devices")
    print(f"versions {vers}; XLA_FLAGS={os.environ.get('XLA_FLAGS')}")
    print(f"load average before: {os.getloadavg()}")
    for label, (text, mimic) in robot_texts().items():
        if args.robots and not any(r in label for r in args.robots):
            continue
        bench_robot(label, text, mimic, args, jax.device_count())
        print(f"  load average: {os.getloadavg()}")


if __name__ == "__main__":
    main()
