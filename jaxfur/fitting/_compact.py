"""The covered tiles first: a fit's pass skips what no target covers.

A fit's residual is ``(image - target) * mask``: a pixel outside every mask contributes
nothing, yet a pass over the image rows shades it (the object of a strand reference covers
~40 % of its frame). Without a blurred residual every pixel is independent of its
neighbours, so ``prepare`` may reorder them: it moves the ``TILE x TILE`` tiles that some
mask covers to the front, in their image order (a stable sort), and the pass loops over the
blocks of rows that hold them only (a trip count that is data, not part of the program, so
one compiled pass serves every mask of the image size). Tiles stay whole, so the sandwich's
tile sums are sums over the same tiles. The order is an argument of the programs
(``perm``), computed inside ``prepare`` from the masks: nothing is compiled per mask.
"""

from __future__ import annotations

import jax.numpy as jnp


def tile_order(masks, tile: int, rows_per_block: int):
    """The tiles in pass order and the blocks of rows they fill.

    Arguments
    ---------
    masks
        ``(..., H, W)``: the (padded) masks, ``H`` and ``W`` multiples of ``tile``; a tile is
        covered when any mask (any leading index) is non-zero in it.
    tile
        The tile's side in pixels.
    rows_per_block
        Rows of a block of the pass (a multiple of ``tile``).

    Returns
    -------
    ``(perm, blocks)``: ``perm`` ``(H/tile * W/tile,)`` int32, the old tile (row-major) at
    each new position, covered ones first; ``blocks`` (int32 scalar) the blocks of rows that
    hold every covered tile.
    """
    H, W = masks.shape[-2:]
    th, tw = H // tile, W // tile
    m = jnp.reshape(masks != 0, (-1, th, tile, tw, tile))
    covered = jnp.any(m, axis=(0, 2, 4)).reshape(-1)
    perm = jnp.argsort(~covered, stable=True).astype(jnp.int32)
    per_block = (rows_per_block // tile) * tw
    n = jnp.sum(covered.astype(jnp.int32))
    blocks = (n + per_block - 1) // per_block
    return perm, blocks.astype(jnp.int32)


def _tiles(x, tile: int):
    *lead, H, W = x.shape
    t = jnp.reshape(x, (*lead, H // tile, tile, W // tile, tile))
    t = jnp.moveaxis(t, -3, -2)  # (..., th, tw, tile, tile)
    return jnp.reshape(t, (*lead, (H // tile) * (W // tile), tile, tile)), (H, W)


def _untiles(t, shape, tile: int):
    H, W = shape
    *lead, _, _, _ = t.shape
    t = jnp.reshape(t, (*lead, H // tile, W // tile, tile, tile))
    t = jnp.moveaxis(t, -2, -3)
    return jnp.reshape(t, (*lead, H, W))


def permute_tiles(x, perm, tile: int):
    """``x`` ``(..., H, W)`` with its tiles in ``perm``'s order (``tile_order``)."""
    t, shape = _tiles(x, tile)
    return _untiles(jnp.take(t, perm, axis=-3), shape, tile)


def unpermute_tiles(x, perm, tile: int):
    """The inverse of ``permute_tiles``: ``x`` back in image order."""
    t, shape = _tiles(x, tile)
    back = jnp.zeros_like(t).at[..., perm, :, :].set(t)
    return _untiles(back, shape, tile)
