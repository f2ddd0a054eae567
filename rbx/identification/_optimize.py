"""A cache of compiled fitting solvers, one per static configuration."""

from __future__ import annotations

import functools

import jax


@functools.lru_cache(maxsize=64)
def _jitted_cached(factory, system, param, options):
    return jax.jit(factory(system, param, **dict(options)))


def jitted_solver(factory, system, param, **options):
    """``jax.jit(factory(system, param, **options))``, built once per static configuration.

    Repeated fits with the same model (cross-validation folds, seeds) then reuse
    one compiled solver instead of recompiling a fresh closure per call.
    """
    return _jitted_cached(factory, system, param, tuple(sorted(options.items())))
