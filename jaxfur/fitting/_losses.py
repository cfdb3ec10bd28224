"""Losses for images the model did not render: robust losses, blurred residuals, pyramids.

- Robust losses (``huber``, ``cauchy``) as iteratively reweighted least squares inside LM
  (B. Triggs et al., *Bundle adjustment: a modern synthesis*, 2000, section 4.3): each
  step weighs every residual by ``w = rho'(r) / r`` at the point where the Jacobian is
  taken, so the normal equations are ``JᵀWJ z = -JᵀWr``; steps are accepted on the robust
  loss itself, ``sum rho(r)``. Both weights majorise their loss (rho is concave in r²), so
  an accepted IRLS step never raises it. The scale ``delta`` is in loss units.
- Blurred residuals: a Gaussian of ``sigma`` pixels applied to the masked residual and
  normalised by the blurred mask (normalised convolution: the silhouette is not darkened by
  the zeros outside it), ``B(m r) / B(m)``; linear, so the Jacobian is blurred alike.
- Pooled residuals: the mean residual of square blocks of pixels, within the fit's tiles
  (``pooled``); the photo default (``default_pool``).
- Pyramids: 2x2 box pooling of the G-buffer (vectors averaged, renormalised by the shader;
  a pooled pixel is covered only if all four are) and of the targets, coarse to fine.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..model._gbuffer import GBuffer
from ..model._split import GBUFFER_ROOTS

ROBUST = ("l2", "huber", "cauchy")
# the usual tuning constants (95 % efficiency under Gaussian noise), times the robust sigma
TUNING = {"huber": 1.345, "cauchy": 2.385}


def check_loss(loss: str) -> str:
    """A loss name of ``ROBUST``.

    Arguments
    ---------
    loss
        ``l2``, ``huber`` or ``cauchy``.

    Returns
    -------
    ``loss``; another name raises ``ValueError`` listing ``ROBUST``.
    """
    if loss not in ROBUST:
        raise ValueError(f"unknown loss {loss!r}; choose from {', '.join(ROBUST)}")
    return loss


def rho(r, delta, loss: str):
    """The loss of each residual (both robust ones equal ``r²/2`` for small ``r``).

    Arguments
    ---------
    r
        Residuals (any shape).
    delta
        The robust scale (loss units).
    loss
        ``l2`` (``r²/2``), ``huber`` or ``cauchy``.

    Returns
    -------
    ``rho(r)``, same shape.
    """
    if loss == "l2":
        return 0.5 * r * r
    delta = jnp.asarray(delta, r.dtype)
    a = jnp.abs(r)
    if loss == "huber":
        return jnp.where(a <= delta, 0.5 * r * r, delta * (a - 0.5 * delta))
    return 0.5 * delta * delta * jnp.log1p((r / delta) ** 2)


def weight(r, delta, loss: str):
    """The IRLS weight ``rho'(r) / r``.

    Arguments
    ---------
    r, delta, loss
        As ``rho``'s.

    Returns
    -------
    The weights, same shape (1 for l2).
    """
    if loss == "l2":
        return jnp.ones_like(r)
    delta = jnp.asarray(delta, r.dtype)
    a = jnp.abs(r)
    if loss == "huber":
        return jnp.where(a <= delta, 1.0, delta / jnp.where(a <= delta, 1.0, a))
    return 1 / (1 + (r / delta) ** 2)


def robust_scale(r: np.ndarray, mask: np.ndarray, loss: str) -> float:
    """The default ``delta``: the tuning constant times the robust sigma (1.4826 MAD) of the
    residuals over the mask (host, float64); a floor keeps it positive for a perfect start.

    Arguments
    ---------
    r
        Residuals.
    mask
        Where they count (broadcast to ``r``).
    loss
        ``huber`` or ``cauchy`` (their ``TUNING``; 1 otherwise).

    Returns
    -------
    The scale (> 0).
    """
    v = np.asarray(r, np.float64)[np.broadcast_to(np.asarray(mask, bool), r.shape)]
    if v.size == 0:
        return 1.0
    mad = 1.4826 * float(np.median(np.abs(v - np.median(v))))
    return TUNING.get(loss, 1.0) * max(mad, 1e-6 * max(float(np.max(np.abs(v))), 1e-30), 1e-12)


def gaussian_kernel(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps.

    Arguments
    ---------
    sigma
        In pixels.

    Returns
    -------
    The taps out to 3 sigma (an odd count), summing to 1.
    """
    half = max(1, int(math.ceil(3 * sigma)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def halo(sigma: float) -> int:
    """Rows a blurred block reads above and below itself.

    Arguments
    ---------
    sigma
        The blur in pixels (0: none).

    Returns
    -------
    The number of rows (0 without a blur).
    """
    return 0 if sigma <= 0 else (len(gaussian_kernel(sigma)) - 1) // 2


def blur_rows_cols(x, kernel: np.ndarray, valid_rows: bool):
    """Separable blur of ``x`` (``(..., rows, w)``): along the columns with zero padding
    (``same`` size), along the rows ``valid`` (the result loses ``2 halo`` rows) or
    ``same``. Two 1-D convolutions (``lax.conv``: one op each, which keeps the fit's
    program small to compile where a sum of shifted slices is one op per tap).

    Arguments
    ---------
    x
        ``(..., rows, w)``.
    kernel
        ``gaussian_kernel``'s taps.
    valid_rows
        Along the rows ``valid`` (``True``) or ``same``.

    Returns
    -------
    ``(..., rows', w)``.
    """
    lead, (rows, w) = x.shape[:-2], x.shape[-2:]
    k = jnp.asarray(kernel, x.dtype)
    half = (len(kernel) - 1) // 2
    y = x.reshape(-1, 1, rows, w)  # (batch, channel 1, rows, w)
    y = jax.lax.conv_general_dilated(y, k.reshape(1, 1, 1, -1), (1, 1), [(0, 0), (half, half)])
    pad_rows = (0, 0) if valid_rows else (half, half)
    y = jax.lax.conv_general_dilated(y, k.reshape(1, 1, -1, 1), (1, 1), [pad_rows, (0, 0)])
    return y.reshape(*lead, y.shape[-2], w)


def pool_gbuffer(gb: GBuffer) -> GBuffer:
    """The G-buffer at half the size (2x2 box; odd edges dropped); a pooled pixel is
    covered only if all four are, so no silhouette pixel mixes fur and background.

    Arguments
    ---------
    gb
        A ``GBuffer`` (any leading axes).

    Returns
    -------
    The pooled ``GBuffer`` (vectors averaged: the shader renormalises them).
    """

    def pool(x, reduce=jnp.mean):
        return None if x is None else reduce(_blocks_2x2(x), axis=(-3, -1))

    names = ("mask", *GBUFFER_ROOTS)  # every plane (the cast shadows' too)
    pooled = tuple(pool(getattr(gb, n), jnp.all if n == "mask" else jnp.mean) for n in names)
    # tree_at, not the constructor: a G-buffer stacked per view (a leading target axis,
    # stack_views) is pooled alike, and GBuffer() checks one view's (3, h, w)
    return eqx.tree_at(
        lambda g: tuple(getattr(g, n) for n in names), gb, pooled, is_leaf=lambda x: x is None
    )


def _blocks_2x2(x):
    """``(..., h, w) -> (..., h // 2, 2, w // 2, 2)``, odd edges dropped (NumPy or JAX)."""
    h2, w2 = x.shape[-2] // 2, x.shape[-1] // 2
    x = x[..., : 2 * h2, : 2 * w2]
    return x.reshape(*x.shape[:-2], h2, 2, w2, 2)


def pool_images(x: np.ndarray) -> np.ndarray:
    """Images at half the size (2x2 mean, odd edges dropped).

    Arguments
    ---------
    x
        ``(..., h, w)``.

    Returns
    -------
    ``(..., h // 2, w // 2)``.
    """
    return _blocks_2x2(np.asarray(x)).mean(axis=(-3, -1))


def pool_masks(m: np.ndarray) -> np.ndarray:
    """Masks at half the size: a pooled pixel is kept only if all four are.

    Arguments
    ---------
    m
        ``(..., h, w)``.

    Returns
    -------
    ``(..., h // 2, w // 2)``.
    """
    return _blocks_2x2(np.asarray(m)).min(axis=(-3, -1))


def pyramid_levels(h: int, w: int, levels: int, min_side: int = 16) -> int:
    """How many pyramid levels can be made.

    Arguments
    ---------
    h, w
        The finest size.
    levels
        Levels asked for.
    min_side
        The coarsest side allowed.

    Returns
    -------
    The levels (>= 1) while the coarsest side stays >= ``min_side``.
    """
    n = 1
    while n < levels and min(h, w) >> n >= min_side:
        n += 1
    return n


POOLS = (1, 2, 4, 8)  # the block sides a pooled residual may have: divisors of the fit's tile
# A photo fit's residual: 8 x 8 blocks (README, *Fitting*: on the ten strand references the
# mean blurred ΔE 2.52 -> 2.45 and the highlights' 7.74 -> 6.63, per pixel 5.61 -> 5.68)
PHOTO_POOL_PX = 8


def default_pool(pool, blur: float, target_kind: str) -> int:
    """A fit's ``pool``, ``None`` giving the target kind's default: ``PHOTO_POOL_PX`` for a
    ``photo`` without a blurred residual, else 1; a given one is checked (``POOLS``, not
    with ``blur``)."""
    if pool is None:
        return PHOTO_POOL_PX if target_kind == "photo" and not blur > 0 else 1
    if isinstance(pool, bool) or pool not in POOLS:
        raise ValueError(f"pool = {pool!r}: expected a block side of {', '.join(map(str, POOLS))}")
    if pool > 1 and blur > 0:
        raise ValueError(f"pool = {pool} with blur = {blur}: choose one way to average")
    return int(pool)


def pooled(r, m, k: int):
    """The residual of ``k x k`` blocks, spread back over their pixels: each pixel holds
    ``sum_b(m r) / (k sqrt(sum_b m))`` of its block ``b`` (0 where the mask misses the
    block), so that the block's ``k²`` squares sum to ``(sum_b m r)² / sum_b m``: the
    squared mean residual, weighted by the pixels it is the mean of, as ``k²`` pixels of a
    uniform residual weigh. A robust loss of these values is the same loss of the block's
    value with its scale times ``k`` (``k² rho_delta(x / k) = rho_{k delta}(x)`` for Huber;
    the default scale, from the residuals' spread, takes that factor with it). Linear in
    ``r``: the Jacobian is pooled alike. The strands and glints of a photograph average out
    within a block, as in ``blur`` (the metric's blur, ``_regions``), where the pixels
    stay independent of their neighbours outside it: no halo rows, and the pass still skips
    the blocks no mask covers.

    Arguments
    ---------
    r
        ``(..., rows, w)`` masked residuals, ``rows`` and ``w`` multiples of ``k``.
    m
        The mask, broadcasting against ``r``.
    k
        The block's side (``POOLS``).

    Returns
    -------
    ``r``'s shape.
    """
    *lead, rows, w = r.shape
    mm = jnp.broadcast_to(m, r.shape)

    def sums(x):
        return jnp.sum(jnp.reshape(x, (*lead, rows // k, k, w // k, k)), axis=(-3, -1))

    num, den = sums(mm * r), sums(mm)
    ok = den > 0
    block = jnp.where(ok, num / (k * jnp.sqrt(jnp.where(ok, den, 1.0))), 0.0)
    return jnp.repeat(jnp.repeat(block, k, axis=-2), k, axis=-1)
