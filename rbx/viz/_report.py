"""The run report: one self-contained ``index.html`` per run directory.

The page shows the run's name and status, its resolved config, metrics,
provenance, figures (embedded, so the file works alone) and arrays (names,
shapes and dtypes, read from the ``.npz`` headers without loading them), and
plays the run's ``motion.npz`` in 3-D when there is one: a slider over time,
play/pause, speed, one or all trajectories, drag to orbit, wheel to zoom. It
loads nothing from the network, so it can be mailed or attached to a paper.
Whatever cannot be read (a missing or malformed file) is named on the page and
the rest is still shown.
"""

from __future__ import annotations

import base64
import html
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from ..core.internal import write_atomic
from ._motion import Motion, MotionFileError, load_motion
from ._page import SCRIPT, STYLE

CANVAS_SIZE = (900, 560)
"""The playback canvas, (width, height) [px]."""
MAX_EMBEDDED_FIGURE_BYTES = 8_000_000
"""Figures are embedded while their total size stays below this; later ones are linked."""
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#17becf")
"""Trajectory colours, in batch order (magenta is kept for the marked point)."""


def z_up(points, up: str) -> np.ndarray:
    """Points ``(…, 3)`` in z-up coordinates: unchanged for ``up="z"``, (x, −z, y) for "y"."""
    p = np.asarray(points, float)
    return p if up == "z" else np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def default_camera(motion: Motion) -> dict:
    """The page's first view of ``motion`` (:func:`camera_for` of all its points)."""
    return camera_for(motion.points, motion.up)


def camera_for(points, up: str) -> dict:
    """A view of points ``(…, 3)`` [m]: looking at the centre of their bounding box from far
    enough that the box fits (fov 40°); z-up from yaw −60°, pitch 20°, y-up (the planar
    systems) face on (yaw −90°, pitch 0°)."""
    p = z_up(np.asarray(points, float).reshape(-1, 3), up)
    p = p[np.all(np.isfinite(p), axis=1)]
    lo, hi = (p.min(0), p.max(0)) if len(p) else (np.zeros(3), np.zeros(3))
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.05)
    fov = 40.0
    target = 0.5 * (lo + hi)
    if up == "y":  # back to the points' own coordinates: (x, y, z) = (x', z', −y')
        target = np.array([target[0], target[2], -target[1]])
    yaw, pitch = (-60.0, 20.0) if up == "z" else (-90.0, 0.0)
    distance = 1.15 * radius / math.sin(math.radians(fov / 2))
    return dict(target=[float(x) for x in target], distance=distance, yaw=yaw, pitch=pitch, fov=fov)


def camera_eye(camera: dict, up: str) -> np.ndarray:
    """Where the camera sits, in the motion's own coordinates, shape ``(3,)`` [m]:
    target + d·(cos β cos α, cos β sin α, sin β) in z-up coordinates (:mod:`rbx.viz._page`)."""
    a, b = math.radians(camera["yaw"]), math.radians(camera["pitch"])
    e = np.array([math.cos(b) * math.cos(a), math.cos(b) * math.sin(a), math.sin(b)])
    eye = z_up(np.asarray(camera["target"], float), up) + camera["distance"] * e
    return eye if up == "z" else np.array([eye[0], eye[2], -eye[1]])


def project(points, camera: dict, up: str, size=CANVAS_SIZE) -> np.ndarray:
    """Canvas pixel coordinates (u, v) of world points ``(…, 3)`` [m] under the page's
    camera (:mod:`rbx.viz._page`), shape ``(…, 2)``; NaN behind the eye."""
    W, H = size
    a, b = math.radians(camera["yaw"]), math.radians(camera["pitch"])
    e = np.array([math.cos(b) * math.cos(a), math.cos(b) * math.sin(a), math.sin(b)])
    f = -e
    r = np.array([f[1], -f[0], 0.0])
    r /= np.linalg.norm(r) or 1.0
    u = np.cross(r, f)
    d = z_up(points, up) - z_up(np.asarray(camera["target"], float), up)
    z = d @ f + camera["distance"]
    s = (H / 2) / math.tan(math.radians(camera["fov"]) / 2) / np.where(z > 1e-6, z, np.nan)
    return np.stack([W / 2 + s * (d @ r), H / 2 - s * (d @ u)], axis=-1)


def _rounded(a: np.ndarray, digits: int = 5) -> list:
    flat = np.round(np.asarray(a, float).reshape(-1), digits)
    return [None if not math.isfinite(x) else float(x) for x in flat.tolist()]


def motion_json(motion: Motion, *, camera: dict | None = None) -> dict:
    """What the page's script reads: the motion (positions rounded to 10 µm, non-finite
    as null), the camera and the colours."""
    p = z_up(motion.points.reshape(-1, 3), motion.up)
    p = p[np.all(np.isfinite(p), axis=1)]
    ground = None
    if motion.up == "z" and len(p):
        lo, hi = p.min(0), p.max(0)
        span = max(float(np.max(hi[:2] - lo[:2])), 0.2)
        c = 0.5 * (lo + hi)
        ground = dict(
            min=[c[0] - span, c[1] - span],
            max=[c[0] + span, c[1] + span],
            n=10,
            height=float(min(0.0, lo[2])),
        )
    return dict(
        t=_rounded(motion.t, 6),
        points=[_rounded(motion.points[b]) for b in range(motion.shape[0])],
        segments=motion.segments.tolist(),
        names=list(motion.names),
        labels=list(motion.labels),
        up=motion.up,
        marked=motion.marked,
        arrows=None
        if motion.arrows is None
        else [_rounded(motion.arrows[b]) for b in range(motion.shape[0])],
        camera=camera or default_camera(motion),
        colours=list(COLOURS),
        ground=ground,
        trail=True,
    )


def _esc(x) -> str:
    return html.escape(str(x))


def _flatten(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            yield from _flatten(v, key)
        else:
            yield key, v


def _value(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list) and len(v) > 12:
        return f"[{', '.join(_value(x) for x in v[:12])}, … ({len(v)} values)]"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _table(rows) -> str:
    body = "".join(f"<tr><td>{_esc(k)}</td><td>{_esc(_value(v))}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def _read_json(path: Path, problems: list) -> dict | None:
    if not path.is_file():
        problems.append(f"{path.name} is missing")
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        problems.append(f"{path.name} is not valid JSON ({e})")
        return None
    if not isinstance(data, dict):
        problems.append(f"{path.name} does not hold a JSON object")
        return None
    return data


def npz_contents(path: Path) -> list[tuple[str, str, str]]:
    """(array name, shape, dtype) for each array of an ``.npz``, from its headers alone."""
    out = []
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with z.open(info) as f:
                version = np.lib.format.read_magic(f)
                read = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read(f)
            out.append((info.filename.removesuffix(".npy"), str(shape), str(dtype)))
    return out


def report_html(run_dir: str | Path, *, title: str | None = None, status: str | None = None) -> str:
    """The report page of a run directory (module docstring), as text.

    ``title`` defaults to ``<experiment>/<run name>`` from the path and ``status`` to what
    the directory's name and files say (done, failed, unfinished, incomplete)."""
    run_dir = Path(run_dir)
    problems: list[str] = []
    parts: list[str] = []
    metrics = _read_json(run_dir / "metrics.json", problems)
    prov = _read_json(run_dir / "provenance.json", problems)
    name = run_dir.name
    if status is None:
        status = "failed" if "-failed" in name else ("unfinished" if ".partial" in name else "done")
        if metrics is None and status == "done":
            status = "incomplete"
    title = title or f"{run_dir.parent.name} / {name}"
    parts.append(f"<h1>{_esc(title)}</h1>")
    summary = [("status", status)]
    if prov:
        summary += [
            (k, prov[k])
            for k in (
                "rbx_version",
                "jax_version",
                "precision",
                "seed",
                "started",
                "wall_time_s",
                "platform",
            )
            if k in prov
        ]
        git = prov.get("git") or {}
        if git.get("commit"):
            summary.append(("git", git["commit"][:12] + (" (dirty)" if git.get("dirty") else "")))
    parts.append(_table(summary))

    motion_part = ""
    motion_path = run_dir / "motion.npz"
    if motion_path.exists():
        try:
            motion = load_motion(motion_path)
            data = json.dumps(motion_json(motion), separators=(",", ":")).replace("</", "<\\/")
            B, T = motion.source_shape
            note = ""
            if (B, T) != motion.shape[:2]:
                note = (
                    f"<p>Showing {motion.shape[0]} of {B} trajectories and {motion.shape[1]} "
                    f"of {T} instants (evenly spaced).</p>"
                )
            W, H = CANVAS_SIZE
            motion_part = (
                "<h2>Motion</h2>" + note + f'<canvas id="player" width="{W}" height="{H}"></canvas>'
                '<div id="controls"><button id="play">play</button>'
                '<input id="frame" type="range" min="0" value="0" step="1">'
                '<span id="time"></span><select id="speed"><option value="0.25">0.25×</option>'
                '<option value="1" selected>1×</option><option value="4">4×</option></select>'
                '<select id="which"><option value="-1">all trajectories</option></select>'
                '<button id="reset">reset view</button></div>'
                "<p class=legend>drag to orbit, wheel to zoom; "
                '<span><span class="swatch" style="background:#ff00ff"></span>'
                f"{_esc(motion.names[motion.marked]) if motion.marked >= 0 else ''}</span></p>"
                f'<script type="application/json" id="rbx-motion">{data}'
                "</script>"
            )
        except MotionFileError as e:
            problems.append(str(e))
    parts.append(motion_part)

    if metrics is not None:
        parts.append("<h2>Metrics</h2>" + _table(list(_flatten(metrics))))

    figures = sorted(run_dir.glob("*.png"))
    if figures:
        parts.append("<h2>Figures</h2>")
        used = 0
        for fig in figures:
            try:
                raw = fig.read_bytes()
            except OSError as e:
                problems.append(f"{fig.name} cannot be read ({e})")
                continue
            if used + len(raw) <= MAX_EMBEDDED_FIGURE_BYTES:
                src = "data:image/png;base64," + base64.b64encode(raw).decode()
                used += len(raw)
            else:
                src = _esc(fig.name)
            parts.append(
                f'<div class="figure"><p>{_esc(fig.name)}</p>'
                f'<img alt="{_esc(fig.name)}" src="{src}"></div>'
            )

    config = run_dir / "config.toml"
    if config.is_file():
        parts.append(f"<h2>Config</h2><pre>{_esc(config.read_text())}</pre>")
    else:
        problems.append("config.toml is missing")

    arrays = []
    for f in sorted(run_dir.rglob("*.npz")):
        try:
            arrays += [
                (f"{f.relative_to(run_dir)}: {k}", f"{s} {d}") for k, s, d in npz_contents(f)
            ]
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            problems.append(f"{f.relative_to(run_dir)} cannot be read ({e})")
    if arrays:
        parts.append("<h2>Arrays</h2>" + _table(arrays))
    if prov:
        parts.append(f"<h2>Provenance</h2><pre>{_esc(json.dumps(prov, indent=2))}</pre>")

    warn = "".join(f"<p class=warn>{_esc(p)}</p>" for p in problems)
    return (
        "<!doctype html><html lang=en><head><meta charset=utf-8>"
        f"<title>{_esc(title)}</title><style>{STYLE}</style></head><body>"
        f"<pre id=errors></pre>{warn}{''.join(parts)}<script>{SCRIPT}</script></body></html>"
    )


def write_report(run_dir: str | Path, **kw) -> Path:
    """Write ``<run_dir>/index.html`` (:func:`report_html`, keywords passed on) atomically
    and return its path; the page is made from the run's files, so writing it again
    replaces it."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir} is not a run directory")
    return write_atomic(run_dir / "index.html", report_html(run_dir, **kw).encode())
