"""TOML run configs read into frozen dataclasses, with errors that name the key.

An experiment declares its config as a frozen dataclass whose fields carry
their allowed range through :func:`option`::

    @dataclasses.dataclass(frozen=True)
    class Config:
        dt: float = rbx.run.option(0.01, gt=0, doc="integration step [s]")
        method: str = rbx.run.option("rk4", choices=("euler", "rk4"))
        system: SystemConfig = SystemConfig()

A config file holds the runner's keys (``experiment``, ``name``, ``seed``,
``precision``) at the top level; everything else goes to the experiment's
``Config``. Unknown keys, wrong types and out-of-range values raise
:class:`ConfigError` naming the dotted key, the value and what is allowed.
NaN is never accepted; ±inf only in fields declared with ``allow_inf=True``
(limits, where inf means "no limit"), never inside free-form tables. A
params dataclass whose fields use :func:`rbx.core.param` (the same metadata)
can be read directly with :func:`from_dict`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A user error in a config file or a ``--set`` override."""


_MISSING = dataclasses.MISSING


def option(
    default: Any = _MISSING,
    *,
    ge=None,
    gt=None,
    le=None,
    lt=None,
    choices=None,
    length=None,
    allow_inf: bool = False,
    doc: str = "",
):
    """A dataclass field with validation metadata.

    The same metadata keys (``ge``, ``gt``, ``le``, ``lt``, ``allow_inf``,
    ``doc``) are read from the fields of a system's ``Params`` (declared with
    :func:`rbx.core.param`), so a params dataclass can be read directly.

    Args:
        default: default value (tuples for sequences); omit for a required key.
        ge, gt, le, lt: numeric bounds (applied elementwise to tuples).
        choices: allowed values.
        length: required tuple length.
        allow_inf: accept ±inf (for limits, where inf means "no limit");
            numbers must be finite otherwise. NaN is never accepted.
        doc: one-line description with units.
    """
    meta = dict(
        ge=ge, gt=gt, le=le, lt=lt, choices=choices, length=length, allow_inf=allow_inf, doc=doc
    )
    if default is _MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, list):
        default = tuple(default)
    if dataclasses.is_dataclass(default) or isinstance(default, dict | list | set):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def step_count(
    duration: float,
    dt: float,
    *,
    save_every: int = 1,
    keys: tuple[str, str] = ("duration", "dt"),
) -> int:
    """N = duration / dt, the number of steps of a fixed-step time grid t_k = k dt.

    The one rule of every experiment's grid: ``duration`` must be a whole number
    N ≥ 1 of steps (to 1e-9 relative) and N a multiple of ``save_every``;
    otherwise :class:`ConfigError` names the keys (``keys``: the config's names of
    the duration and the step) and the values.
    """
    name, step = keys
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"{step} = {dt!r} must be a finite number > 0")
    if not math.isfinite(duration):
        raise ConfigError(f"{name} = {duration!r} must be finite")
    n = round(duration / dt)
    if n < 1:
        raise ConfigError(f"{name} = {duration:g} is shorter than one step {step} = {dt:g}")
    if not math.isclose(n * dt, duration, rel_tol=1e-9, abs_tol=1e-12):
        raise ConfigError(
            f"{name} = {duration:g} is not a whole number of steps {step} = {dt:g} "
            f"({name}/{step} = {duration / dt:.6g})"
        )
    if n % save_every:
        raise ConfigError(
            f"save_every = {save_every} must divide the step count {name}/{step} = {n}"
        )
    return n


def _type_name(tp) -> str:
    if tp is type(None):
        return "none"
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_name(args[0])}"
        return "array [" + ", ".join(_type_name(a) for a in args) + "]"
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def _convert(value, tp, key: str):
    """Convert a TOML value to type ``tp`` or raise ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        _check_finite_table(value, key)
        return dict(value)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if _is_config_type(a)]
        for arg in args:
            try:
                return _convert(value, arg, key)
            except ConfigError:
                pass
        allowed = " or ".join(_type_name(a) for a in args)
        raise ConfigError(f"{key}: expected {allowed}, got {value!r}")
    if tp is type(None):
        if value is None or (isinstance(value, str) and value.lower() == "none"):
            return None
        raise ConfigError(f"{key}: expected none, got {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{key}: {value!r} is not one of {list(typing.get_args(tp))}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}: {value!r}")
        return tuple(
            _convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return from_dict(tp, value, prefix=key + ".")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if math.isnan(value):  # ±inf is checked against the field's allow_inf in _check_range
            raise ConfigError(f"{key}: expected a number, got nan")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config field type {tp!r} for {key}")


def _is_config_type(tp) -> bool:
    """Whether a TOML value can be converted to ``tp`` (e.g. not ``jax.Array``)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType, tuple, typing.Literal, dict) or tp is dict:
        return True
    return tp in (Any, bool, int, float, str, type(None)) or dataclasses.is_dataclass(tp)


def _check_finite_table(value, key: str):
    """Reject NaN and ±inf anywhere inside a free-form table (naming the dotted key)."""
    items = value.items() if isinstance(value, dict) else enumerate(value)
    for k, v in items:
        sub = f"{key}.{k}" if isinstance(value, dict) else f"{key}[{k}]"
        if isinstance(v, dict | list | tuple):
            _check_finite_table(v, sub)
        elif isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{sub} = {v}: must be a finite number")


def _check_range(value, meta, key: str):
    if value is None:
        return
    items = value if isinstance(value, tuple) else (value,)
    for v in items:
        if isinstance(v, float) and math.isnan(v):
            raise ConfigError(f"{key}: expected a number, got nan")
        if isinstance(v, float) and math.isinf(v) and not meta.get("allow_inf", False):
            raise ConfigError(
                f"{key} = {value!r}: must be finite (inf is accepted only where it means "
                "'no limit')"
            )
    if meta.get("length") is not None and len(value) != meta["length"]:
        raise ConfigError(f"{key}: expected {meta['length']} values, got {len(value)}")
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ConfigError(f"{key}: {value!r} is not one of {list(meta['choices'])}")
    for v in items:
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        for name, ok, text in (
            ("ge", lambda a, b: a >= b, ">="),
            ("gt", lambda a, b: a > b, ">"),
            ("le", lambda a, b: a <= b, "<="),
            ("lt", lambda a, b: a < b, "<"),
        ):
            bound = meta.get(name)
            if bound is not None and not ok(v, bound):
                raise ConfigError(f"{key} = {value!r} is out of range: must be {text} {bound}")


def from_dict(cls, data: dict, *, prefix: str = ""):
    """Build the frozen dataclass ``cls`` from a (TOML) dict, validating every key."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        allowed = ", ".join(sorted(fields)) or "(none)"
        raise ConfigError(f"unknown key {prefix}{unknown[0]!s}; allowed keys here: {allowed}")
    kwargs = {}
    for name, f in fields.items():
        key = prefix + name
        if name in data:
            value = _convert(data[name], hints[name], key)
        elif f.default is not _MISSING:
            value = f.default
        elif f.default_factory is not _MISSING:
            value = f.default_factory()
        else:
            raise ConfigError(f"missing required key {key} ({_type_name(hints[name])})")
        _check_range(value, f.metadata, key)
        kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{prefix}{e}" if prefix and not str(e).startswith(prefix) else e) from e
    return obj


def to_dict(obj) -> dict:
    """The resolved config as a plain dict (tuples become lists), for TOML/JSON."""

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        return v

    return conv(obj)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '"none"'
    raise TypeError(f"cannot write {v!r} to TOML")


def dumps_toml(d: dict) -> str:
    """Serialise a nested dict of plain values to TOML text."""
    lines, tables = [], []

    def emit(table: dict, path: str):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        if path:
            tables.append(f"\n[{path}]")
            out = tables
        else:
            out = lines
        for k, v in scalars.items():
            out.append(f"{k} = {_toml_value(v)}")
        for k, v in subs.items():
            emit(v, f"{path}.{k}" if path else k)

    emit(d, "")
    return "\n".join(lines + tables) + "\n"


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``key.sub=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Return a copy of ``data`` with ``--set`` overrides applied."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for part in path[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {text!r}: {part} is not a table")
            node = nxt
        node[path[-1]] = value
    return data


def read_toml(path: str | Path) -> dict:
    """Read a TOML file, turning syntax errors into :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from e


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The runner's top-level keys of every config file."""

    experiment: str = option(doc="experiment module name in experiments/")
    name: str = option("", doc="run name (default: the config file's stem)")
    seed: int = option(0, ge=0, doc="PRNG seed")
    precision: str = option("float64", choices=("float32", "float64"), doc="floating dtype")
