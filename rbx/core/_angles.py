"""Angle wrapping."""

from __future__ import annotations

import math

import jax.numpy as jnp

from ._types import Array


def wrap_angle(x: Array, *, centre=0.0) -> Array:
    """Wrap angles into the half-open interval [c − π, c + π) about ``centre`` c [rad].

        w(x) = (x − c + π) mod 2π − π + c

    so w(x) − x is a multiple of 2π and w(c + π) = c − π. Elementwise, any
    shape; ``centre`` broadcasts. Keeps a floating input's dtype (integers
    become JAX's default float). Differentiable with dw/dx = 1 everywhere
    except on the cut x = c + π + 2πk.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    c = jnp.asarray(centre, x.dtype)
    return jnp.mod(x - c + math.pi, 2 * math.pi) - math.pi + c
