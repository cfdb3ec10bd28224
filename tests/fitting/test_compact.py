"""The covered-tiles-first layout of a fit's pass (``fitting/_compact.py``)."""

import numpy as np
import pytest

from jaxfur.fitting._compact import permute_tiles, tile_order, unpermute_tiles


@pytest.mark.parametrize("seed", range(4))
def test_covered_tiles_first_in_image_order_and_the_blocks_they_fill(seed):
    rng = np.random.default_rng(seed)
    th, tw, tile, rows = 5, 3, 4, 8  # blocks of two rows of tiles: 6 tiles a block
    cov = rng.random((th, tw)) < 0.4
    masks = np.zeros((2, th * tile, tw * tile))
    for i, j in zip(*np.nonzero(cov)):  # one covered pixel somewhere in the tile, one target
        masks[rng.integers(2), i * tile + rng.integers(tile), j * tile + rng.integers(tile)] = 1
    perm, blocks = tile_order(masks, tile, rows)
    flat = cov.reshape(-1)
    want = list(np.nonzero(flat)[0]) + list(np.nonzero(~flat)[0])  # a stable partition
    assert list(np.asarray(perm)) == want
    assert int(blocks) == -(-int(flat.sum()) // 6)


def test_tiles_move_whole_and_come_back():
    tile = 4
    x = np.arange(2 * 3 * 12 * 8, dtype=np.float32).reshape(2, 3, 12, 8)  # 3 x 2 tiles
    perm = np.array([4, 1, 5, 0, 2, 3], np.int32)
    y = np.asarray(permute_tiles(x, perm, tile))
    for new, old in enumerate(perm):
        (i, j), (k, m) = divmod(new, 2), divmod(int(old), 2)
        np.testing.assert_array_equal(
            y[..., i * tile : (i + 1) * tile, j * tile : (j + 1) * tile],
            x[..., k * tile : (k + 1) * tile, m * tile : (m + 1) * tile],
        )
    np.testing.assert_array_equal(np.asarray(unpermute_tiles(y, perm, tile)), x)
