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
