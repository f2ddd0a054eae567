"""Content fingerprints of sweep inputs, callables included, for :class:`~rbx.sim.SweepStore`.

A store may only hand back a result computed from the same inputs, so every
input is reduced to a SHA-256 of everything that determines what it computes:

- numbers, strings, ``None``: type and ``repr`` (exact for floats);
- arrays (NumPy, JAX, NumPy scalars): dtype, shape and bytes;
- tuples, lists, dicts, sets, dataclasses, registered pytree nodes
  (a :class:`jax.tree_util.Partial`'s bound arrays and its function, a params
  dataclass, a :class:`~rbx.System`): their type and every part, recursively;
- a Python function: its module and qualified name, its code (bytecode,
  constants, names; not line numbers), its defaults, the values in its closure
  cells and the globals its code names (numbers, arrays and other data by
  value; modules, classes and functions of other modules by name; functions
  of its own module, and closures, by their content);
- ``functools.partial``, bound methods, ``jax.jit`` / ``functools.wraps``
  wrappers (``__wrapped__``), ``jax.custom_jvp`` / ``custom_vjp``: what they
  wrap and bind (an :func:`rbx.core.eager_jit` function by the function it
  compiles); builtins, ufuncs, modules and classes: by name.

Anything else (an object whose state rbx cannot see, such as an extension
type, or a traced value) raises :class:`UnfingerprintableInput`: a store
never guesses that two such inputs are the same. Attribute chains through a
module (``cfg.GAIN`` with ``cfg`` a module) are fingerprinted by the module's
name only, as is library code reached by name.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import types

import jax
import numpy as np

_SCALARS = (type(None), bool, int, float, complex, str, bytes, type(Ellipsis))


class UnfingerprintableInput(TypeError):
    """A sweep input holds something whose content cannot be fingerprinted reliably."""


def _name(obj) -> str:
    mod = getattr(obj, "__module__", None) or "?"
    return f"{mod}.{getattr(obj, '__qualname__', getattr(obj, '__name__', type(obj).__name__))}"


def _describe_object(x) -> str:
    text = repr(x)
    return text if len(text) <= 80 else text[:77] + "..."


class _Hasher:
    """Feeds a deterministic description of a value into one SHA-256."""

    def __init__(self):
        self.h = hashlib.sha256()
        self.seen: dict[int, int] = {}
        self.alive: list = []  # keeps visited objects alive, so their ids stay unique
        self.open: list[int] = []  # ids of the containers being described

    def put(self, *parts):
        for part in parts:
            self.h.update(str(part).encode())
            self.h.update(b"\x1f")

    def digest(self) -> str:
        return self.h.hexdigest()

    def _cycle(self, x) -> bool:
        """Record ``x``; True (after writing a back reference) if it was seen before."""
        k = id(x)
        if k in self.seen:
            self.put("ref", self.seen[k])
            return True
        self.seen[k] = len(self.seen)
        self.alive.append(x)
        return False

    # -- values ---------------------------------------------------------------
    def feed(self, x, path: str):
        if isinstance(x, enum.Enum):
            self.put("enum", _name(type(x)), x.name)
        elif isinstance(x, _SCALARS):
            self.put(type(x).__name__, repr(x))
        elif isinstance(x, jax.core.Tracer):
            raise UnfingerprintableInput(
                f"{path} is a traced value ({type(x).__name__}): a checkpointed sweep needs "
                "concrete inputs (do not call it under jit, vmap or grad)"
            )
        elif isinstance(x, np.ndarray | np.generic | jax.Array):
            self._array(x, path)
        elif isinstance(x, np.dtype):
            self.put("dtype", x.str)
        elif isinstance(x, tuple | list | set | frozenset | dict):
            if id(x) in self.open:  # a container holding itself
                self.put("cycle", self.open.index(id(x)))
                return
            self.open.append(id(x))
            self._container(x, path)
            self.open.pop()
        elif self._cycle(x):  # objects (which can refer back to themselves): once each
            return
        elif isinstance(x, functools.partial):  # jax.tree_util.Partial too
            self.put(_name(type(x)))
            self.feed(x.func, f"{path}.func")
            self.feed(x.args, f"{path}.args")
            self.feed(x.keywords, f"{path}.keywords")
        elif getattr(x, "__rbx_eager_jit__", False):  # computes what it wraps
            self.feed(x.__wrapped__, f"{path}.__wrapped__")
        elif isinstance(x, types.FunctionType):
            self._function(x, path)
        elif isinstance(x, types.MethodType):
            self.put("method")
            self.feed(x.__func__, f"{path}.__func__")
            self.feed(x.__self__, f"{path}.__self__")
        elif isinstance(x, types.BuiltinFunctionType | np.ufunc):
            owner = getattr(x, "__self__", None)
            self.put("builtin", _name(x))
            if owner is not None and not isinstance(owner, types.ModuleType):
                self.feed(owner, f"{path}.__self__")
        elif isinstance(x, types.ModuleType):
            self.put("module", x.__name__)
        elif isinstance(x, type):
            self.put("class", _name(x))
        elif isinstance(x, jax.custom_jvp):
            self.put("custom_jvp", x.nondiff_argnums)
            self.feed(x.fun, f"{path}.fun")
            self.feed(getattr(x, "jvp", None), f"{path}.jvp")
        elif isinstance(x, jax.custom_vjp):
            self.put("custom_vjp", x.nondiff_argnums)
            self.feed(x.fun, f"{path}.fun")
            self.feed(getattr(x, "fwd", None), f"{path}.fwd")
            self.feed(getattr(x, "bwd", None), f"{path}.bwd")
        elif dataclasses.is_dataclass(x):
            self.put("dataclass", _name(type(x)))
            for f in dataclasses.fields(x):
                self.put(f.name)
                self.feed(getattr(x, f.name), f"{path}.{f.name}")
        elif hasattr(x, "__wrapped__") and callable(x):  # jax.jit, functools.wraps
            self.put("wrapper", _name(type(x)))
            self.feed(x.__wrapped__, f"{path}.__wrapped__")
        else:
            self._pytree_node(x, path)

    def _container(self, x, path):
        """Sequences and dicts by value (equal contents hash alike), sets order-free."""
        self.put(_name(type(x)), len(x))
        if isinstance(x, tuple | list):
            for i, v in enumerate(x):
                self.feed(v, f"{path}[{i}]")
        elif isinstance(x, dict):
            for k in sorted(x, key=lambda k: (type(k).__name__, repr(k))):
                self.feed(k, f"{path} key")
                self.feed(x[k], f"{path}[{k!r}]")
        else:
            parts = []
            for v in x:
                sub = _Hasher()
                sub.seen, sub.alive, sub.open = dict(self.seen), self.alive, list(self.open)
                sub.feed(v, f"{path} element")
                parts.append(sub.digest())
            self.put(*sorted(parts))

    def _array(self, x, path):
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            self.put("key", str(x.dtype))
            x = jax.random.key_data(x)
        a = np.asarray(x)
        if a.dtype.hasobject:
            raise UnfingerprintableInput(f"{path} is an array of Python objects")
        self.put("array", a.dtype.str, a.shape)
        self.h.update(np.ascontiguousarray(a).tobytes())

    def _pytree_node(self, x, path):
        children, treedef = jax.tree_util.tree_flatten(x, is_leaf=lambda y: y is not x)
        data = treedef.node_data()
        if data is None:  # a leaf JAX does not know how to flatten: an opaque object
            raise UnfingerprintableInput(
                f"{path} is a {_name(type(x))} ({_describe_object(x)}), whose state rbx "
                "cannot fingerprint"
            )
        node_type, aux = data
        self.put("pytree", _name(node_type))
        self.feed(aux, f"{path} (pytree metadata)")
        self.feed(children, f"{path} (pytree children)")

    # -- functions --------------------------------------------------------------
    def _function(self, f, path):
        self.put("function", f.__module__, f.__qualname__)
        self._code(f.__code__)
        self.feed(f.__defaults__, f"{path} defaults")
        self.feed(f.__kwdefaults__, f"{path} keyword defaults")
        for name, cell in zip(f.__code__.co_freevars, f.__closure__ or (), strict=True):
            try:
                value = cell.cell_contents
            except ValueError:  # a cell not yet assigned
                self.put("empty cell", name)
                continue
            self.put("cell", name)
            self.feed(value, f"{path} closure variable {name!r}")
        names = sorted(n for n in _global_names(f.__code__) if n in f.__globals__)
        for name in names:
            self.put("global", name)
            self._global(f.__globals__[name], f, f"{path} global {name!r}")

    def _global(self, value, owner, path):
        """A global named by ``owner``'s code: data by value, library code by name."""
        inner = value
        while hasattr(inner, "__wrapped__") and (
            not isinstance(inner, types.FunctionType) or getattr(inner, "__rbx_eager_jit__", False)
        ):
            inner = inner.__wrapped__
        if isinstance(inner, types.FunctionType):
            local = inner.__module__ == owner.__module__
            if not local and inner.__closure__ is None and "<locals>" not in inner.__qualname__:
                self.put("named function", _name(inner))
                return
        elif isinstance(value, types.ModuleType):
            self.put("module", value.__name__)
            return
        elif isinstance(value, type | types.BuiltinFunctionType | np.ufunc):
            self.put("named", _name(value))
            return
        self.feed(value, path)

    def _code(self, code: types.CodeType):
        self.put(
            "code",
            code.co_argcount,
            code.co_posonlyargcount,
            code.co_kwonlyargcount,
            code.co_flags,
            code.co_names,
            code.co_varnames,
            code.co_freevars,
            code.co_cellvars,
        )
        self.h.update(code.co_code)
        for c in code.co_consts:
            self._const(c)

    def _const(self, c):
        if isinstance(c, types.CodeType):
            self._code(c)
        elif isinstance(c, tuple):
            self.put("tuple", len(c))
            for v in c:
                self._const(v)
        elif isinstance(c, frozenset):
            self.put("frozenset", *sorted(repr(v) for v in c))
        else:
            self.put(type(c).__name__, repr(c))


def _global_names(code: types.CodeType) -> set[str]:
    """Every name ``code`` (and the functions and comprehensions inside it) looks up."""
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _global_names(c)
    return names


def _label(value) -> str:
    """A short human-readable name of a callable or object, shown next to its hash."""
    if isinstance(value, functools.partial):
        return f"{type(value).__name__}({_label(value.func)})"
    if dataclasses.is_dataclass(value) and hasattr(value, "fn"):  # rbx's static-bound wrapper
        return _label(value.fn)
    name = getattr(value, "name", None)
    if isinstance(name, str) and not callable(value):
        return f"{type(value).__name__} {name!r}"
    return getattr(value, "__qualname__", type(value).__qualname__)


def content_hash(value, path: str = "input") -> str:
    """SHA-256 (hex) of everything that determines ``value`` (see the module docstring).

    Raises:
        UnfingerprintableInput: ``value`` holds an object whose state cannot be
            seen (naming where it was reached from), or a traced value.
    """
    h = _Hasher()
    h.feed(value, path)
    return h.digest()


def describe(value, path: str = "input") -> str:
    """``"<label> sha256:<hex>"`` for a callable or an object, ``"sha256:<hex>"`` for data."""
    digest = "sha256:" + content_hash(value, path)
    if callable(value) and not isinstance(value, np.ndarray | jax.Array):
        return f"{_label(value)} {digest}"
    if dataclasses.is_dataclass(value) and isinstance(getattr(value, "name", None), str):
        return f"{_label(value)} {digest}"
    return digest
