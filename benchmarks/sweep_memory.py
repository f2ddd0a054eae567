"""Peak memory and rate of a huge checkpointed sweep (results streamed to disk).

Pendulum, RK4, ``--steps`` steps of dt = 0.01 s, ``--states`` initial states
crossed with ``--rollouts / --states`` damping values, a per-rollout running
reduction (the peak speed max |q̇| along the rollout), final states and the
reduction streamed through a :class:`rbx.sim.SweepStore` into ``--dir``; a
progress line (rate, time left) on stderr. Afterwards the result is read back
block by block (plain file reads, no memory map) to count the rollouts that
settled near a hanging equilibrium. Prints one JSON line: wall time, rate,
peak resident memory (``ru_maxrss``, the whole process: JAX runtime,
compiled code, chunk buffers), disk use, load average.

Run: ``.venv/bin/python benchmarks/sweep_memory.py --rollouts 1000000``
(``--rollouts 100000000`` for the full 10⁸ run, 10–20 minutes on 2 cores).
``--overhead`` instead times, in one process after one compile, the same sweep
in memory, through a store, and through a store interrupted after half of its
chunks and then resumed (and checks that the result is identical).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _use_all_cores():
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        n = len(os.sched_getaffinity(0))
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}"
        ).strip()


def _settled_count(path: Path, *, block_rows: int = 1 << 20) -> tuple[int, int]:
    """Rollouts whose final |q̇| < 0.5 rad/s, reading leaf-1.npy (q̇) in blocks."""
    import numpy as np

    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        read = {(1, 0): np.lib.format.read_array_header_1_0}.get(
            version, np.lib.format.read_array_header_2_0
        )
        shape, _, dtype = read(f)
        rows, settled = int(np.prod(shape[:-1])), 0
        width = int(shape[-1])
        done = 0
        while done < rows:
            n = min(block_rows, rows - done)
            block = np.fromfile(f, dtype=dtype, count=n * width)
            settled += int(np.count_nonzero(np.abs(block) < 0.5))
            done += n
    return settled, rows


class _StopAfter:
    """Stop flag: on once ``k`` chunk files are in the store (a simulated interruption)."""

    def __init__(self, store_path: Path, k: int):
        self.dir, self.k = store_path / "chunks", k

    def is_set(self):
        return self.dir.is_dir() and sum(1 for _ in self.dir.glob("chunk-*.npz")) >= self.k


def overhead(args):
    """Time the same sweep in memory, through a store, and interrupted at half + resumed."""
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jax.numpy as jnp
    import numpy as np

    import rbx
    from rbx.systems import pendulum

    side = int(round(args.states**0.5))
    s = rbx.sim.grid_states([-3.0, 3.0], [-6.0, 6.0], (side, args.states // side), dtype=args.dtype)
    damping = np.linspace(0.05, 2.0, args.rollouts // args.states)
    root = Path(tempfile.mkdtemp(prefix="rbx-resume-overhead-"))
    n_chunks = -(-args.rollouts // args.chunk_size)

    def peak_speed(params, carry, state, t):
        return jnp.maximum(carry, jnp.abs(state.qd[0]))

    def go(store=None):
        return rbx.sweep(
            pendulum.system,
            pendulum.Params(),
            s.q,
            s.qd,
            dt=0.01,
            steps=args.steps,
            params_batch={"damping": damping},
            reduce=peak_speed,
            init=jnp.zeros((), args.dtype),
            chunk_size=args.chunk_size,
            checkpoint=store,
        )

    go()  # compile once
    times = {"in_memory": [], "store": [], "interrupted_half": [], "resume": []}
    for rep in range(args.reps):
        t0 = time.perf_counter()
        ref = go()
        times["in_memory"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        go(rbx.sim.SweepStore(root / f"full-{rep}"))
        times["store"].append(time.perf_counter() - t0)
        path = root / f"half-{rep}"
        t0 = time.perf_counter()
        try:
            go(rbx.sim.SweepStore(path, stop=_StopAfter(path, n_chunks // 2)))
        except rbx.sim.SweepInterrupted:
            pass
        times["interrupted_half"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = go(rbx.sim.SweepStore(path))
        times["resume"].append(time.perf_counter() - t0)
        assert np.array_equal(res.q, ref.q) and np.array_equal(res.carry, ref.carry)
    shutil.rmtree(root, ignore_errors=True)
    med = {k: round(sorted(v)[len(v) // 2], 3) for k, v in times.items()}
    print(
        json.dumps(
            {
                "rollouts": args.rollouts,
                "chunks": n_chunks,
                "median_s": med,
                "store_overhead": round(med["store"] / med["in_memory"] - 1, 3),
                "interrupted_plus_resume_over_store": round(
                    (med["interrupted_half"] + med["resume"]) / med["store"] - 1, 3
                ),
                "identical": True,
                "devices": len(jax.devices()),
                "loadavg": os.getloadavg(),
            }
        )
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollouts", type=int, default=1_000_000)
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--chunk-size", type=int, default=65536)
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float64")
    ap.add_argument("--dir", default=None, help="store directory (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the store afterwards")
    ap.add_argument(
        "--overhead",
        action="store_true",
        help="instead: time in-memory vs store vs interrupted-at-half + resume (same process)",
    )
    ap.add_argument("--reps", type=int, default=3, help="repetitions for --overhead")
    args = ap.parse_args()
    if args.rollouts % args.states:
        ap.error("--rollouts must be a multiple of --states")
    _use_all_cores()
    if args.overhead:
        return overhead(args)

    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jax.numpy as jnp
    import numpy as np

    import rbx
    from rbx.systems import pendulum

    side = int(round(args.states**0.5))
    s = rbx.sim.grid_states([-3.0, 3.0], [-6.0, 6.0], (side, args.states // side), dtype=args.dtype)
    damping = np.linspace(0.05, 2.0, args.rollouts // args.states)
    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="rbx-sweep-memory-"))
    store = rbx.sim.SweepStore(root / "store")
    bar = rbx.sim.Progress(args.rollouts, desc="sweep", unit="traj", interval=30.0)

    def peak_speed(params, carry, state, t):
        return jnp.maximum(carry, jnp.abs(state.qd[0]))

    t0 = time.perf_counter()
    rbx.sweep(
        pendulum.system,
        pendulum.Params(),
        s.q,
        s.qd,
        dt=0.01,
        steps=args.steps,
        params_batch={"damping": damping},
        reduce=peak_speed,
        init=jnp.zeros((), args.dtype),
        chunk_size=args.chunk_size,
        checkpoint=store,
        progress=bar,
    )
    bar.close()
    wall = time.perf_counter() - t0
    rss_sweep = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    settled, rows = _settled_count(store.result_dir / "leaf-1.npy")
    disk = sum(p.stat().st_size for p in store.path.rglob("*") if p.is_file())
    print(
        json.dumps(
            {
                "rollouts": args.rollouts,
                "steps": args.steps,
                "dtype": args.dtype,
                "chunk_size": args.chunk_size,
                "devices": len(jax.devices()),
                "wall_s": round(wall, 1),
                "rollouts_per_s": round(args.rollouts / wall),
                "peak_rss_MB_after_sweep": round(rss_sweep),
                "peak_rss_MB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                "store_MB": round(disk / 2**20),
                "settled_fraction": settled / rows,
                "loadavg": os.getloadavg(),
                "jax": jax.__version__,
            }
        )
    )
    if not args.keep and not args.dir:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
