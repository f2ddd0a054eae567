"""Batched rollouts over many initial states and parameter values, chunked and sharded.

A sweep integrates ``B`` initial states, optionally crossed with ``P``
parameter values, i.e. ``P·B`` independent rollouts

    x_{p,b}(t₀ + N h) = Φ_N(params_p; q0_b, q̇0_b)

with :func:`jax.vmap`. The flat batch runs in fixed-size chunks (the last one
padded, so one compilation serves all) with at most two chunks in flight, and
only the final states, an optional running reduction and an optional
decimated trajectory come back to the host: memory stays bounded by the chunk
size, not by ``P·B·N``.

Each chunk's batch axis is sharded over a 1-D :class:`jax.sharding.Mesh` of
all devices (``jax.devices()``, or the ``devices`` given) with a
:class:`~jax.sharding.NamedSharding`; the same code runs on one CPU, on
several CPU devices (``XLA_FLAGS=--xla_force_host_platform_device_count=4``),
on GPUs and, after ``jax.distributed.initialize()``, on several hosts (every
process runs the same script; inputs are built with
:func:`jax.make_array_from_callback` and results gathered to every process).
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ..core import Controller, PyTree, Reduction, as_tree_partial
from ..core.internal import State, System
from ._checks import check_initial_states, check_reduce, check_rollout, check_save_every
from ._progress import Progress
from ._rollout import Trajectory, rollout_final, rollout_trajectory, split_step


def _bounds(bounds, n: int, name: str) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    if b.shape == (2,):
        b = np.broadcast_to(b, (n, 2))
    if b.shape != (n, 2):
        raise ValueError(f"{name} must be (lo, hi) or one (lo, hi) per coordinate, shape ({n}, 2)")
    if np.any(b[:, 1] < b[:, 0]):
        raise ValueError(f"{name}: every hi must be >= lo, got {b.tolist()}")
    return b


def grid_states(q_bounds, qd_bounds, num, *, dtype=None) -> State:
    """A regular grid of initial states over a box in (q, q̇).

    The grid is the Cartesian product (``indexing="ij"``) of ``linspace(lo,
    hi, num_i)`` along q1 … qn, q̇1 … q̇n, so ``state.q.reshape(*num, n)``
    recovers the grid layout. A coordinate is held fixed with ``lo == hi``
    and ``num_i = 1``.

    Args:
        q_bounds: (lo, hi) for every coordinate, shape ``(n, 2)`` (or ``(2,)``
            with ``n = 1``) [rad or m].
        qd_bounds: (lo, hi) for every velocity, shape ``(n, 2)`` [rad/s or m/s].
        num: points per axis: an int for all 2n axes or a sequence of 2n ints.
        dtype: floating dtype (default: JAX's default float).

    Returns:
        :class:`State` with ``q``, ``qd`` of shape ``(B, n)``, B = Π num.
    """
    qb = np.asarray(q_bounds, dtype=float)
    n = 1 if qb.shape == (2,) else qb.shape[0]
    qb, vb = _bounds(q_bounds, n, "q_bounds"), _bounds(qd_bounds, n, "qd_bounds")
    nums = (num,) * (2 * n) if isinstance(num, int) else tuple(num)
    if len(nums) != 2 * n or any(int(k) < 1 for k in nums):
        raise ValueError(f"num must be a positive int or {2 * n} positive ints, got {num!r}")
    axes = [np.linspace(lo, hi, int(k)) for (lo, hi), k in zip([*qb, *vb], nums, strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    flat = np.stack([m.reshape(-1) for m in mesh], axis=-1)
    dtype = jnp.result_type(float) if dtype is None else dtype
    return State(jnp.asarray(flat[:, :n], dtype), jnp.asarray(flat[:, n:], dtype))


def random_states(key, q_bounds, qd_bounds, count: int, *, dtype=None) -> State:
    """``count`` initial states drawn uniformly from a box in (q, q̇).

    Args:
        key: a :func:`jax.random.key`.
        q_bounds, qd_bounds: as in :func:`grid_states`.
        count: number of states B.

    Returns:
        :class:`State` with ``q``, ``qd`` of shape ``(B, n)``.
    """
    qb = np.asarray(q_bounds, dtype=float)
    n = 1 if qb.shape == (2,) else qb.shape[0]
    b = np.concatenate([_bounds(q_bounds, n, "q_bounds"), _bounds(qd_bounds, n, "qd_bounds")])
    dtype = jnp.result_type(float) if dtype is None else dtype
    u = jax.random.uniform(key, (int(count), 2 * n), dtype=dtype)
    x = jnp.asarray(b[:, 0], dtype) + u * jnp.asarray(b[:, 1] - b[:, 0], dtype)
    return State(x[:, :n], x[:, n:])


class SweepResult(NamedTuple):
    """What a sweep brings back (host NumPy arrays).

    ``batch`` is ``(B,)`` for a plain sweep and ``(P, B)`` when crossed with
    ``P`` parameter values (``result.q[p, b]`` started from state b with
    params p).

    Attributes:
        t: final time [s], a float.
        q: final coordinates, shape ``batch + (n,)``.
        qd: final velocities, shape ``batch + (n,)``.
        carry: the running reduction, leaves of shape ``batch + leaf shape``
            (``None`` without ``reduce``).
        trajectory: decimated :class:`~rbx.sim.Trajectory` with leaves of shape
            ``batch + (T, …)`` (``None`` unless ``save_every`` is given).
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    carry: PyTree
    trajectory: Trajectory | None


def _batched_params(params, params_batch):
    """(leaves with a leading axis P, P, merge(index) -> params)."""
    if params_batch is None:
        return None, 1
    if isinstance(params_batch, dict) and hasattr(params, "replace"):
        overrides = {k: jnp.asarray(v) for k, v in params_batch.items()}
        sizes = {k: v.shape[0] if v.ndim else None for k, v in overrides.items()}
        tree = overrides
    else:
        tree = jax.tree_util.tree_map(jnp.asarray, params_batch)
        sizes = {i: x.shape[0] if x.ndim else None for i, x in enumerate(jax.tree.leaves(tree))}
    lengths = set(sizes.values())
    if None in lengths or len(lengths) != 1:
        raise ValueError(
            f"params_batch: every entry needs the same leading axis P, got lengths {sizes}"
        )
    n_params = lengths.pop()
    if n_params == 0:
        raise ValueError(f"params_batch holds no parameter value (P = 0, lengths {sizes})")
    return tree, n_params


def _select_params(params, tree, index):
    if tree is None:
        return params
    picked = jax.tree_util.tree_map(lambda a: a[index], tree)
    if isinstance(tree, dict) and hasattr(params, "replace"):
        return params.replace(**picked)
    return picked


class _Constant:
    """A params pytree hashed and compared by value, to be folded into compiled code."""

    def __init__(self, tree):
        self.tree = tree
        leaves, self.treedef = jax.tree_util.tree_flatten(tree)
        self.key = (
            self.treedef,
            tuple(
                (type(x).__name__, np.asarray(x).dtype.str, np.asarray(x).tobytes()) for x in leaves
            ),
        )

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Constant) and self.key == other.key


def _constant_or_none(params):
    """Wrap ``params`` as a compile-time constant when all its leaves are concrete."""
    leaves = jax.tree_util.tree_leaves(params)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    try:
        return _Constant(params)
    except (TypeError, ValueError):
        return None


@functools.lru_cache(maxsize=64)
def _chunk_fn(system, steps, method, save_every, sharding, constant):
    """jit(vmap(rollout)) over one chunk, built once per static structure.

    With ``constant`` (a :class:`_Constant`), the base params are folded into
    the compiled code (XLA simplifies e.g. zero friction terms away) and the
    ``params`` argument is ignored.
    """

    def one(params, tree, pidx, q0, qd0, dt, t0, controller, reduce, init):
        params = params if constant is None else constant.tree
        p = _select_params(params, tree, pidx)
        final = rollout_final(
            system, p, q0, qd0, dt, t0, controller, reduce, init, steps=steps, method=method
        )
        traj = None
        if save_every is not None:
            traj = rollout_trajectory(
                system,
                p,
                q0,
                qd0,
                dt,
                t0,
                controller,
                steps=steps,
                method=method,
                save_every=save_every,
            )
        return final.q, final.qd, final.carry, traj

    def chunk(params, tree, pidx, q0, qd0, dt, t0, controller, reduce, init):
        out = jax.vmap(one, in_axes=(None, None, 0, 0, 0, None, None, None, None, None))(
            params, tree, pidx, q0, qd0, dt, t0, controller, reduce, init
        )
        return jax.tree_util.tree_map(lambda x: jax.lax.with_sharding_constraint(x, sharding), out)

    return jax.jit(chunk)


def _to_host(x):
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def sweep(
    system: System,
    params: PyTree,
    q0s,
    qd0s,
    *,
    dt: float,
    steps: int,
    method: str = "rk4",
    controller: Controller | None = None,
    params_batch=None,
    reduce: Reduction | None = None,
    init=None,
    save_every: int | None = None,
    chunk_size: int = 65536,
    progress: bool | Progress = False,
    devices: Sequence | None = None,
    constant_params: bool = True,
    t0: float = 0.0,
    checkpoint=None,
) -> SweepResult:
    """Roll out every initial state (crossed with every parameter value) and keep the ends.

    Each rollout is :func:`rbx.sim.simulate_final` (final state and an optional
    running reduction ``reduce(params, carry, state, t)``, see there); with
    ``save_every=k`` the every-k-th-step :class:`~rbx.sim.Trajectory` is kept as
    well (use it for a few sample trajectories, not for millions).

    Args:
        system: the :class:`~rbx.System`.
        params: its params pytree (the base values).
        q0s, qd0s: initial states, shape ``(B, n)`` with B ≥ 1 (e.g. from
            :func:`grid_states`), finite; their dtype is the sweep's dtype
            (integer arrays are cast to JAX's default float).
        dt: step h [s], finite and > 0; steps: number of steps N ≥ 1.
        method: integrator name (see :data:`rbx.sim.INTEGRATORS`).
        controller: ``controller(params, state, t) -> tau`` or ``None``.
        params_batch: ``None``, or P parameter values crossed with the B
            states: a dict ``{field: values of shape (P, …)}`` of overrides
            applied with ``params.replace`` (e.g. ``{"damping": b}`` for 8
            damping values), or a full params pytree whose every leaf has a
            leading axis P.
        reduce, init: running reduction and its initial carry (optional).
        save_every: keep every k-th state of each trajectory (``None``: none).
        chunk_size: rollouts per compiled call (rounded up to a multiple of
            the device count); bounds device memory.
        progress: ``True`` for a :class:`~rbx.sim.Progress` on stderr, or a
            ``Progress`` to update.
        devices: devices to shard the batch axis over (default: all).
        constant_params: fold the base ``params`` (not the swept
            ``params_batch``) into the compiled code as constants, so XLA can
            simplify with their values (often 2-3× faster); a sweep with other
            base values compiles again. ``False`` passes them as traced arrays.
        t0: initial time [s].
        checkpoint: a :class:`~rbx.sim.SweepStore`: every finished chunk is
            written there as it completes, a rerun computes only the chunks
            missing there (bit-for-bit the same result), and the result comes
            back as memory maps of the store's files (host memory bounded by
            a few chunks). The store is tied to this sweep's inputs by their
            content (the system, params, states, the controller's and the
            reduction's code and bound values, …): a store written by another
            sweep is a :class:`~rbx.sim.CheckpointMismatch`, and an input whose
            content cannot be hashed reliably raises
            :class:`~rbx.sim.UnfingerprintableInput`.

    Returns:
        :class:`SweepResult` with leading axes ``(B,)`` or ``(P, B)``.
    """
    _, steps = check_rollout(method=method, steps=steps, dt=dt, t0=t0)
    save_every = check_save_every(save_every, steps, optional=True)
    init = check_reduce(reduce, init, "sweep")
    q0s, qd0s = check_initial_states(system, q0s, qd0s)
    if not isinstance(chunk_size, numbers.Integral) or chunk_size < 1:
        raise ValueError(f"chunk_size must be an int >= 1, got {chunk_size!r}")
    B = q0s.shape[0]
    tree, n_params = _batched_params(params, params_batch)
    total = B * n_params

    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.asarray(devices), ("batch",))
    sharding = NamedSharding(mesh, P("batch"))
    replicated = NamedSharding(mesh, P())
    n_dev = len(devices)
    size = min(int(chunk_size), total)
    size = n_dev * math.ceil(max(size, 1) / n_dev)
    constant = _constant_or_none(params) if constant_params else None
    fn = _chunk_fn(system, steps, method, save_every, sharding, constant)

    put = lambda x: jax.device_put(x, replicated)
    params_d = None if constant is not None else put(params)
    tree_d, init_d = put(tree), put(init)
    ctrl, red = as_tree_partial(controller), as_tree_partial(reduce)
    dtype = q0s.dtype
    dt_d, t0_d = split_step(dt, dtype), np.asarray(t0, dtype)

    def shard(host):
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    def launch(start):
        flat = np.minimum(np.arange(start, start + size), total - 1)  # pad with the last
        pidx, bidx = np.divmod(flat, B)
        args = (shard(pidx.astype(np.int32)), shard(q0s[bidx]), shard(qd0s[bidx]))
        return start, fn(params_d, tree_d, *args, dt_d, t0_d, ctrl, red, init_d)

    bar = progress if isinstance(progress, Progress) else None
    if progress is True:
        bar = Progress(total, desc=f"sweep {system.name}", unit="traj")
    outputs, pending, next_start = None, [launch(0)] if checkpoint is None else [], size
    if checkpoint is not None:
        from ._checkpoint import checkpointed_outputs

        inputs = dict(system=system, params=params, params_batch=tree, q0s=q0s, qd0s=qd0s)
        inputs.update(dt=float(dt), t0=float(t0), steps=steps, method=method, init=init)
        inputs.update(save_every=save_every, controller=controller, reduce=reduce)
        outputs = checkpointed_outputs(
            checkpoint,
            launch,
            total=total,
            size=size,
            to_host=_to_host,
            inputs=inputs,
            progress=bar,
        )
    while pending:
        if next_start < total:  # keep one chunk queued while the host copies the last
            pending.append(launch(next_start))
            next_start += size
        start, out = pending.pop(0)
        host = jax.tree_util.tree_map(_to_host, out)
        m = min(size, total - start)
        if outputs is None:
            outputs = jax.tree_util.tree_map(
                lambda x: np.empty((total, *x.shape[1:]), x.dtype), host
            )
        for dst, src in zip(
            jax.tree_util.tree_leaves(outputs), jax.tree_util.tree_leaves(host), strict=True
        ):
            dst[start : start + m] = src[:m]
        if bar is not None:
            bar.update(m)
    if progress is True:
        bar.close()

    batch = (B,) if params_batch is None else (n_params, B)
    q, qd, carry, traj = jax.tree_util.tree_map(lambda x: x.reshape(*batch, *x.shape[1:]), outputs)
    return SweepResult(float(t0) + steps * float(dt), q, qd, carry, traj)
