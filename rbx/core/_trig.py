"""sin and cos that vectorise on every backend, with exact derivatives.

XLA:CPU lowers ``jnp.sin``/``jnp.cos`` to a scalar libm call per element, so
a vmapped rollout whose cost is dominated by trigonometry runs at scalar
speed on the CPU. These are ports of Cephes' ``sin``/``cos`` (double) and
``sinf``/``cosf`` (single) written with plain arithmetic, which XLA fuses
and LLVM vectorises:

    x = j·π/4 + z,  j even,  |z| ≤ π/4   (Cody–Waite reduction, π/4 split in 3 parts)
    sin z ≈ z + z³ P(z²),   cos z ≈ 1 − z²/2 + z⁴ Q(z²)   (minimax P, Q)

Accuracy: within 2 ulp of the correctly rounded value for |x| ≤ 1e8 rad in
float64 and |x| ≤ 8192 rad in float32 (the reduction is exact there); the
error grows beyond. Derivatives are defined by ``custom_jvp``
(d sin = cos, d cos = −sin), so forward and reverse mode of any order are
exact. Used by the shipped systems; ``jnp.sin`` works just as well in a
user's own energies.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

_SIN64 = (
    1.58962301576546568060e-10,
    -2.50507477628578072866e-8,
    2.75573136213857245213e-6,
    -1.98412698295895385996e-4,
    8.33333333332211858878e-3,
    -1.66666666666666307295e-1,
)
_COS64 = (
    -1.13585365213876817300e-11,
    2.08757008419747316778e-9,
    -2.75573141792967388112e-7,
    2.48015872888517045348e-5,
    -1.38888888888730564116e-3,
    4.16666666666665929218e-2,
)
_DP64 = (7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15)
_SIN32 = (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1)
_COS32 = (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)
_DP32 = (0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8)


def _horner(coeffs, z):
    r = jnp.asarray(coeffs[0], z.dtype)
    for c in coeffs[1:]:
        r = r * z + c
    return r


@jax.jit
def _sin_cos_reduced(x):
    """(sin z, cos z, j mod 8) with x = j π/4 + z, j even."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    single = jnp.finfo(x.dtype).bits <= 32
    sc, cc, (d1, d2, d3) = (_SIN32, _COS32, _DP32) if single else (_SIN64, _COS64, _DP64)
    j = jnp.floor(x * (4.0 / np.pi))
    j = j + jnp.mod(j, 2.0)
    z = ((x - j * d1) - j * d2) - j * d3
    zz = z * z
    s = z + z * zz * _horner(sc, zz)
    c = 1.0 - 0.5 * zz + zz * zz * _horner(cc, zz)
    return s, c, jnp.mod(j, 8.0)


@jax.custom_jvp
def sincos(x):
    """(sin x, cos x) from one range reduction; any shape, keeps dtype.

    Its derivative reuses the primal outputs, d(sin, cos) = (cos, −sin) dx, so
    nested derivatives (the engine's forward-over-forward M and bias) add only
    multiplications, never another polynomial evaluation.
    """
    s, c, j = _sin_cos_reduced(x)
    swap = (j == 2) | (j == 6)  # x in the quadrants where sin and cos trade places
    sin_x = jnp.where(swap, c, s)
    cos_x = jnp.where(swap, s, c)
    sin_x = jnp.where(j >= 4, -sin_x, sin_x)
    cos_x = jnp.where((j == 2) | (j == 4), -cos_x, cos_x)
    return sin_x, cos_x


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


@jax.jit
def sin(x):
    """sin x, vectorisable (accuracy in the module docstring); any shape, keeps dtype."""
    return sincos(x)[0]


@jax.jit
def cos(x):
    """cos x, vectorisable (accuracy in the module docstring); any shape, keeps dtype."""
    return sincos(x)[1]
