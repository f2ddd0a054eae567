"""Equilibria of the potential and the energy barrier around a minimum."""

from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np


def stable_equilibrium(system, params, *, grid: int = 24, newton_steps: int = 30) -> np.ndarray:
    """A minimum q* of the potential V(q), shape ``(n,)`` [rad].

    Grid search over [−π, π)ⁿ (``grid`` points per axis), then Newton on
    ∇V(q) = 0 from the lowest grid point:  q ← q − (∇²V)⁻¹ ∇V.

    q* is an equilibrium of the unforced system (τ = 0) only if the
    non-conservative force vanishes at rest, Q_nc(q*, 0) = 0: a constant
    torque offset τ₀ moves the equilibrium to G(q) = −τ₀, which this does not
    solve.
    """
    return np.asarray(_stable_equilibrium(system, params, grid, newton_steps))


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def _stable_equilibrium(system, params, grid, newton_steps):
    n = system.n_q
    axis = jnp.linspace(-math.pi, math.pi, grid, endpoint=False)
    pts = jnp.stack(jnp.meshgrid(*([axis] * n), indexing="ij"), -1).reshape(-1, n)
    V = jax.vmap(lambda q: system.potential_energy(params, q))(pts)
    grad = jax.grad(lambda q_: system.potential_energy(params, q_))
    hess = jax.hessian(lambda q_: system.potential_energy(params, q_))

    def newton(_, q):
        return q - jnp.linalg.solve(hess(q) + 1e-12 * jnp.eye(n, dtype=q.dtype), grad(q))

    return jax.lax.fori_loop(0, newton_steps, newton, pts[jnp.argmin(V)])


def energy_barrier(system, params, q_min) -> float:
    """Lowest potential among the other equilibria q_min + π·c, c ∈ {0, 1}ⁿ ∖ {0} [J].

        E_b = min_c V(q_min + π c)

    For planar chains of revolute joints these are the "some links up"
    equilibria (the pendulum's upright, the 2R arm's saddles); a damped
    trajectory whose energy T + V falls below E_b can no longer leave the well
    of q_min (its energy never increases), so it converges to that well's
    equilibrium set. The value is absolute; subtract V(q_min) for the height.
    """
    n = system.n_q
    q_min = np.asarray(q_min, dtype=float)
    combos = np.asarray([c for c in itertools.product((0.0, 1.0), repeat=n) if any(c)])
    return float(_min_potential(system, params, jnp.asarray(q_min + math.pi * combos)))


@functools.partial(jax.jit, static_argnums=0)
def _min_potential(system, params, qs):
    return jnp.min(jax.vmap(lambda q: system.potential_energy(params, q))(qs))
