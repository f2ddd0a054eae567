"""A chunked on-disk store that makes a sweep resumable and its memory bounded.

A sweep of ``T`` rollouts runs in ``K = ⌈T / S⌉`` chunks of ``S`` rollouts.
With a :class:`SweepStore`, every finished chunk ``k`` (rows ``[kS, kS + S)``)
is written at once to its own file

    <store>/chunks/chunk-<k:06d>-<sha256 of the file's bytes>.npz

(an uncompressed ``.npz`` of the chunk's output leaves) through a temporary
name, ``fsync`` and ``os.replace`` (then an ``fsync`` of the directory), so a
chunk file either exists complete under its final name or not at all. The
checksum in the name is the commit record: a file whose bytes do not hash to
its name (truncated, corrupted, half-copied) is reported, deleted and
recomputed, never used. ``store.json`` fingerprints the sweep: integrator,
step, horizon, chunk size and output shapes as they are, and a SHA-256 of the
content of everything else (:mod:`rbx.sim._fingerprint`): the initial states
and parameters (bytes), the system, the controller and the reduction (their
functions' code, the arrays and numbers they bind in a
:class:`jax.tree_util.Partial`, their closures and the data globals they
name), so ``pd_controller(kp=1)`` and ``pd_controller(kp=50)`` are different
sweeps. Reopening a store for a different sweep is a
:class:`CheckpointMismatch` naming the first differing key; an input whose
content cannot be hashed reliably (an object rbx cannot look into, closed
over by a lambda, say) is refused with :class:`UnfingerprintableInput`
rather than risk sharing a store.

When every chunk is on disk they are concatenated, one chunk at a time, into
one ``.npy`` file per output leaf (``result/leaf-<i>.npy``, shape
``(T, …)``, with their checksums in ``result/complete.json``) and the sweep
returns read-only memory maps of them (copy-on-write), so host memory stays
bounded by a few chunks however many rollouts there are; the chunk files are
then removed. Rerunning the same sweep on a complete store reads the result
back without computing anything; on a partial store it computes only the
missing chunks. Chunks are computed by the same compiled function on the
same inputs as without a store, so the result is bit-for-bit the one of an
uninterrupted run.

With several processes (``jax.distributed``), every chunk is computed by all
processes together (sharded over every device) and written by one of them
(chunk ``k`` by process ``k mod N``); process 0 writes ``store.json`` and the
result. The store directory must then be on a file system every process
sees (the usual cluster home or scratch).

Why ``.npz`` files and not zarr: one file per chunk makes each write a
single atomic rename (no shared index to update or lock, nothing partially
visible after a crash, no concurrent writers to one file from several
hosts), NumPy reads and writes it, and rbx gains no dependency.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ..core.internal import write_atomic
from ._fingerprint import UnfingerprintableInput, describe

FORMAT = "rbx-sweep-store/2"
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})-([0-9a-f]{64})\.npz$")


class CheckpointMismatch(ValueError):
    """A store was written by a different sweep (or with another chunking)."""


class SweepInterrupted(KeyboardInterrupt):
    """A stop was requested; the chunks in flight were finished and written first.

    Attributes:
        store: the :class:`SweepStore`; done, total: chunks on disk / in the sweep.
    """

    def __init__(self, store: SweepStore, done: int, total: int):
        super().__init__(f"sweep interrupted with {done}/{total} chunks written to {store.path}")
        self.store, self.done, self.total = store, done, total


class CorruptChunkWarning(UserWarning):
    """A chunk file on disk failed its checksum and is recomputed."""


# --------------------------------------------------------------------- files


def _write_failed(what: str, path: Path, err: OSError) -> OSError:
    e = OSError(
        err.errno,
        f"could not write {what} to {path}: {err.strerror or err}. The chunks already on "
        "disk are kept; free space and run the same sweep again to resume",
    )
    e.filename = str(path)
    return e


def _sha256_file(path: Path, block: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while data := f.read(block):
            h.update(data)
    return h.hexdigest()


def _file_matches(path: Path) -> bool:
    """Whether a chunk file's bytes hash to the checksum in its name (False if it vanished)."""
    try:
        return _sha256_file(path) == _CHUNK_RE.match(path.name).group(2)
    except FileNotFoundError:  # removed meanwhile by another process
        return False


# --------------------------------------------------------------- fingerprint


def fingerprint(inputs: dict[str, Any]) -> dict[str, Any]:
    """A JSON-able description of a sweep's inputs: scalars as they are, the rest hashed.

    Strings, numbers, ``None`` and lists of numbers are kept; everything else
    (arrays, pytrees, the system, controllers and reductions) becomes a
    SHA-256 of its content (:func:`rbx.sim._fingerprint.describe`: a
    ``Partial``'s bound arrays and function, a function's code, closure
    values and the data globals it names), prefixed with a readable name for
    callables, so two sweeps share a store only if they compute the same thing.

    Raises:
        UnfingerprintableInput: an input (named) holds an object whose content
            cannot be hashed reliably (e.g. a lambda closing over an extension
            object); the sweep is refused rather than risk returning another
            sweep's result.
    """
    out = {}
    for key, value in sorted(inputs.items()):
        if value is None or isinstance(value, bool | int | float | str):
            out[key] = value
        elif isinstance(value, list | tuple) and all(isinstance(v, int | float) for v in value):
            out[key] = list(value)
        else:
            try:
                out[key] = describe(value, key)
            except UnfingerprintableInput as e:
                raise UnfingerprintableInput(
                    f"checkpoint: cannot fingerprint the sweep's {key}: {e}. A store must "
                    "know exactly what it holds; pass numbers and arrays as arguments of a "
                    "jax.tree_util.Partial (or as closure or global values that are numbers, "
                    "arrays or dataclasses of them), or run the sweep without checkpoint="
                ) from None
    return out


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# --------------------------------------------------------------------- store


class SweepStore:
    """Where a sweep writes its chunks and result; pass it as ``rbx.sweep(..., checkpoint=)``.

    Args:
        path: the store directory (created if needed).
        stop: optional object with ``is_set()`` (e.g. a :class:`threading.Event`);
            once set, the sweep finishes and writes the chunks in flight and
            raises :class:`SweepInterrupted`.
        log: ``log(message)`` for status lines (default: none); corrupt chunks
            are also reported as :class:`CorruptChunkWarning`.
        keep_chunks: keep the chunk files after the result is assembled.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        stop=None,
        log: Callable[[str], None] | None = None,
        keep_chunks: bool = False,
    ):
        self.path = Path(path)
        self.stop = stop
        self.log = log if log is not None else (lambda message: None)
        self.keep_chunks = keep_chunks
        self.active = False  # True while a sweep is computing chunks into this store

    def __repr__(self):
        return f"SweepStore({str(self.path)!r})"

    @property
    def chunk_dir(self) -> Path:
        return self.path / "chunks"

    @property
    def result_dir(self) -> Path:
        return self.path / "result"

    # -- metadata ----------------------------------------------------------
    def read_meta(self) -> dict | None:
        p = self.path / "store.json"
        if not p.exists():
            return None
        try:
            return json.loads(p.read_text())
        except (OSError, ValueError) as e:
            raise CheckpointMismatch(f"{p} is unreadable ({e}); remove it to start over") from e

    def create_meta(self, meta: dict):
        """Write ``store.json`` unless it exists (process 0 of a multi-process run)."""
        self.chunk_dir.mkdir(parents=True, exist_ok=True)
        if self.read_meta() is None:
            text = json.dumps(meta, indent=1, sort_keys=True) + "\n"
            try:
                write_atomic(self.path / "store.json", text.encode())
            except OSError as e:
                raise _write_failed("the store index", self.path / "store.json", e) from e

    def check_meta(self, meta: dict):
        """Raise :class:`CheckpointMismatch` unless ``store.json`` describes this sweep."""
        old = self.read_meta()
        if old is None:
            raise CheckpointMismatch(f"{self.path}/store.json is missing")
        flat_old, flat_new = _flatten(old), _flatten(meta)
        for key in sorted(set(flat_old) | set(flat_new)):
            if flat_old.get(key) != flat_new.get(key):
                raise CheckpointMismatch(
                    f"{self.path} holds chunks of a different sweep: {key} was "
                    f"{flat_old.get(key)!r}, now {flat_new.get(key)!r}; use a new store "
                    "(or delete this one)"
                )

    # -- chunks -------------------------------------------------------------
    def chunk_files(self) -> dict[int, list[Path]]:
        """Chunk index -> files named for it (unverified); removes stale temporary files."""
        found: dict[int, list[Path]] = {}
        if not self.chunk_dir.is_dir():
            return found
        for p in sorted(self.chunk_dir.iterdir()):
            m = _CHUNK_RE.match(p.name)
            if m:
                found.setdefault(int(m.group(1)), []).append(p)
        return found

    def clean_temporary(self):
        """Remove temporary files a killed writer left (call only when no writer runs)."""
        for d in (self.chunk_dir, self.result_dir):
            if d.is_dir():
                for p in d.glob(".*.tmp"):
                    p.unlink(missing_ok=True)

    def verified_chunks(self, num_chunks: int) -> set[int]:
        """Indices whose file hashes to its name; any other chunk file is removed."""
        good = set()
        for k, paths in self.chunk_files().items():
            for p in paths:
                if k < num_chunks and k not in good and _file_matches(p):
                    good.add(k)
                    continue
                if k not in good:
                    msg = f"chunk {k} in {p} failed its checksum: recomputing it"
                    warnings.warn(msg, CorruptChunkWarning, stacklevel=3)
                    self.log(msg)
                p.unlink(missing_ok=True)
        return good

    def write_chunk(self, k: int, leaves: list[np.ndarray]) -> Path:
        """Write chunk ``k`` (its output leaves, rows of this chunk only) atomically."""
        buf = io.BytesIO()
        np.savez(buf, **{f"leaf_{i}": np.ascontiguousarray(x) for i, x in enumerate(leaves)})
        data = buf.getvalue()
        path = self.chunk_dir / f"chunk-{k:06d}-{hashlib.sha256(data).hexdigest()}.npz"
        try:
            write_atomic(path, data)
        except OSError as e:
            raise _write_failed(f"sweep chunk {k}", path, e) from e
        return path

    def read_chunk(self, k: int, n_leaves: int) -> list[np.ndarray]:
        """The leaves of chunk ``k`` (verified against its checksum)."""
        for p in self.chunk_files().get(k, []):
            data = p.read_bytes()
            if hashlib.sha256(data).hexdigest() != _CHUNK_RE.match(p.name).group(2):
                continue
            with np.load(io.BytesIO(data)) as z:
                return [z[f"leaf_{i}"] for i in range(n_leaves)]
        raise FileNotFoundError(f"{self.chunk_dir}: no valid file for chunk {k}")

    # -- assembled result ---------------------------------------------------
    def _leaf_path(self, i: int) -> Path:
        return self.result_dir / f"leaf-{i}.npy"

    def result_complete(self, meta: dict) -> bool:
        """Whether ``result/`` holds this sweep's assembled result, every file verified."""
        p = self.result_dir / "complete.json"
        if not p.exists():
            return False
        try:
            done = json.loads(p.read_text())
        except (OSError, ValueError):
            return False
        files = done.get("sha256", [])
        if done.get("meta") != meta or len(files) != len(meta["leaves"]):
            return False
        return all(
            self._leaf_path(i).exists() and _sha256_file(self._leaf_path(i)) == h
            for i, h in enumerate(files)
        )

    def assemble(self, meta: dict):
        """Concatenate the chunk files into ``result/leaf-<i>.npy``, reading each chunk once."""
        self.result_dir.mkdir(parents=True, exist_ok=True)
        total, size, n = meta["total"], meta["chunk_size"], meta["num_chunks"]
        paths = [self._leaf_path(i) for i in range(len(meta["leaves"]))]
        tmps, files, hashes = [], [], []
        try:
            for path, (row, dtype) in zip(paths, meta["leaves"], strict=True):
                fd, tmp = tempfile.mkstemp(
                    dir=self.result_dir, prefix=f".{path.name}.", suffix=".tmp"
                )
                tmps.append(tmp)
                files.append(os.fdopen(fd, "wb"))
                hashes.append(hashlib.sha256())
                head = io.BytesIO()
                header = {"descr": dtype, "fortran_order": False, "shape": (total, *row)}
                np.lib.format.write_array_header_2_0(head, header)
                files[-1].write(head.getvalue())
                hashes[-1].update(head.getvalue())
            for k in range(n):
                leaves = self.read_chunk(k, len(paths))
                for f, h, x in zip(files, hashes, leaves, strict=True):
                    block = np.ascontiguousarray(x[: min(size, total - k * size)]).tobytes()
                    f.write(block)
                    h.update(block)
            for f in files:
                f.flush()
                os.fsync(f.fileno())
                f.close()
            for tmp, path in zip(tmps, paths, strict=True):
                os.replace(tmp, path)
        except BaseException as e:
            for f in files:
                f.close()
            for tmp in tmps:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            if isinstance(e, OSError) and not isinstance(e, FileNotFoundError):
                raise _write_failed("the assembled sweep result", self.result_dir, e) from e
            raise
        record = {"meta": meta, "sha256": [h.hexdigest() for h in hashes]}
        text = json.dumps(record, indent=1, sort_keys=True) + "\n"
        try:
            write_atomic(self.result_dir / "complete.json", text.encode())
        except OSError as e:
            raise _write_failed("the result record", self.result_dir / "complete.json", e) from e

    def remove_chunks(self):
        for paths in self.chunk_files().values():
            for p in paths:
                p.unlink(missing_ok=True)

    def load_result(self, meta: dict) -> list[np.ndarray]:
        """Copy-on-write memory maps of the assembled leaves, shape ``(T, …)`` each."""
        return [np.load(self._leaf_path(i), mmap_mode="c") for i in range(len(meta["leaves"]))]


# --------------------------------------------------------------- the driver


def _stop_requested(store: SweepStore) -> bool:
    return store.stop is not None and bool(store.stop.is_set())


def checkpointed_outputs(
    store: SweepStore,
    launch: Callable[[int], tuple[int, Any]],
    *,
    total: int,
    size: int,
    to_host: Callable,
    inputs: dict[str, Any],
    progress=None,
):
    """Run a sweep's chunks through ``store``; return its outputs, leaves of shape ``(T, …)``.

    Args:
        store: the :class:`SweepStore`.
        launch: ``launch(start) -> (start, outputs)`` dispatches the chunk of
            rows ``[start, start + size)`` (asynchronously) and returns its
            output pytree, leaves of leading size ``size``.
        total: rollouts T; size: chunk size S.
        to_host: copies one output leaf to a host array (gathering shards).
        inputs: what defines the sweep (see :func:`fingerprint`).
        progress: a :class:`~rbx.sim.Progress` (its total is cut to the work left).

    Returns:
        the output pytree, every leaf a copy-on-write memory map of the
        assembled result in ``store.path / "result"``.
    """
    from . import _distributed as dist

    abstract = jax.eval_shape(lambda: launch(0)[1])
    leaves_abs, treedef = jax.tree_util.tree_flatten(abstract)
    n = -(-total // size)
    meta = {
        "format": FORMAT,
        "total": int(total),
        "chunk_size": int(size),
        "num_chunks": int(n),
        "leaves": [[list(x.shape[1:]), np.dtype(x.dtype).str] for x in leaves_abs],
        "structure": str(treedef),
        "inputs": fingerprint(inputs),
    }
    meta = json.loads(json.dumps(meta))
    pid, nproc = dist.process_index(), dist.process_count()
    if pid == 0:
        store.create_meta(meta)
    dist.barrier("rbx-sweep-store-open")
    store.check_meta(meta)
    if not store.result_complete(meta):
        _compute_missing(store, launch, meta, to_host, progress, pid, nproc)
        dist.barrier("rbx-sweep-store-chunks")
        if pid == 0:
            store.assemble(meta)
            if not store.keep_chunks:
                store.remove_chunks()
        dist.barrier("rbx-sweep-store-result")
    else:
        store.log(f"{store.path}: result complete on disk, nothing to compute")
    return jax.tree_util.tree_unflatten(treedef, store.load_result(meta))


def _compute_missing(store, launch, meta, to_host, progress, pid, nproc):
    from . import _distributed as dist

    total, size, n = meta["total"], meta["chunk_size"], meta["num_chunks"]
    if pid == 0:
        store.clean_temporary()
    dist.barrier("rbx-sweep-store-clean")
    on_disk = store.verified_chunks(n)
    have = dist.all_true([k in on_disk for k in range(n)])
    todo = [k for k in range(n) if not have[k]]
    done_rows = total - sum(min(size, total - k * size) for k in todo)
    if len(todo) < n:
        store.log(f"{store.path}: {n - len(todo)}/{n} chunks on disk, computing {len(todo)}")
    if progress is not None:
        progress.total = total - done_rows
    stoppable = nproc == 1
    pending = [(todo[0], launch(todo[0] * size)[1])] if todo else []
    queue = todo[1:]
    store.active = True
    try:
        while pending:
            if queue and not (stoppable and _stop_requested(store)):
                k = queue.pop(0)  # keep one chunk queued while the host copies the last
                pending.append((k, launch(k * size)[1]))
            k, out = pending.pop(0)
            host = jax.tree_util.tree_leaves(jax.tree_util.tree_map(to_host, out))
            m = min(size, total - k * size)
            if k % nproc == pid:
                store.write_chunk(k, [x[:m] for x in host])
            if progress is not None:
                progress.update(m)
    finally:
        store.active = False
    if queue:
        raise SweepInterrupted(store, n - len(queue), n)
