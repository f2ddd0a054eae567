"""Eager calls that compile once: one XLA executable per static structure, shapes and dtypes.

JAX runs a function called outside ``jit`` operation by operation: every
primitive is dispatched (and, the first time, compiled) on its own, and a
scalarised robot recursion issues thousands of them, so one eager call costs
tens of milliseconds, and the first one seconds. :func:`eager_jit` routes
every call of a public function through one ``jax.jit`` per static
structure:

- an **eager call** runs one compiled executable, cached under the static
  part of the arguments (the ``System``, ``Robot``, link names, options, the
  pytree structure) and the shapes and dtypes of the rest: a repeated call
  with new values neither traces nor compiles again;
- under **``jax.jacfwd``, ``grad``, ``vmap``** called eagerly, the
  transformation applies to that jitted call, so the transformed function is
  compiled once too (not dispatched primitive by primitive);
- under a caller's **``jit``** the call is a nested ``jit``: traced once per
  abstract signature (an RK4 step that calls the dynamics four times traces
  them once) and inlined by XLA into the caller's program.

A function decorated this way must not close a custom derivative over values
computed inside it (``jax.custom_jvp`` rules read their inputs as arguments).

Which arguments are static: those named in ``static_argnames`` (hashable
values: shapes, counts, tolerances read as Python numbers), and every leaf
that is not an array or a number (strings, ``None``, callables, systems,
robots). Every other leaf — JAX and NumPy arrays, Python and NumPy
numbers — is traced. An argument that cannot be hashed falls back to the
plain call (correct, only slower).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import threading
from collections.abc import Callable, Iterable

import jax
import numpy as np

try:  # whether no trace is running (a concrete call at top level)
    from jax._src.core import trace_state_clean as _no_trace_running
except ImportError:  # a JAX without it: every call is treated as traced (no options)

    def _no_trace_running() -> bool:
        return False


_NUMBERS = (jax.Array, np.ndarray, np.generic, bool, int, float, complex)

EAGER_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of the executables of eager entries, where the caller waits for the
compile. XLA:CPU's legacy loop emitters compile a robot's looped dynamics in half the
time of its MLIR fusion emitters (docs/results.md, "First answers"); an option this
XLA does not know is dropped."""


@functools.cache
def _eager_options() -> tuple:
    """The :data:`EAGER_COMPILER_OPTIONS` that this XLA accepts (checked once)."""
    ok = []
    for k, v in EAGER_COMPILER_OPTIONS.items():
        try:
            jax.jit(lambda x: x + 1, compiler_options={k: v})(np.float32(0))
            ok.append((k, v))
        except Exception:  # an option a newer or older XLA does not have
            pass
    return tuple(ok)


_context = threading.local()


def eager_entry() -> bool:
    """Whether the computation being traced was entered by an eager call.

    True while tracing the executable of an :func:`eager_jit` function called
    with concrete arguments (no caller's ``jit``, ``vmap`` or derivative
    around it), and in every function it calls. Such an executable serves
    calls made one at a time, where its compile time is what the caller
    waits for; code with two formulations of the same quantity reads this at
    trace time to pick the one that compiles fastest (a robot's recursions
    as loops rather than unrolled). The executables of the two cases are
    cached apart.
    """
    return getattr(_context, "eager_entry", False)


@contextlib.contextmanager
def _tracing_eager_entry(flag: bool):
    previous = eager_entry()
    _context.eager_entry = flag
    try:
        yield
    finally:
        _context.eager_entry = previous


def _split(leaves):
    """(dynamic leaves, static (index, leaf) pairs, whether every dynamic leaf is concrete)."""
    dynamic, static, concrete = [], [], True
    for i, x in enumerate(leaves):
        if isinstance(x, jax.core.Tracer):
            dynamic.append(x)
            concrete = False
        elif isinstance(x, _NUMBERS):
            dynamic.append(x)
        else:
            static.append((i, x))
    return dynamic, tuple(static), concrete


_EMPTY = object()


def _merge(n, static, dynamic):
    """The leaves in their order: the static ones at their indices, the dynamic ones between."""
    out = [_EMPTY] * n
    for i, x in static:
        out[i] = x
    it = iter(dynamic)
    return [next(it) if x is _EMPTY else x for x in out]


def eager_jit(
    fun: Callable | None = None,
    /,
    *,
    static_argnames: Iterable[str] = (),
    compiler_options: dict | None = None,
):
    """Decorate ``fun`` so that eager calls reuse one compiled executable (module docstring).

    Args:
        fun: the function (single-example, pure).
        static_argnames: parameters read as Python values (counts, shapes,
            tolerances, indices); their values must be hashable.
        compiler_options: XLA options (``jax.jit``'s ``compiler_options``) of the
            program of a concrete call, added to :data:`EAGER_COMPILER_OPTIONS`; a
            call traced into a caller's program gets the caller's.

    The wrapper keeps ``fun``'s signature, name and docstring; ``wrapper.__wrapped__``
    is ``fun``.
    """
    if fun is None:
        return functools.partial(
            eager_jit, static_argnames=static_argnames, compiler_options=compiler_options
        )
    signature = inspect.signature(fun)
    static_names = frozenset(static_argnames)
    unknown = static_names - set(signature.parameters)
    if unknown:
        raise ValueError(f"{fun.__qualname__} has no parameter(s) {sorted(unknown)}")

    executables = {}  # (key, (eager entry, top level)) → jax.jit of fun, static part bound

    def executable(key):
        (structure, n, static), (eager, top) = key

        def run(dynamic):
            args, kwargs = structure.unflatten(_merge(n, static, dynamic))
            with _tracing_eager_entry(eager):
                return fun(*args, **kwargs)

        # a concrete call compiles a program of its own (its options apply there); any
        # other call is traced into its caller's program, which carries the options
        options = {**dict(_eager_options()), **(compiler_options or {})} if top else None
        exe = executables[key] = jax.jit(run, compiler_options=options)
        return exe

    @functools.wraps(fun)
    def wrapper(*args, **kwargs):
        if static_names:
            bound = signature.bind(*args, **kwargs)
            named = {k: bound.arguments.pop(k) for k in static_names if k in bound.arguments}
            args, kwargs = bound.args, {**bound.kwargs, **named}
            # static arguments travel as opaque leaves of the key
            tree = (args, {k: v for k, v in kwargs.items() if k not in named})
            statics = tuple(sorted(named.items()))
        else:
            tree, statics = (args, kwargs), ()
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        dynamic, static, concrete = _split(leaves)
        # concrete arguments inside a caller's trace (constants under its jit or scan)
        # make a nested call: it joins the caller's program and may not carry options
        top = concrete and _no_trace_running()
        try:
            key = (
                (_Key(treedef, statics), len(leaves), static),
                (top or eager_entry(), top),
            )
            exe = executables.get(key) or executable(key)
        except TypeError:  # an unhashable static argument
            return fun(*args, **kwargs)
        return exe(dynamic)

    wrapper.__wrapped__ = fun
    wrapper.__rbx_eager_jit__ = True  # computes what ``fun`` computes (content fingerprints)
    return wrapper


class _Key:
    """The pytree structure of the traced arguments plus the named static ones.

    :meth:`unflatten` gives back ``(args, kwargs)`` with the named static
    arguments restored among the keyword arguments.
    """

    __slots__ = ("treedef", "statics", "_hash")

    def __init__(self, treedef, statics):
        self.treedef = treedef
        self.statics = statics
        self._hash = hash((treedef, statics))

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return (
            isinstance(other, _Key)
            and self.treedef == other.treedef
            and self.statics == other.statics
        )

    def unflatten(self, leaves):
        args, kwargs = jax.tree_util.tree_unflatten(self.treedef, leaves)
        return args, {**kwargs, **dict(self.statics)}
