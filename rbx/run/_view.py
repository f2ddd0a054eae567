"""``rbx view PATH``: a run's motion, or a robot model, in the browser (viser).

``PATH`` is a run directory (its ``motion.npz`` is played back; a run without one
shows its metrics and says why there is no motion), a ``.urdf`` file (the model
with a slider per joint, its visual geometry, link frames and joint axes) or an
MJCF ``.xml`` (the same, from the geoms MuJoCo compiles). The address to open is printed;
over SSH, forward the port first (``ssh -L 8080:localhost:8080 HOST``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

HELP = "show a run's motion or a URDF/MJCF model in the browser (needs rbx[viz])"


def add_arguments(p) -> None:
    p.add_argument("path", help="a run directory, a .urdf file or an MJCF .xml file")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080)")
    p.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="a folder to search for package:// meshes of a URDF; repeatable",
    )
    p.add_argument(
        "--floating-base", action="store_true", help="load a URDF with a free-flyer root joint"
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="serve for this long, then exit (default: until Ctrl-C)",
    )


def _say(message: str) -> None:
    print(f"rbx view: {message}", file=sys.stderr, flush=True)


def _metrics_markdown(run_dir: Path) -> str:
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError) as e:
        return f"metrics.json cannot be read ({e})"
    rows = [f"| {k} | {v} |" for k, v in metrics.items() if not isinstance(v, dict | list)]
    return "| metric | value |\n|---|---|\n" + "\n".join(rows)


def _serve_run(run_dir: Path, args):
    from .. import viz

    motion_path = run_dir / "motion.npz"
    problem = None
    if not motion_path.exists():
        problem = f"{run_dir} has no motion.npz (its experiment records no motion)"
    else:
        try:
            motion = viz.load_motion(motion_path)
        except viz.MotionFileError as e:
            problem = str(e)
    if problem is None:
        return viz.serve_motion(motion, host=args.host, port=args.port, title=run_dir.name)
    _say(problem + "; showing its metrics")
    text = f"**{run_dir.name}**\n\n{problem}\n\n{_metrics_markdown(run_dir)}"
    return viz.serve_markdown(text, host=args.host, port=args.port)


def _serve_model(path: Path, args):
    from .. import robots, viz

    if path.suffix.lower() == ".urdf":
        robot = robots.load_urdf(path, floating_base=args.floating_base)
        visuals = robots.urdf_visuals(path, package_dirs=args.package_dir)
    else:
        robot = robots.load_mjcf(path)
        visuals = robots.mjcf_visuals(path)
    if not visuals:
        _say(f"{path.name} has no visual geometry; showing the link frames and skeleton")
    server, messages = viz.serve_model(robot, visuals=visuals, host=args.host, port=args.port)
    for m in messages:
        _say(m)
    return server


def view(args) -> int:
    """Serve ``args.path`` until Ctrl-C (or ``--seconds``); 2 for a path that is none of a
    run directory, a URDF or an MJCF file, 1 when viser is not installed."""
    from ..robots import ModelError
    from ._config import ConfigError

    path = Path(args.path)
    try:
        if path.is_dir():
            server = _serve_run(path, args)
        elif path.is_file() and path.suffix.lower() in (".urdf", ".xml", ".mjcf"):
            server = _serve_model(path, args)
        else:
            what = "does not exist" if not path.exists() else "is not a run directory or model"
            raise ConfigError(
                f"{path} {what}: rbx view takes a run directory, a .urdf or an MJCF .xml"
            )
    except ImportError as e:
        print(f"rbx: error: {e}", file=sys.stderr)
        return 1
    except (ModelError, OSError) as e:
        raise ConfigError(f"{path}: {e}") from None
    from ..viz import address

    url = address(server)
    _say(f"open {url}  (over SSH: ssh -L {args.port}:localhost:{args.port} HOST)")
    try:
        if args.seconds is None:
            while True:
                time.sleep(3600)
        time.sleep(args.seconds)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
