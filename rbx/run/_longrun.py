"""Long runs from the command line: resume, Ctrl-C, several processes, compile cache.

- **Resume.** ``rbx run --resume RUN_DIR`` reopens a run directory left by a
  killed or interrupted run (the hidden ``.<stem>.partial-…`` name or
  ``<stem>-failed``), checks that the config resolves exactly as the one the
  run started with (kept as ``.config.original.toml`` next to
  ``config.toml``; an edited ``config.toml`` is refused, naming the keys,
  before anything is touched), keeps its sweep stores (``sweeps/<label>/``,
  see :class:`rbx.sim.SweepStore`) and runs the experiment again: every
  checkpointed sweep computes only its missing chunks; the rest (plots,
  metrics) is recomputed. The earlier outputs are set aside in
  ``.resume-previous/`` meanwhile: removed when the resumed run succeeds, put
  back when it fails.
- **Ctrl-C.** While a checkpointed sweep computes, the first SIGINT lets
  the chunks in flight finish and be written, then the run stops with status
  130 and says how to resume; a second SIGINT (or one outside a sweep)
  stops at once.
- **Compile cache.** JAX's persistent compilation cache, switched on here
  (the CLI) and never by importing rbx.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sys
import threading
from pathlib import Path

from ..sim import SweepStore
from ._config import ConfigError

_PARTIAL_RE = re.compile(r"^\.(?P<stem>.+)\.partial-[^/]+$")
_FAILED_RE = re.compile(r"^(?P<stem>.+)-failed(-\d+)?$")
ORIGINAL_CONFIG = ".config.original.toml"  # config.toml as the run started (never edited)
PREVIOUS = ".resume-previous"  # the earlier outputs, while a resumed run recomputes them
KEEP_ON_RESUME = ("config.toml", ORIGINAL_CONFIG, "sweeps", PREVIOUS)


# ------------------------------------------------------------------ resume


def run_dir_stem(path: str | Path) -> str:
    """The final name ``<YYYYmmdd-HHMMSS>-<name>`` of a partial or failed run directory."""
    path = Path(path)
    for pattern in (_PARTIAL_RE, _FAILED_RE):
        m = pattern.match(path.name)
        if m:
            return m.group("stem")
    raise ConfigError(
        f"--resume {path}: not an unfinished run directory (expected a '.<stem>.partial-…' "
        "or '<stem>-failed' directory; a finished run has nothing to resume)"
    )


def check_resumable(path: str | Path) -> Path:
    """The run directory, after checking it exists and holds its ``config.toml``."""
    path = Path(path)
    if not path.is_dir():
        raise ConfigError(f"--resume {path}: no such run directory")
    run_dir_stem(path)
    if not (path / "config.toml").is_file():
        raise ConfigError(f"--resume {path}: config.toml is missing, cannot resume")
    return path


def config_difference(
    stored: dict,
    resolved: dict,
    prefix: str = "",
    *,
    labels: tuple[str, str] = ("in the run", "now"),
) -> list[str]:
    """Dotted keys whose values differ between two resolved configs, with both values."""
    out = []
    for key in sorted(set(stored) | set(resolved)):
        a, b = stored.get(key, "(absent)"), resolved.get(key, "(absent)")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_difference(a, b, f"{prefix}{key}.", labels=labels)
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} {labels[0]}, {b!r} {labels[1]}")
    return out


def _remove(p: Path):
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink()


def set_aside_for_resume(path: Path) -> Path:
    """Move what a run wrote besides its config and sweep stores into ``PREVIOUS``.

    The resumed run writes those files again; :func:`restore_previous` puts the
    earlier ones back if it fails, :func:`drop_previous` removes them once it has
    succeeded. Left over from a resume that was killed, ``PREVIOUS`` already holds
    the outputs from before it, and what that resume wrote is removed instead.
    """
    held = path / PREVIOUS
    held.mkdir(exist_ok=True)
    for p in path.iterdir():
        if p.name in KEEP_ON_RESUME:
            continue
        if os.path.lexists(held / p.name):
            _remove(p)
        else:
            os.replace(p, held / p.name)
    return held


def restore_previous(path: Path):
    """Put the outputs set aside by :func:`set_aside_for_resume` back (the resume failed)."""
    held = path / PREVIOUS
    if not held.is_dir():
        return
    for p in held.iterdir():
        if os.path.lexists(path / p.name):
            _remove(path / p.name)
        os.replace(p, path / p.name)
    held.rmdir()


def drop_previous(path: Path):
    """Remove the outputs set aside for a resume (it succeeded and wrote them again)."""
    shutil.rmtree(path / PREVIOUS, ignore_errors=True)


def resume_command(path: Path) -> str:
    return f"rbx run --resume {path}"


# ------------------------------------------------------------------ Ctrl-C


class StopOnInterrupt:
    """SIGINT handling for a run: finish the chunks in flight, then stop.

    Use as a context manager around the run (main thread only). Sweeps get
    ``stop=self.event`` through :func:`sweep_store`; while one of them is
    computing, SIGINT sets the event (the sweep then raises
    :class:`rbx.sim.SweepInterrupted`); otherwise, or on a second SIGINT, it
    raises :class:`KeyboardInterrupt` at once.
    """

    def __init__(self, stream=None):
        self.event = threading.Event()
        self.stores: list[SweepStore] = []
        self.stream = sys.stderr if stream is None else stream
        self._previous = None

    def _handle(self, signum, frame):
        from ..sim.internal import process_count

        # Several processes cannot agree on where to stop: stop at once (resume from the chunks).
        if self.event.is_set() or not any(s.active for s in self.stores) or process_count() > 1:
            raise KeyboardInterrupt
        self.event.set()
        print(
            "rbx: interrupt: finishing the chunks in flight and writing them, then stopping "
            "(press Ctrl-C again to stop at once)",
            file=self.stream,
            flush=True,
        )

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def sweep_store(run, label: str, *, stop: StopOnInterrupt | None = None) -> SweepStore:
    """A :class:`~rbx.sim.SweepStore` for ``run`` at ``<run>/sweeps/<label>``."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", label) or label.startswith("."):
        raise ValueError(f"sweep_store: label {label!r} must be a plain file name")
    root = getattr(run, "store_root", None) or Path(run.path) / "sweeps"
    store = SweepStore(Path(root) / label, stop=None if stop is None else stop.event, log=run.log)
    if stop is not None:
        stop.stores.append(store)
    return store


def interrupted_message(err: BaseException, run_dir: Path | None) -> str:
    """The status line for an interrupted run."""
    from ..sim import SweepInterrupted

    what = "rbx: interrupted"
    if isinstance(err, SweepInterrupted):
        what += f" after writing {err.done}/{err.total} chunks of {err.store.path.name}"
    if run_dir is not None:
        what += f"; partial run kept in {run_dir}; continue it with: {resume_command(run_dir)}"
    return what


# ------------------------------------------------------------ compile cache


def default_compile_cache_dir() -> Path:
    """``$RBX_COMPILE_CACHE``, else ``$XDG_CACHE_HOME/rbx/jax``, else ``~/.cache/rbx/jax``."""
    if os.environ.get("RBX_COMPILE_CACHE"):
        return Path(os.environ["RBX_COMPILE_CACHE"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rbx" / "jax"


def enable_compile_cache(path: str | Path, *, min_compile_time_s: float = 0.0):
    """Turn on JAX's persistent compilation cache in ``path`` (call before compiling).

    Compiled executables are stored on disk, keyed by the computation, the
    JAX/XLA version, the backend and its flags, so a later process compiling
    the same function loads it instead. Programs whose compilation takes less
    than ``min_compile_time_s`` are not stored.
    """
    import jax

    path = Path(path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


# ------------------------------------------------------ opening a run directory


def check_same_config(run_dir: Path, resolved: dict, dumps_toml, read_toml):
    """Raise :class:`ConfigError` unless ``resolved`` equals the config the run started with.

    That is ``.config.original.toml`` (written with ``config.toml`` when the run
    starts; runs written before it existed have only ``config.toml``). An edited
    ``config.toml`` is refused first, naming each key that differs from the
    original. Nothing in the run directory is touched.
    """
    import tomllib

    stored = read_toml(run_dir / "config.toml")
    original_path = run_dir / ORIGINAL_CONFIG
    original = read_toml(original_path) if original_path.is_file() else stored
    edited = config_difference(
        original, stored, labels=("when the run started", "in its config.toml")
    )
    if edited:
        raise ConfigError(
            f"--resume {run_dir}: config.toml was edited after the run started "
            f"({'; '.join(edited)}); a resumed run continues the computation it began. "
            f"Undo the edit (the original is {original_path}), or start a new run from the "
            f"edited config (rbx run {run_dir / 'config.toml'})"
        )
    diff = config_difference(original, tomllib.loads(dumps_toml(resolved)))
    if diff:
        raise ConfigError(
            f"--resume {run_dir}: the config resolves differently from the run's config.toml "
            f"({'; '.join(diff)}); resume with the same config and --set values, or start a "
            "new run"
        )


def check_output_root(out) -> Path:
    """``out`` as a Path, after checking that run directories can be created under it.

    Raises :class:`ConfigError` naming the path when ``out`` or one of its
    existing ancestors is not a directory, or when the nearest existing one is
    not writable.
    """
    out = Path(out)
    p = out
    while not os.path.lexists(p) and p.parent != p:
        p = p.parent
    if os.path.lexists(p) and not p.is_dir():
        what = "is" if p == out else f"lies under {p}, which is"
        raise ConfigError(
            f"--out {out}: {what} {'a file' if p.is_file() else 'not a directory'}, not a "
            "directory; choose another --out"
        )
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: cannot create directories in {p} (permission denied)")
    return out


def open_run(run_class, out, settings, resume: Path | None):
    """The :class:`~rbx.run.Run` of this process: new, or reopened with ``resume``.

    With several processes, process 0 owns the run directory; the others
    write their (identical) files to a scratch directory that is removed at
    the end, and their sweep stores to process 0's ``sweeps/``.
    """
    import tempfile

    from ..sim import _distributed as dist

    kw = dict(seed=settings.seed, precision=settings.precision)
    primary = dist.process_index() == 0
    if primary:
        run = run_class(out, settings.experiment, settings.name, resume=resume, **kw)
        if resume is not None:
            set_aside_for_resume(run.path)
            run.files.append("config.toml")
            if (run.path / ORIGINAL_CONFIG).is_file():
                run.files.append(ORIGINAL_CONFIG)
    shared = dist.broadcast_text(str(Path(run.path).resolve()) if primary else None)
    if not primary:
        scratch = tempfile.mkdtemp(prefix=f"rbx-process-{dist.process_index()}-")
        run = run_class(scratch, settings.experiment, settings.name, **kw)
        run.scratch = scratch
        run.store_root = Path(shared) / "sweeps"
    return run


def close_run(run) -> Path | None:
    """Finish the run (process 0) once every process is done; None on the others."""
    from ..sim import _distributed as dist

    dist.barrier("rbx-run-finished")
    if dist.process_index() == 0:
        return run.finish()
    shutil.rmtree(run.scratch, ignore_errors=True)
    return None


# ------------------------------------------------------------ command line


def add_arguments(parser):
    """The long-run options of ``rbx run``."""
    parser.add_argument(
        "--resume",
        metavar="RUN_DIR",
        type=Path,
        help="continue an unfinished (killed, interrupted or failed) run directory",
    )
    cache = parser.add_mutually_exclusive_group()
    cache.add_argument(
        "--compile-cache",
        metavar="DIR",
        help="JAX's persistent compilation cache directory (default: $RBX_COMPILE_CACHE, "
        "$XDG_CACHE_HOME/rbx/jax or ~/.cache/rbx/jax)",
    )
    cache.add_argument(
        "--no-compile-cache", action="store_true", help="compile from scratch, store nothing"
    )
    dist = parser.add_argument_group("several processes (jax.distributed)")
    dist.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address")
    dist.add_argument("--num-processes", type=int, metavar="N", help="number of processes")
    dist.add_argument("--process-id", type=int, metavar="I", help="this process, 0 … N-1")


def setup(args, parser, *, default_compile_cache: bool):
    """Join a multi-process run and switch the compile cache on, before any computation."""
    flags = [args.coordinator, args.num_processes, args.process_id]
    if any(f is not None for f in flags):
        if not all(f is not None for f in flags):
            parser.error("--coordinator, --num-processes and --process-id go together")
        if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
            parser.error(
                f"--process-id must lie in [0, --num-processes), got {args.process_id} "
                f"of {args.num_processes}"
            )
        from ..sim.internal import initialize

        initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    if args.config is None and args.resume is None:
        parser.error("give a CONFIG, or --resume RUN_DIR")
    if args.compile_cache:
        enable_compile_cache(args.compile_cache)
    elif default_compile_cache and not args.no_compile_cache:
        enable_compile_cache(default_compile_cache_dir())


def is_disk_full(err: OSError) -> bool:
    import errno

    return err.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1), errno.EFBIG)


# ------------------------------------------------------------- precision


def float32_caveat(module, precision: str, metrics: dict, log) -> dict:
    """Warn (run log + ``metrics["float32_warning"]``) when a float32 run is known inaccurate.

    An experiment module declares ``FLOAT32_CAVEAT = "<what is off, measured
    against float64>"`` when its float32 metrics differ from float64 beyond
    the tolerance of ``benchmarks/precision.py``.
    """
    caveat = getattr(module, "FLOAT32_CAVEAT", None)
    if precision != "float32" or not caveat:
        return metrics
    log(f'warning: float32: {caveat}; run with precision = "float64" for accurate results')
    return {**metrics, "float32_warning": caveat}
