"""Run directories: resolved config, metrics, figures, arrays and provenance.

A run writes ``<out>/<experiment>/<YYYYmmdd-HHMMSS>-<name>/``. The directory
is assembled under a hidden ``.partial`` name and renamed into place when the
run succeeds, so an existing run is never overwritten and a crashed run never
looks complete (it is kept as ``…-failed`` for inspection). Each file is
written to a temporary name and renamed (atomic on POSIX).
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..core.internal import write_atomic
from ..sim import Progress
from ._context import Context


def non_finite_name(x: float) -> str:
    """``"inf"``, ``"-inf"`` or ``"nan"``: how a non-finite number is named in JSON."""
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def to_jsonable(obj: Any, *, path: str = "", non_finite: dict | None = None) -> Any:
    """Convert numpy/JAX scalars and arrays to JSON values.

    JSON has no inf or NaN: a non-finite number becomes ``null`` and, when
    ``non_finite`` is given, is recorded there as ``{dotted.key: "inf" |
    "-inf" | "nan"}`` (list items as ``key[i]``); without it, a non-finite
    number is an error naming its key.
    """

    def sub(k):
        return f"{path}.{k}" if path else str(k)

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, path=sub(k), non_finite=non_finite) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [
            to_jsonable(v, path=f"{path}[{i}]", non_finite=non_finite) for i, v in enumerate(obj)
        ]
    if hasattr(obj, "__array__") and not isinstance(obj, str | bytes):
        arr = np.asarray(obj)
        if arr.ndim == 0:
            return to_jsonable(arr.item(), path=path, non_finite=non_finite)
        return to_jsonable(arr.tolist(), path=path, non_finite=non_finite)
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        if non_finite is None:
            raise ValueError(f"{path or 'value'} is {obj}: refusing to write a non-finite number")
        non_finite[path] = non_finite_name(obj)
        return None
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), path=path, non_finite=non_finite)
    raise TypeError(f"{path}: cannot write {type(obj).__name__} to JSON")


def metrics_to_json(metrics: dict) -> dict:
    """Metrics as JSON values: non-finite numbers become null, listed under ``non_finite``.

    ``{"t": inf, "a": {"b": nan}}`` is written as
    ``{"t": null, "a": {"b": null}, "non_finite": {"t": "inf", "a.b": "nan"}}``;
    ``non_finite`` is present only when some value is not finite.
    """
    if "non_finite" in metrics:
        raise ValueError("metrics: the key 'non_finite' is reserved for non-finite values")
    found: dict = {}
    out = to_jsonable(dict(metrics), non_finite=found)
    if found:
        out["non_finite"] = found
    return out


def _git_commit() -> dict:
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if commit.returncode != 0:
            return {"commit": None, "dirty": None}
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def provenance(*, seed: int, precision: str) -> dict:
    """Versions, git commit, precision, seed, devices and the command line."""
    import jax
    import jaxlib

    from .. import __version__

    return {
        "rbx_version": __version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "numpy_version": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "devices": [str(d) for d in jax.devices()],
        "git": _git_commit(),
        "precision": precision,
        "x64_enabled": bool(jax.config.jax_enable_x64),
        "seed": seed,
        "argv": sys.argv,
        "started": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


class Run:
    """Where an experiment writes its outputs; created by the runner.

    Attributes:
        path: the run directory (while running, its ``.partial`` name).
        experiment, name: what runs.
        seed: PRNG seed from the config.
        precision: "float32" or "float64"; ``dtype`` is the matching NumPy dtype.
    """

    def __init__(
        self,
        root: str | Path,
        experiment: str,
        name: str,
        *,
        seed=0,
        precision="float64",
        resume: str | Path | None = None,
    ):
        self.experiment = experiment
        self.name = name
        self.seed = int(seed)
        self.precision = precision
        self.dtype = np.dtype(precision)
        self.files: list[str] = []
        self.interrupt = None  # set by the runner: Ctrl-C handling for checkpointed sweeps
        self.store_root = None  # sweep stores outside <path>/sweeps (processes other than 0)
        if resume is not None:  # reopen an unfinished run directory (see rbx.run._longrun)
            from ._longrun import run_dir_stem

            self.path = Path(resume)
            self._parent = self.path.parent
            self._final_stem = run_dir_stem(self.path)
            return
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        self._parent = Path(root) / experiment
        self._parent.mkdir(parents=True, exist_ok=True)
        self._final_stem = f"{stamp}-{name}"
        self.path = Path(tempfile.mkdtemp(dir=self._parent, prefix=f".{self._final_stem}.partial-"))

    @property
    def destination(self) -> Path:
        """The folder the run is renamed to when it finishes,
        ``<root>/<experiment>/<stamp>-<name>`` (a suffix is added if that name is taken then)."""
        return self._parent / self._final_stem

    # -- writers ---------------------------------------------------------
    def file(self, name: str) -> Path:
        """Path of a new file ``name`` in the run; refuses to overwrite."""
        p = self.path / name
        if p.exists():
            raise FileExistsError(f"{p} already written in this run")
        p.parent.mkdir(parents=True, exist_ok=True)
        self.files.append(name)
        return p

    def save_json(self, name: str, obj) -> Path:
        """Write ``obj`` as indented JSON (non-finite numbers are an error)."""
        text = json.dumps(to_jsonable(obj, path=name.removesuffix(".json")), indent=2)
        return write_atomic(self.file(name), (text + "\n").encode())

    def save_metrics(self, metrics: dict, name: str = "metrics.json") -> Path:
        """Write metrics as JSON; non-finite values are kept (see :func:`metrics_to_json`)."""
        text = json.dumps(metrics_to_json(metrics), indent=2, allow_nan=False)
        return write_atomic(self.file(name), (text + "\n").encode())

    def save_text(self, name: str, text: str) -> Path:
        """Write a text file."""
        return write_atomic(self.file(name), text.encode())

    def save_arrays(self, name: str, **arrays) -> Path:
        """Write arrays to ``name`` (``.npz``, uncompressed)."""
        name = name if name.endswith(".npz") else name + ".npz"
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        return write_atomic(self.file(name), buf.getvalue())

    def save_fields(self, name: str, source, *fields: str, **arrays) -> Path:
        """Write the attributes ``fields`` of ``source`` (a result) under their own names,
        and ``arrays``, to ``name`` (:meth:`save_arrays`)."""
        return self.save_arrays(name, **{f: getattr(source, f) for f in fields}, **arrays)

    def save_figure(self, fig, name: str, *, dpi: int = 150) -> Path:
        """Write a matplotlib figure as PNG and close it.

        A figure with a layout engine (``layout="constrained"``) is saved as laid out;
        any other is cropped to its artists (``bbox_inches="tight"``, which draws the
        figure twice).
        """
        import matplotlib.pyplot as plt

        name = name if name.endswith(".png") else name + ".png"
        buf = io.BytesIO()
        tight = None if fig.get_layout_engine() is not None else "tight"
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches=tight)
        plt.close(fig)
        return write_atomic(self.file(name), buf.getvalue())

    def save_motion(self, motion, name: str = "motion.npz") -> Path:
        """Write a :class:`rbx.viz.Motion` for the report's playback and ``rbx view``, as
        the sample :func:`rbx.viz.bounded` keeps (at most 16 trajectories of 600 instants)."""
        from ..viz import bounded, save_motion

        return write_atomic(self.file(name), save_motion(bounded(motion)))

    def save_report(self, *, status: str = "done") -> Path:
        """Write the run's ``index.html`` (:func:`rbx.viz.write_report`) from what is in the
        directory now, titled with the run's final name."""
        from ..viz import write_report

        return write_report(
            self.path, title=f"{self.experiment} / {self._final_stem}", status=status
        )

    def sweep_store(self, label: str):
        """A :class:`~rbx.sim.SweepStore` at ``sweeps/<label>`` for ``rbx.sweep(checkpoint=)``.

        Chunks written there survive a crash: ``rbx run --resume`` computes only
        the missing ones.
        """
        from ._longrun import sweep_store

        return sweep_store(self, label, stop=self.interrupt)

    def progress(self, total: int, *, desc: str = "", unit: str = "it") -> Progress:
        """A :class:`~rbx.sim.Progress` display on stderr."""
        return Progress(total, desc=desc or self.experiment, unit=unit)

    def log(self, message: str):
        """Print a status line on stderr."""
        print(f"[{self.experiment}] {message}", file=sys.stderr, flush=True)

    def context(self) -> Context:
        """The :class:`~rbx.run.Context` of this run: its dtype and seed, status lines
        and progress displays on stderr, sweep checkpoints in the run directory."""
        return Context(
            dtype=self.dtype,
            seed=self.seed,
            log=self.log,
            progress=self.progress,
            store=self.sweep_store,
        )

    # -- lifecycle (runner) ----------------------------------------------
    def finish(self) -> Path:
        """Rename the partial directory to its final, never-overwritten name."""
        for i in range(1000):
            stem = self._final_stem if i == 0 else f"{self._final_stem}-{i + 1}"
            final = self._parent / stem
            if final.exists():  # os.rename would replace an empty directory
                continue
            try:
                os.rename(self.path, final)
            except OSError:  # taken meanwhile by a concurrent run
                continue
            self.path = final
            return final
        raise RuntimeError(f"could not find a free run directory name for {self._final_stem}")

    def fail(self) -> Path:
        """Keep a crashed run's partial output as ``…-failed`` (a resumed ``…-failed``
        directory keeps its name)."""
        from ._longrun import _FAILED_RE

        if _FAILED_RE.match(self.path.name) and self.path.parent == self._parent:
            return self.path
        final = self._parent / f"{self._final_stem}-failed"
        i = 1
        while final.exists():
            i += 1
            final = self._parent / f"{self._final_stem}-failed-{i}"
        os.rename(self.path, final)
        self.path = final
        return final
