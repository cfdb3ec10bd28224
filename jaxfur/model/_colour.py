"""sRGB transfer functions and CIELAB (SPEC 6: linear everywhere else, sRGB only at 8 bits)."""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

# IEC 61966-2-1: encoded = SLOPE x below LINEAR_KNEE, else SCALE x^(1/GAMMA) - OFFSET.
# Shared with the resolve pass's srgb_encode (shaders/resolve.frag) as generated #defines.
SRGB_LINEAR_KNEE = 0.0031308
SRGB_SLOPE = 12.92
SRGB_SCALE = 1.055
SRGB_OFFSET = 0.055
SRGB_GAMMA = 2.4
_SRGB_ENCODED_KNEE = 0.04045  # SLOPE * LINEAR_KNEE, as the standard rounds it


def srgb_encode(x: Float[Array | np.ndarray, "..."]) -> Float[Array, "..."]:
    """Linear [0, 1] -> sRGB-encoded [0, 1] (IEC 61966-2-1).

    Arguments:
        x: linear values, any shape; clipped to [0, 1] (encoding is for 8-bit output).

    Returns:
        The sRGB-encoded values in [0, 1], same shape.
    """
    return _srgb_encode(x, jnp)


def _srgb_encode(x, xp):
    """``srgb_encode`` in the array module ``xp`` (NumPy for 8-bit output: no program)."""
    x = xp.clip(x, 0, 1)
    lo = SRGB_SLOPE * x
    hi = SRGB_SCALE * xp.power(xp.maximum(x, SRGB_LINEAR_KNEE), 1 / SRGB_GAMMA) - SRGB_OFFSET
    return xp.where(x <= SRGB_LINEAR_KNEE, lo, hi)


def srgb_decode(v: Float[Array | np.ndarray, "..."]) -> Float[Array, "..."]:
    """sRGB-encoded [0, 1] -> linear [0, 1] (IEC 61966-2-1).

    Arguments:
        v: encoded values, any shape (an 8-bit image / 255); clipped to [0, 1].

    Returns:
        Linear values in [0, 1], same shape.
    """
    v = jnp.clip(v, 0, 1)
    lo = v / SRGB_SLOPE
    hi = jnp.power((jnp.maximum(v, _SRGB_ENCODED_KNEE) + SRGB_OFFSET) / SRGB_SCALE, SRGB_GAMMA)
    return jnp.where(v <= _SRGB_ENCODED_KNEE, lo, hi)


def to_uint8(linear: Float[Array | np.ndarray, "3 h w"]) -> np.ndarray:
    """Planar linear RGB -> ``(h, w, 3)`` uint8 sRGB.

    Arguments:
        linear: ``(3, h, w)`` linear RGB (values above 1 clip to white).

    Returns:
        ``(h, w, 3)`` uint8 sRGB.

    Raises:
        ValueError: the image is not planar RGB or holds NaN/Inf.
    """
    arr = np.asarray(linear, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[0] != 3:
        raise ValueError(f"expected a planar (3, h, w) image, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"image holds {int((~np.isfinite(arr)).sum())} non-finite values")
    # looked up by the value's float32 bits (in NumPy: no program to compile; 4x faster
    # than encoding every value): _uint8_buckets
    base, step = _uint8_buckets()
    arr = np.ascontiguousarray(arr)
    # negative values read as negative bits: bucket 0
    bucket = np.clip(arr.view(np.int32) >> _BUCKET_BITS, 0, base.size - 1).astype(np.intp)
    codes = np.take(base, bucket)
    codes += arr >= np.take(step, bucket)
    return np.ascontiguousarray(codes.transpose(1, 2, 0))


_BUCKET_BITS = 13  # float32 values a bucket: 2^13 consecutive bit patterns


def _uint8_code(x32: np.ndarray) -> np.ndarray:
    """The 8-bit sRGB code of float32 linear values: ``round(255 srgb_encode(x))``, encoded
    in float64 (the definition ``to_uint8``'s thresholds are found from)."""
    x = np.asarray(x32, np.float32).astype(np.float64)
    return np.round(_srgb_encode(x, np) * 255).astype(np.uint8)


@functools.cache
def _uint8_thresholds() -> np.ndarray:
    """``t[v - 1]``, v = 1..255: the smallest float32 whose ``_uint8_code`` is at least ``v``,
    found by bisection over the float32 bit patterns of [0, 1] (non-negative floats order as
    their bits), so ``searchsorted(t, x, side="right")`` is ``_uint8_code(x)`` for every
    float32 ``x`` (the code is non-decreasing in ``x``; negative values give 0 and values
    above 1 give 255, as the clip does). ``tests/model/test_colour.py`` checks it near every
    threshold, and under ``--extensive`` on every float32 of [0, 1]."""
    v = np.arange(1, 256)
    lo = np.zeros(255, np.int64)  # the code at lo is below v, at hi at least v
    hi = np.full(255, int(np.float32(1).view(np.int32)), np.int64)
    while (hi - lo > 1).any():
        mid = (lo + hi) // 2
        ok = _uint8_code(mid.astype(np.int32).view(np.float32)) >= v
        hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
    return hi.astype(np.int32).view(np.float32)


@functools.cache
def _uint8_buckets() -> tuple[np.ndarray, np.ndarray]:
    """``to_uint8``'s tables over the float32 bit patterns of [0, 1] in buckets of
    ``2^_BUCKET_BITS``: ``base[b]``, the code of the bucket's first value, and ``step[b]``,
    the threshold (``_uint8_thresholds``) inside it, or +inf. No bucket holds two thresholds
    (checked here: consecutive ones are >= 3e-4 apart, 1e5 float32 steps and more), so a
    value's code is ``base[b] + (x >= step[b])``. Values above 1 fall in the bucket of 1
    (code 255) and negative ones, whose bits read negative, in bucket 0 (code 0)."""
    n = (int(np.float32(1).view(np.int32)) >> _BUCKET_BITS) + 1
    first = (np.arange(n, dtype=np.int64) << _BUCKET_BITS).astype(np.int32).view(np.float32)
    base = _uint8_code(first)
    thresholds = _uint8_thresholds()
    where = thresholds.view(np.int32) >> _BUCKET_BITS
    if np.unique(where).size != where.size:
        raise RuntimeError("two 8-bit thresholds in one bucket: narrow _BUCKET_BITS")
    step = np.full(n, np.inf, np.float32)
    step[where] = thresholds
    base[where] = np.arange(255, dtype=np.uint8)  # below the threshold: the code before
    return base, step


# -- CIE L*a*b* (D65), differentiable: for the photo calibration and as a fitting loss space

# linear sRGB -> XYZ (IEC 61966-2-1, D65 white)
_RGB_TO_XYZ = (
    (0.4124564, 0.3575761, 0.1804375),
    (0.2126729, 0.7151522, 0.0721750),
    (0.0193339, 0.1191920, 0.9503041),
)
D65_WHITE = (0.95047, 1.00000, 1.08883)
_DELTA = 6 / 29


def _lab_f(t, xp=jnp):
    # t^(1/3) above delta^3, the linear toe below; the cube root never sees t <= delta^3,
    # so its infinite slope at 0 cannot reach a gradient (double where)
    cube = t > _DELTA**3
    return xp.where(cube, xp.cbrt(xp.where(cube, t, 1.0)), t / (3 * _DELTA**2) + 4 / 29)


def linear_to_lab(rgb: Float[Array, "3 *hw"], white=D65_WHITE) -> Float[Array, "3 *hw"]:  # noqa: F821
    """Planar linear sRGB -> planar CIE L*a*b* under a D65 white; differentiable.

    Arguments:
        rgb: ``(3, ...)`` linear sRGB.
        white: the reference white's XYZ (default D65).

    Returns:
        ``(3, ...)`` L* in [0, 100], a*, b*.
    """
    return _linear_to_lab(rgb, white, jnp)


def _linear_to_lab(rgb, white, xp):
    """``linear_to_lab`` in the array module ``xp`` (``jnp``, or ``np`` on the host: no
    XLA program, float64)."""
    xyz = [sum(_RGB_TO_XYZ[i][j] * rgb[j] for j in range(3)) / white[i] for i in range(3)]
    fx, fy, fz = (_lab_f(v, xp) for v in xyz)
    return xp.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)])


def _lab_f_inverse(f, xp=jnp):
    # t = f^3 above delta, the toe's inverse below (both branches finite everywhere)
    return xp.where(f > _DELTA, f**3, 3 * _DELTA**2 * (f - 4 / 29))


# XYZ -> linear sRGB: the inverse of _RGB_TO_XYZ (IEC 61966-2-1's rounded matrix, inverted
# here so that lab_to_linear inverts linear_to_lab to rounding)
_XYZ_TO_RGB = tuple(map(tuple, np.linalg.inv(np.array(_RGB_TO_XYZ)).tolist()))


def lab_to_linear(lab: Float[Array, "3 *hw"], white=D65_WHITE) -> Float[Array, "3 *hw"]:  # noqa: F821
    """Planar CIE L*a*b* (D65) -> planar linear sRGB: the inverse of ``linear_to_lab``.

    Colours outside the sRGB gamut come back with components below 0 or above 1 (kept,
    not clipped: ``linear_to_lab`` of the result is ``lab`` again).

    Arguments:
        lab: ``(3, ...)`` L*, a*, b*.
        white: the reference white's XYZ (default D65).

    Returns:
        ``(3, ...)`` linear sRGB.
    """
    return _lab_to_linear(lab, white, jnp)


def _lab_to_linear(lab, white, xp):
    """``lab_to_linear`` in the array module ``xp`` (``jnp``, or ``np`` on the host)."""
    fy = (lab[0] + 16) / 116
    f = (fy + lab[1] / 500, fy, fy - lab[2] / 200)
    xyz = [_lab_f_inverse(f[i], xp) * white[i] for i in range(3)]
    return xp.stack([sum(_XYZ_TO_RGB[i][j] * xyz[j] for j in range(3)) for i in range(3)])


def srgb_to_lab(srgb: Float[Array, "3 *hw"]) -> Float[Array, "3 *hw"]:  # noqa: F821
    """Planar sRGB-encoded values in [0, 1] -> CIE L*a*b* (D65).

    Arguments:
        srgb: ``(3, ...)`` encoded values in [0, 1].

    Returns:
        ``(3, ...)`` L*, a*, b*.
    """
    return linear_to_lab(srgb_decode(srgb))
