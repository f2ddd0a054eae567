"""A flat parameter vector θ (physical units) and its map to a model's params.

The optimisers work on an unconstrained z; positivity (inertia, first
moment, damping, friction, time constants) is enforced by
reparameterisation,

    θ_i = s_i softplus(z_i)   (positive entries),   θ_i = s_i z_i   (otherwise),

with s_i a typical magnitude, so that every z_i is of order one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, PyTree


@dataclasses.dataclass(frozen=True, eq=False)
class Parameterization:
    """A flat parameter vector θ (physical units) and its map to a system's params.

    Attributes:
        names: one name per entry of θ.
        to_params: ``to_params(theta) -> params``, θ of shape ``(p,)``; must be
            traceable (used under ``jit``/``grad``).
        initial: initial guess θ₀, length p (also the default scale).
        positive: which entries are constrained > 0 (softplus).
        scale: typical magnitudes s_i (default |θ₀|, 1 where θ₀ = 0).
    """

    names: tuple[str, ...]
    to_params: Callable[[Array], PyTree]
    initial: tuple[float, ...]
    positive: tuple[bool, ...] = ()
    scale: tuple[float, ...] = ()

    def __post_init__(self):
        p = len(self.names)
        if len(self.initial) != p:
            raise ValueError(f"initial has {len(self.initial)} values for {p} names")
        positive = tuple(self.positive) or (False,) * p
        if len(positive) != p:
            raise ValueError(f"positive has {len(positive)} flags for {p} names")
        scale = tuple(self.scale) or tuple(abs(v) if v != 0 else 1.0 for v in self.initial)
        if len(scale) != p or any(not s > 0 for s in scale):
            raise ValueError(f"scale must be {p} positive numbers, got {scale}")
        for n, v, pos in zip(self.names, self.initial, positive, strict=False):
            if pos and not v > 0:
                raise ValueError(f"initial value of positive parameter {n} must be > 0, got {v}")
        object.__setattr__(self, "positive", positive)
        object.__setattr__(self, "scale", scale)

    @property
    def size(self) -> int:
        return len(self.names)

    def theta0(self, dtype=None) -> Array:
        """θ₀ as an array."""
        return jnp.asarray(self.initial, dtype=dtype or jnp.result_type(float))

    def to_unconstrained(self, theta: Array) -> Array:
        """z with θ = s softplus(z) (positive entries) or θ = s z."""
        s = jnp.asarray(self.scale, theta.dtype)
        pos = np.asarray(self.positive)
        u = theta / s
        # softplus⁻¹(u) = u + log(−expm1(−u)), stable for u > 0
        inv = u + jnp.log(-jnp.expm1(-jnp.where(pos, jnp.maximum(u, 1e-12), 1.0)))
        return jnp.where(pos, inv, u)

    def from_unconstrained(self, z: Array) -> Array:
        """θ from z (inverse of :meth:`to_unconstrained`)."""
        s = jnp.asarray(self.scale, z.dtype)
        return s * jnp.where(np.asarray(self.positive), jax.nn.softplus(z), z)


def field_parameterization(
    base: PyTree,
    fields: tuple[str, ...],
    *,
    initial: tuple[float, ...] | None = None,
    positive: tuple[bool, ...] | None = None,
) -> Parameterization:
    """Identify named fields of a params dataclass; ``"damping[1]"`` picks one element.

    Args:
        base: params dataclass (with ``.replace``) holding every other value.
        fields: field names, ``name`` or ``name[i]`` for an array field.
        initial: θ₀ (default: the base values).
        positive: constraint flags (default: all positive).
    """
    specs = []
    for f in fields:
        name, idx = f, None
        if f.endswith("]") and "[" in f:
            name, rest = f[:-1].split("[", 1)
            idx = int(rest)
        if not hasattr(base, name):
            raise ValueError(f"{type(base).__name__} has no field {name!r}")
        specs.append((name, idx))

    def to_params(theta):
        changes: dict[str, Any] = {}
        for i, (name, idx) in enumerate(specs):
            if idx is None:
                changes[name] = theta[i]
            else:
                cur = changes.get(name, jnp.asarray(getattr(base, name), theta.dtype))
                changes[name] = cur.at[idx].set(theta[i])
        return base.replace(**changes)

    if initial is None:
        initial = tuple(
            float(getattr(base, n) if i is None else np.asarray(getattr(base, n))[i])
            for n, i in specs
        )
    positive = positive if positive is not None else (True,) * len(fields)
    return Parameterization(tuple(fields), to_params, tuple(initial), tuple(positive))


def fix_parameters(param: Parameterization, values: dict) -> Parameterization:
    """The same model with some entries of θ held at known values instead of fitted.

        θ_full = (θ_free, θ_fixed),   to_params(θ_free) = param.to_params(θ_full)

    The free entries keep their order, initial values, constraints and scales. Fixing
    one rigid-body parameter is what makes a torque gain identifiable (a gain scales
    the whole equation of motion together with every other parameter).

    Args:
        param: the full parameterisation (p entries).
        values: name → value [the entry's unit] of each held entry; a positive entry's
            value must be > 0.

    Returns:
        A :class:`Parameterization` of the p − len(values) free entries.

    Raises:
        ValueError: an unknown name (the message lists the allowed ones), a non-finite
            value, a positive entry held at a value ≤ 0, or no entry left free.
    """
    unknown = sorted(set(values) - set(param.names))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {list(param.names)}")
    for n, v in values.items():
        ok = isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
        if not ok or (param.positive[param.names.index(n)] and not v > 0):
            kind = "a finite number > 0" if param.positive[param.names.index(n)] else "finite"
            raise ValueError(f"{n} must be {kind}, got {v!r}")
    free = [i for i, n in enumerate(param.names) if n not in values]
    if not free:
        raise ValueError(f"every parameter of {list(param.names)} is fixed: nothing to fit")
    held = [param.names.index(n) for n in values]
    held_values = [float(values[param.names[i]]) for i in held]
    free_idx, held_idx = np.asarray(free), np.asarray(held, int)

    def to_params(theta):
        full = jnp.zeros(param.size, theta.dtype).at[free_idx].set(theta)
        full = full.at[held_idx].set(jnp.asarray(held_values, theta.dtype))
        return param.to_params(full)

    return Parameterization(
        tuple(param.names[i] for i in free),
        to_params,
        tuple(param.initial[i] for i in free),
        tuple(param.positive[i] for i in free),
        tuple(param.scale[i] for i in free),
    )
