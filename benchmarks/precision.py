"""What single precision costs: every shipped experiment's metrics in float32 and float64.

Runs each config in ``configs/`` twice in fresh processes (``rbx run CONFIG
--set precision=float32`` and ``=float64``), reads both ``metrics.json`` and
compares every numeric metric (timings excluded) side by side: the relative
difference ``|m32 − m64| / max(|m64|, floor)`` with ``floor = 1e-6`` (a metric
that is ~0 in float64, e.g. an energy drift, is compared in absolute terms).
An experiment whose float32 metrics differ by more than ``--rtol`` (default
1e-3) anywhere is listed with its worst keys. Booleans and strings must agree
exactly; a metric present in one run only is reported.

Run: ``.venv/bin/python benchmarks/precision.py [--rtol 1e-3] [CONFIG ...]``
(about 10–20 minutes for all shipped configs on 2 cores). Prints a Markdown
table and one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMING = re.compile(
    r"(^|\.)(\w*time_s|\w*elapsed\w*|\w*compile\w*|\w*per_s|steady_state_s|first_call_s)$"
)
FLOOR = 1e-6


def flat_metrics(metrics: dict) -> dict:
    """Dotted key -> leaf value; timings removed."""
    out = {}

    def walk(obj, key):
        if isinstance(obj, dict):
            for k, v in obj.items():
                walk(v, f"{key}.{k}" if key else str(k))
        elif isinstance(obj, list):
            for i, v in enumerate(obj):
                walk(v, f"{key}[{i}]")
        elif not TIMING.search(key) and key != "float32_warning":
            out[key] = obj

    walk(metrics, "")
    return out


def compare(m32: dict, m64: dict) -> list[tuple[str, float, object, object]]:
    """(key, relative difference, float32 value, float64 value), worst first."""
    a, b = flat_metrics(m32), flat_metrics(m64)
    rows = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key, "(absent)"), b.get(key, "(absent)")
        if (
            isinstance(x, bool)
            or isinstance(y, bool)
            or not all(isinstance(v, int | float) for v in (x, y))
        ):
            rows.append((key, 0.0 if x == y else math.inf, x, y))
            continue
        rows.append((key, abs(x - y) / max(abs(y), FLOOR), x, y))
    return sorted(rows, key=lambda r: -r[1])


def _run(config: Path, precision: str, out: Path, cache: Path) -> dict:
    code = "from rbx.run import console_main; console_main()"
    args = ["run", str(config), "--set", f"precision={precision}", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args, "--compile-cache", str(cache)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        return {"__error__": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    run_dir = Path(proc.stderr.split("rbx: wrote ")[-1].split()[0])
    return json.loads((run_dir / "metrics.json").read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-3)
    args = ap.parse_args()
    configs = args.configs or sorted((ROOT / "configs").glob("*.toml"))
    work = Path(tempfile.mkdtemp(prefix="rbx-precision-"))
    report = {}
    try:
        for cfg in configs:
            t0 = time.perf_counter()
            m64 = _run(cfg, "float64", work / "runs", work / "cache")
            m32 = _run(cfg, "float32", work / "runs", work / "cache")
            if "__error__" in m64 or "__error__" in m32:
                report[cfg.stem] = {"error": m32.get("__error__") or m64.get("__error__")}
                continue
            rows = compare(m32, m64)
            worst = [r for r in rows if r[1] > args.rtol]
            report[cfg.stem] = {
                "metrics": len(rows),
                "max_rel_diff": rows[0][1] if rows else 0.0,
                "beyond_rtol": [
                    {"key": k, "rel": r, "float32": x, "float64": y} for k, r, x, y in worst[:5]
                ],
                "n_beyond_rtol": len(worst),
                "seconds": round(time.perf_counter() - t0, 1),
            }
            print(cfg.stem, json.dumps(report[cfg.stem]), file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"\n| config | metrics | max rel. diff | beyond rtol={args.rtol:g} (worst) |")
    print("|---|---|---|---|")
    for name, r in report.items():
        if "error" in r:
            print(f"| {name} | – | – | run failed: {r['error']} |")
            continue
        worst = "; ".join(
            f"`{w['key']}` {w['float32']!r} vs {w['float64']!r}" for w in r["beyond_rtol"][:2]
        )
        print(
            f"| {name} | {r['metrics']} | {r['max_rel_diff']:.1e} | {r['n_beyond_rtol']}"
            f"{': ' + worst if worst else ''} |"
        )
    print(json.dumps({"rtol": args.rtol, "report": report, "loadavg": os.getloadavg()}))


if __name__ == "__main__":
    main()
