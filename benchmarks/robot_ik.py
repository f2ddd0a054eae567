"""Pose IK on robots loaded from URDF: rbx ``solve_ik`` against pytorch_kinematics and
roboticstoolbox-python, same targets, same CPU, same run.

    python benchmarks/robot_ik.py [--targets 10000] [--reps 3] [--robots UR5 "Panda arm"]
                                  [--peer-sample N] [--torch-threads T]

Robots: UR5 (6 joints, link ``ee_link``) and the Panda arm (7 joints, the two finger joints
made fixed, link ``panda_hand_tcp``), from ``data/robots``. Targets: T* = T(q*) of that link,
q* uniform within the joint limits (``--targets`` of them, seed 0), so every target is
reachable within the limits.

Contenders (each peer is skipped, by name, when it cannot be imported):

- rbx ``rbx.robots.solve_ik`` with its defaults: Levenberg–Marquardt on the weighted
  log(T(q)⁻¹T*), starts in turn until one converges (the nearest of a 1,024-configuration
  table, the middle of the limits, then 62 uniform ones), ≤ 30 iterations per start,
  tolerances 1e-10 m and 1e-10 rad; the whole batch in one jit. Two rows: on one host
  device (one core, like for like with roboticstoolbox's loop), and on every host device
  (the batch split in equal parts, each part committed to its device and dispatched
  asynchronously, so the parts run side by side).
- pytorch_kinematics ``PseudoInverseIK`` (batched damped least squares, CPU torch, float64,
  8 retries uniform within the limits, shared by all targets). Two settings: its defaults
  (pos_tolerance 1e-3 m, rot_tolerance 1e-2 rad, max_iterations 50, lm_damping 0.1,
  early stop after 2 iterations without improvement, joint limits enforced after the
  solve) and tight (tolerances 1e-9, max_iterations 100, stop a target once one retry
  converged). Its URDF parser builds the origins in float32 (``Transform3d`` default),
  so its model differs from the URDF by ~1e-8–1e-7 even after ``chain.to(float64)``:
  its errors are reported against the URDF and against its own forward kinematics.
- roboticstoolbox-python ``ik_LM`` (its C++ Levenberg–Marquardt on the robot's ETS,
  built once with ``Robot.ets(end=link)``; one call per target from Python, one core; it
  has no batched call; its random restarts are drawn in its C++ code, not seedable).
  Two settings: its defaults (tol 1e-6 on E = ½ eᵀe, e the position and angle-axis error,
  ilimit 30 iterations per search, slimit 100 searches from random starts, joint limits
  enforced, method "chan") and tight (tol 5e-19, i.e. ‖e‖ ≤ 1e-9; other settings the
  same). Over ``--peer-sample`` targets (default: all), extrapolated.
- Pinocchio: the damped-least-squares loop of its inverse-kinematics example, the one
  users copy (``pin.log(oMf⁻¹ oMdes)``, ``J = −Jlog6(iMd⁻¹) J_frame``,
  ``v = −Jᵀ(JJᵀ + 1e-12 𝟙)⁻¹ e``, ``q ← integrate(q, 0.1 v)``, ≤ 1000 iterations),
  per target from Python, from the middle of the limits, one start, the limits
  ignored (as in the example); stopped at ‖e‖ ≤ 1e-10. Over ``--peer-sample`` targets.

The last two columns are rbx's throughput on one device and on every device over the
row's. Success is judged the same way for every solver: q within the limits (1e-12 slack) and
‖p(q) − p*‖ ≤ 1e-9 m and the rotation angle of R(q)ᵀR* ≤ 1e-9 rad, with T(q) from rbx's
forward kinematics of the URDF (``rbx.robots.link_pose``); each peer's rate against its own
forward kinematics and its own success flag at its own tolerance are printed beside it.
rbx figures: first call (trace + compile) and steady state (median of ``--reps`` calls);
pytorch_kinematics: median of ``--reps`` solves; roboticstoolbox: one pass. On a machine
loaded by other processes torch's default intra-op threads (one per core) can run far
slower than one thread (its workers wait on each other): compare ``--torch-threads 1``.

torch does not share the test environment (``pip install -e .[test]``): the peers and rbx
go into a venv of their own (a CPU-only torch wheel is enough)::

    python3.11 -m venv /tmp/venv-ikpeers
    /tmp/venv-ikpeers/bin/pip install torch==2.13.0          # the CPU build
    /tmp/venv-ikpeers/bin/pip install pytorch-kinematics roboticstoolbox-python \\
        jax==0.10.2 jaxlib==0.10.2 optax numpy matplotlib
    /tmp/venv-ikpeers/bin/pip install --no-deps -e .
    /tmp/venv-ikpeers/bin/python benchmarks/robot_ik.py

(roboticstoolbox-python alone also installs beside the test extra: ``pip install -e .[bench]``;
run from that environment, pytorch_kinematics is skipped.) At exit roboticstoolbox's
nanobind extension may print "leaked instance" lines; they are harmless.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import statistics
import tempfile
import time

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from rbx_experiments._mujoco_robot import stripped_urdf  # noqa: E402

import rbx.robots as rr  # noqa: E402
from rbx.kinematics import IKStatus  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "robots"
TOL = 1e-9  # [m] and [rad], the success criterion for every solver
N_STARTS = 8


def robot_texts():
    """label → (URDF text, end-effector link)."""
    panda = (DATA / "panda" / "panda.urdf").read_text()
    return {
        "UR5 (6)": ((DATA / "ur5" / "ur5_robot.urdf").read_text(), "ee_link"),
        "Panda arm (7)": (panda.replace('type="prismatic"', 'type="fixed"'), "panda_hand_tcp"),
    }


class Judge:
    """Errors and success of joint solutions against the targets, by rbx's FK of the URDF."""

    def __init__(self, robot, link, targets):
        self.lo, self.hi = robot.limits.lower, robot.limits.upper
        self.targets = np.asarray(targets)
        pose = jax.jit(jax.vmap(lambda q: rr.link_pose(robot, robot.params, q, link)))
        self.pose = lambda q: np.asarray(pose(jnp.asarray(q)))

    def success(self, q, idx=None, poses=None):
        """Fraction of targets solved to TOL within the limits; ``poses`` replaces rbx's FK
        of ``q`` (a peer's own FK)."""
        q = np.asarray(q, dtype=float)
        T = self.targets if idx is None else self.targets[idx]
        P = self.pose(q) if poses is None else np.asarray(poses)
        dp = np.linalg.norm(P[:, :3, 3] - T[:, :3, 3], axis=1)
        R = np.einsum("bji,bjk->bik", P[:, :3, :3], T[:, :3, :3])
        c = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)
        skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]])
        dr = np.arctan2(0.5 * np.linalg.norm(skew, axis=0), c)  # accurate near 0
        inside = np.all((q >= self.lo - 1e-12) & (q <= self.hi + 1e-12), axis=1)
        return float(np.mean(inside & (dp <= TOL) & (dr <= TOL)))


def rbx_contender(robot, link, targets, reps, n_devices):
    f = jax.jit(lambda T: rr.solve_ik(robot, T, link))
    devices = jax.devices()[:n_devices]
    parts = np.array_split(np.asarray(targets), len(devices))
    parts = [jax.device_put(jnp.asarray(p), d) for p, d in zip(parts, devices, strict=True)]

    def solve():
        out = [f(p) for p in parts]  # asynchronous: the devices run side by side
        return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *jax.block_until_ready(out))

    t0 = time.perf_counter()
    res = solve()
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        res = solve()
        times.append(time.perf_counter() - t0)
    status = np.asarray(res.status)
    own = float(np.mean(status == IKStatus.CONVERGED))
    counts = {k.name: int(np.sum(status == k)) for k in IKStatus if np.any(status == k)}
    print(f"  rbx statuses ({len(devices)} devices): {counts}", flush=True)
    settings = f"defaults: nearest + 63 starts, <=30 iters each, tol 1e-10, {len(devices)} devices"
    return dict(
        q=np.asarray(res.q), first=first, steady=statistics.median(times), own=own
    ), settings


def pk_contenders(robot, text, link, targets, reps, threads):
    try:
        import pytorch_kinematics as pk
        import torch
    except ImportError as e:
        print(f"  skipped: pytorch_kinematics ({e}; see the docstring for its venv)")
        return {}, None
    if threads is not None:
        torch.set_num_threads(threads)
    chain = pk.build_serial_chain_from_urdf(stripped_urdf(text, joint_tags=("dynamics",)), link).to(
        dtype=torch.float64
    )
    names = chain.get_joint_parameter_names(exclude_fixed=True)
    if list(names) != list(robot.joint_names):
        print(f"  skipped: pytorch_kinematics (joints {names} != {robot.joint_names})")
        return {}, None
    lim = torch.tensor(np.stack([robot.limits.lower, robot.limits.upper], 1))
    T = torch.tensor(np.asarray(targets))
    settings = {
        "defaults": {},
        "tight": dict(
            pos_tolerance=TOL,
            rot_tolerance=TOL,
            max_iterations=100,
            early_stopping_any_converged=True,
        ),
    }
    out = {}
    for name, kw in settings.items():
        torch.manual_seed(0)
        ik = pk.PseudoInverseIK(chain, num_retries=N_STARTS, joint_limits=lim, **kw)
        times = []
        for _ in range(max(reps, 1)):
            t0 = time.perf_counter()
            sol = ik.solve(pk.Transform3d(matrix=T))
            times.append(time.perf_counter() - t0)
        # per target: a converged retry if any, else the smallest error
        score = sol.err_pos + sol.err_rot + 1e6 * (~sol.converged)
        best = torch.argmin(score, dim=1)
        q = sol.solutions[torch.arange(len(best)), best].numpy()
        own_fk = chain.forward_kinematics(torch.tensor(q)).get_matrix().numpy()
        tol = f"{ik.pos_tolerance:g} m/{ik.rot_tolerance:g} rad"
        label = (
            f"pytorch_kinematics PseudoInverseIK, {name} ({N_STARTS} retries, "
            f"<={ik.max_iterations} iters, tol {tol}, {torch.get_num_threads()} threads)"
        )
        out[label] = dict(
            q=q,
            first=None,
            steady=statistics.median(times),
            own=float(sol.converged_any.double().mean()),
            own_fk=own_fk,
        )
    return out, lambda q: chain.forward_kinematics(torch.tensor(q)).get_matrix().numpy()


def rtb_contenders(text, link, targets, sample):
    try:
        import roboticstoolbox as rtb
    except ImportError as e:
        print(f"  skipped: roboticstoolbox-python ({e}; see the docstring for its install)")
        return {}, None
    import warnings

    path = pathlib.Path(tempfile.mkdtemp()) / "robot.urdf"
    path.write_text(stripped_urdf(text, joint_tags=("dynamics",)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        robot = rtb.Robot.URDF(str(path))
    ets = robot.ets(end=link)  # built once, not per call
    out = {}
    for name, tol in (("defaults", 1e-6), ("tight", 5e-19)):
        q = np.empty((len(sample), robot.n))
        ok = np.empty(len(sample), bool)
        t0 = time.perf_counter()
        for k, i in enumerate(sample):
            s = ets.ik_LM(targets[i], tol=tol)
            q[k], ok[k] = s.q, s.success
        dt = time.perf_counter() - t0
        own_fk = np.stack([robot.fkine(qi, end=link).A for qi in q])
        label = (
            f"roboticstoolbox ik_LM, {name} (tol {tol:g} on E, ilimit 30, slimit 100, "
            f"per-call loop over {len(sample)})"
        )
        out[label] = dict(
            q=q,
            first=None,
            steady=dt * len(targets) / len(sample),
            own=float(ok.mean()),
            own_fk=own_fk,
        )
    return out, robot


def pin_contender(robot, text, link, targets, sample):
    try:
        import pinocchio as pin
    except ImportError as e:
        print(f"  skipped: Pinocchio ({e}; pip install -e .[test])")
        return {}
    model = pin.buildModelFromXML(stripped_urdf(text, joint_tags=("dynamics",)))
    data = model.createData()
    fid = model.getFrameId(link)
    if model.nq != robot.n_q:
        print(f"  skipped: Pinocchio (nq {model.nq} != {robot.n_q})")
        return {}
    # rbx coordinate k is Pinocchio's q[at[k]]
    at = np.array([model.joints[model.getJointId(name)].idx_q for name in robot.joint_names])
    q0 = np.empty(model.nq)
    q0[at] = 0.5 * (robot.limits.lower + robot.limits.upper)
    eps, it_max, dt, damp = 1e-10, 1000, 1e-1, 1e-12
    q_out = np.empty((len(sample), robot.n_q))
    ok = np.empty(len(sample), bool)
    t0 = time.perf_counter()
    for k, i in enumerate(sample):
        oMdes = pin.SE3(targets[i][:3, :3], targets[i][:3, 3])
        q = q0.copy()
        for _ in range(it_max):
            pin.framesForwardKinematics(model, data, q)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < eps:
                break
            J = pin.computeFrameJacobian(model, data, q, fid)
            J = -pin.Jlog6(iMd.inverse()) @ J
            v = -J.T @ np.linalg.solve(J @ J.T + damp * np.eye(6), err)
            q = pin.integrate(model, q, v * dt)
        q_out[k], ok[k] = q[at], np.linalg.norm(err) < eps
    dt_all = time.perf_counter() - t0
    label = (
        f"Pinocchio DLS example loop (damp 1e-12, step 0.1, <=1000 iters, 1 start, limits "
        f"ignored, per-call loop over {len(sample)})"
    )
    return {
        label: dict(
            q=q_out, first=None, steady=dt_all * len(targets) / len(sample), own=float(ok.mean())
        )
    }


def bench_robot(label, text, link, args):
    robot = rr.load_urdf(text)
    n, N = robot.n_q, args.targets
    rng = np.random.default_rng(0)
    q_star = rng.uniform(robot.limits.lower, robot.limits.upper, (N, n))
    judge = Judge(robot, link, np.zeros((N, 4, 4)))
    targets = judge.pose(q_star)
    judge.targets = targets
    print(f"\n{label}: n = {n}, link {link}, {N} targets", flush=True)
    results = {}
    for d in sorted({1, jax.device_count()}):
        res, settings = rbx_contender(robot, link, targets, args.reps, d)
        results[f"rbx solve_ik ({settings})"] = res
    pk_res, pk_fk = pk_contenders(robot, text, link, targets, args.reps, args.torch_threads)
    results.update(pk_res)
    if pk_fk is not None:  # the peer's model against the URDF
        print(f"  pytorch_kinematics FK vs URDF: {np.abs(pk_fk(q_star) - targets).max():.1e}")
    sample = np.arange(N) if args.peer_sample is None else np.arange(min(args.peer_sample, N))
    rtb_res, rtb_robot = rtb_contenders(text, link, targets, sample)
    results.update(rtb_res)
    results.update(pin_contender(robot, text, link, targets, sample))
    if rtb_robot is not None:  # the peer's model against the URDF
        Tq = np.stack([rtb_robot.fkine(q, end=link).A for q in q_star[:100]])
        print(f"  roboticstoolbox FK vs URDF (100 q*): {np.abs(Tq - targets[:100]).max():.1e}")
    rbx_rows = [r for k, r in results.items() if k.startswith("rbx")]
    ref1, ref_all = (N / rbx_rows[0]["steady"], N / rbx_rows[-1]["steady"])
    print(
        f"  {'solver':100s} {'first[s]':>8s} {'solves/s':>10s} {'own tol':>8s} "
        f"{'<=1e-9':>8s} {'own FK':>8s} {'rbx1/this':>9s} {'rbxN/this':>9s}"
    )
    for k, r in results.items():
        idx = None if len(r["q"]) == N else sample
        rate = N / r["steady"]
        ok = judge.success(r["q"], idx)
        own_fk = judge.success(r["q"], idx, r["own_fk"]) if "own_fk" in r else ok
        first = "-" if r["first"] is None else f"{r['first']:.2f}"
        print(
            f"  {k:100s} {first:>8s} {rate:10.3g} {r['own']:8.2%} {ok:8.2%} {own_fk:8.2%} "
            f"{ref1 / rate:9.2f} {ref_all / rate:9.2f}",
            flush=True,
        )
    return results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=10_000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--peer-sample", type=int, default=None, help="roboticstoolbox targets")
    ap.add_argument("--robots", nargs="*", default=None)
    ap.add_argument(
        "--torch-threads", type=int, default=None, help="torch.set_num_threads (default: torch's)"
    )
    args = ap.parse_args(argv)
    vers = {"jax": jax.__version__}
    for mod in ("torch", "pytorch_kinematics", "roboticstoolbox"):
        try:
            m = __import__(mod)
            vers[mod] = getattr(m, "__version__", "?")
        except ImportError:
            pass
    print(f"rbx robot IK benchmark  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    cpu = platform.processor() or platform.machine()
    print(f"{cpu}, {os.cpu_count()} cores, {jax.device_count()} devices; versions {vers}")
    print(f"success: within limits, <= {TOL:g} m and <= {TOL:g} rad (rbx FK of the URDF)")
    print(f"load average before: {os.getloadavg()}")
    for label, (text, link) in robot_texts().items():
        if args.robots and not any(r in label for r in args.robots):
            continue
        bench_robot(label, text, link, args)
        print(f"  load average: {os.getloadavg()}")


if __name__ == "__main__":
    main()
