"""Argument checks shared by every rollout entry point (simulate, simulate_final, sweep).

Each check raises :class:`ValueError` naming the argument, the value given and
what is allowed. Values that are traced (``simulate`` called inside ``jit`` or
``vmap``) cannot be inspected and pass unchecked.
"""

from __future__ import annotations

import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from ..core.internal import System
from ._integrators import Integrator, integrator


def _traced(x) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_steps(steps) -> int:
    """N: an int ≥ 1 (NumPy integers accepted, bools and floats refused)."""
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    return int(steps)


def check_dt(dt):
    """h: a finite number > 0 [s] (unchecked when traced)."""
    if _traced(dt):
        return dt
    try:
        h = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}") from None
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
    return dt


def check_t0(t0):
    """t₀: a finite number [s] (unchecked when traced)."""
    if _traced(t0):
        return t0
    try:
        t = float(t0)
    except (TypeError, ValueError):
        raise ValueError(f"t0 must be a finite number [s], got {t0!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"t0 must be a finite number [s], got {t0!r}")
    return t0


def check_save_every(save_every, steps: int, *, optional: bool = False):
    """k: an int ≥ 1 dividing N (or ``None`` when ``optional``)."""
    if save_every is None and optional:
        return None
    ok = (
        not isinstance(save_every, bool)
        and isinstance(save_every, numbers.Integral)
        and save_every >= 1
        and steps % save_every == 0
    )
    if not ok:
        allowed = "None or " if optional else ""
        raise ValueError(
            f"save_every must be {allowed}an int >= 1 dividing steps={steps}, got {save_every!r}"
        )
    return int(save_every)


def check_reduce(reduce, init, where: str):
    """A reduction needs an initial carry; without one the carry is ``None``."""
    if reduce is None:
        return None
    if not callable(reduce):
        raise ValueError(f"{where}: reduce must be a callable or None, got {reduce!r}")
    if init is None:
        raise ValueError(f"{where}: reduce needs an init carry (init=None given)")
    return init


def _floating(x, name: str, dtype=None):
    """``x`` as a floating array: integers and bools become ``dtype`` (default float)."""
    if jnp.issubdtype(x.dtype, jnp.complexfloating):
        raise ValueError(f"{name} must be real, got dtype {x.dtype}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float) if dtype is None else dtype)
    return x


def _check_finite(x, name: str):
    if _traced(x):
        return
    bad = ~np.isfinite(np.asarray(x))
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} must be finite, got {float(np.asarray(x)[idx])} at index {idx}; "
            "initial states must be finite numbers"
        )


def check_initial_state(system: System, q0, qd0):
    """(q₀, q̇₀) as floating arrays of shape ``(n,)`` and one dtype.

    Scalars are promoted to shape (1,); integer arrays become JAX's default
    float; q̇₀ takes q₀'s dtype; non-finite entries are refused.
    """
    q0 = _floating(jnp.atleast_1d(jnp.asarray(q0)), "q0")
    qd0 = jnp.atleast_1d(jnp.asarray(qd0))
    if jnp.issubdtype(qd0.dtype, jnp.complexfloating):
        raise ValueError(f"qd0 must be real, got dtype {qd0.dtype}")
    qd0 = qd0.astype(q0.dtype)
    if q0.shape != (system.n_q,) or qd0.shape != (system.n_v,):
        raise ValueError(
            f"q0 and qd0 must have shapes ({system.n_q},) and ({system.n_v},) for "
            f"{system.name}, got {q0.shape} and {qd0.shape}"
        )
    _check_finite(q0, "q0")
    _check_finite(qd0, "qd0")
    return q0, qd0


def check_initial_states(system: System, q0s, qd0s):
    """B initial states as host arrays of shape ``(B, n)``, B ≥ 1, one floating dtype.

    With n = 1 a vector of B values is accepted for each.
    """
    q0s, qd0s = np.asarray(q0s), np.asarray(qd0s)
    if np.iscomplexobj(q0s) or np.iscomplexobj(qd0s):
        raise ValueError("q0s and qd0s must be real")
    if not np.issubdtype(q0s.dtype, np.floating):
        q0s = q0s.astype(jnp.result_type(float))
    qd0s = qd0s.astype(q0s.dtype)
    n, nv = system.n_q, system.n_v
    if q0s.ndim == 1 and n == 1:
        q0s, qd0s = q0s[:, None], qd0s.reshape(-1, 1)
    if q0s.ndim != 2 or q0s.shape[1] != n or qd0s.shape != (q0s.shape[0], nv):
        raise ValueError(
            f"q0s and qd0s must have shapes (B, {n}) and (B, {nv}) for {system.name}, "
            f"got {q0s.shape} and {qd0s.shape}"
        )
    if q0s.shape[0] == 0:
        raise ValueError(
            f"q0s and qd0s hold no initial state (shape {q0s.shape}); a sweep needs B >= 1"
        )
    _check_finite(q0s, "q0s")
    _check_finite(qd0s, "qd0s")
    return q0s, qd0s


def check_rollout(*, method, steps, dt, t0) -> tuple[Integrator, int]:
    """The scalar arguments every rollout shares; returns (integrator, steps)."""
    rule = integrator(method)
    steps = check_steps(steps)
    check_dt(dt)
    check_t0(t0)
    return rule, steps
