"""First-call time of ``rbx run`` with a cold and a warm persistent compilation cache.

For every config given (default: the main job ``pendulum_phase_portrait`` and
the slowest shipped experiment, ``identify_dfki_pendulum``), runs ``rbx run``
in fresh processes: once with ``--no-compile-cache``, once with an empty cache
directory (cold: compiles and stores), once more with the same directory
(warm: loads the compiled programs). The runs are interleaved over the configs
so machine load affects them alike. Prints the process wall time and the run's
own ``wall_time_s`` (experiment only, without interpreter start and imports).

Run: ``.venv/bin/python benchmarks/warm_start.py [CONFIG ...]``
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["configs/pendulum_phase_portrait.toml", "configs/identify_dfki_pendulum.toml"]


def _run(config: str, out: Path, cache: list[str]) -> dict:
    code = "from rbx.run import console_main; console_main()"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code, "run", config, "--out", str(out), *cache],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{config} failed:\n{proc.stderr[-3000:]}")
    metrics = json.loads(proc.stdout)
    return {"process_s": round(wall, 1), "run_s": round(metrics["wall_time_s"], 1)}


def main():
    configs = sys.argv[1:] or DEFAULT
    work = Path(tempfile.mkdtemp(prefix="rbx-warm-start-"))
    caches = {c: work / f"cache-{i}" for i, c in enumerate(configs)}
    rows = {c: {} for c in configs}
    try:
        for label in ("no_cache", "cold", "warm"):
            for c in configs:
                flags = (
                    ["--no-compile-cache"]
                    if label == "no_cache"
                    else [
                        "--compile-cache",
                        str(caches[c]),
                    ]
                )
                rows[c][label] = _run(c, work / "runs", flags)
                print(c, label, rows[c][label], file=sys.stderr, flush=True)
        for c in configs:
            size = sum(p.stat().st_size for p in caches[c].rglob("*") if p.is_file())
            rows[c]["cache_MB"] = round(size / 2**20, 1)
        print(json.dumps({"runs": rows, "loadavg": os.getloadavg()}, indent=1))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
