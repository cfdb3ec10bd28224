"""sRGB (IEC 61966-2-1) at 8 bits, against values worked by hand."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxfur.model import srgb_encode, to_uint8

# linear value -> 8-bit code: 12.92 x below the knee 0.0031308, else 1.055 x^(1/2.4) - 0.055
HAND = [
    (0.0, 0),
    (0.001, 3),  # 12.92e-3 * 255 = 3.29
    (0.0031308, 10),  # the knee: 0.04045 * 255 = 10.31
    (0.2, 124),  # 1.055 * 0.511402 - 0.055 = 0.484529 -> 123.55
    (0.5, 188),  # 1.055 * 0.749154 - 0.055 = 0.735357 -> 187.52
    (0.9, 243),  # 1.055 * 0.957049 - 0.055 = 0.954687 -> 243.45
    (1.0, 255),
    (7.0, 255),  # above 1 clips to white
    (-0.5, 0),
]


@pytest.mark.parametrize("linear, code", HAND)
def test_to_uint8_by_hand(linear, code):
    img = np.full((3, 2, 2), linear, np.float32)
    out = to_uint8(img)
    assert out.shape == (2, 2, 3) and out.dtype == np.uint8
    assert (out == code).all()


def test_to_uint8_is_srgb_encode_rounded():
    """The 8-bit path (NumPy, float64) and the JAX ``srgb_encode`` agree to one code, and
    to the code wherever the JAX value is not within 1e-4 of a rounding boundary."""
    x = np.random.default_rng(1).random((3, 64, 64)).astype(np.float32)
    enc = np.asarray(srgb_encode(jnp.asarray(x)), np.float64).transpose(1, 2, 0) * 255
    out = to_uint8(x).astype(np.int64)
    assert np.abs(out - np.round(enc)).max() <= 1
    clear = np.abs(enc - np.floor(enc) - 0.5) > 1e-4
    assert (out[clear] == np.round(enc[clear])).all()


def test_to_uint8_refuses_non_finite():
    with pytest.raises(ValueError, match="non-finite"):
        to_uint8(np.full((3, 1, 1), np.nan, np.float32))


def _code_f64(x32):
    """The 8-bit code written out here (IEC 61966-2-1 in float64, clipped, rounded)."""
    x = np.clip(np.asarray(x32, np.float32).astype(np.float64), 0, 1)
    enc = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.maximum(x, 0.0031308) ** (1 / 2.4) - 0.055)
    return np.round(enc * 255).astype(np.uint8)


def _as_image(x):
    return x.reshape(3, 1, -1)


def test_to_uint8_is_exact_near_every_rounding_boundary():
    """``to_uint8`` looks codes up in thresholds: the same code as the float64 formula on
    every float32 within 4096 ulps of each of the 255 boundaries, and on random values
    (negative and above 1 among them)."""
    from jaxfur.model._colour import _uint8_thresholds

    bits = _uint8_thresholds().view(np.int32)[:, None] + np.arange(-4096, 4097)[None, :]
    near = np.unique(bits.ravel()).astype(np.int32).view(np.float32)
    rng = np.random.default_rng(2)
    x = np.concatenate([near, rng.uniform(-0.5, 1.5, 300_000).astype(np.float32)])
    x = x[: x.size // 3 * 3]
    got = to_uint8(_as_image(x)).transpose(2, 0, 1).ravel()
    assert np.array_equal(got, _code_f64(x))


@pytest.mark.extensive  # ~1e9 values, about a minute
def test_to_uint8_is_exact_on_every_float32_of_the_unit_interval():
    step = 3 << 22
    for start in range(0, int(np.float32(1).view(np.int32)) + 1, step):
        x = np.arange(start, start + step, dtype=np.int64)
        x = x[x <= np.float32(1).view(np.int32)].astype(np.int32).view(np.float32)
        x = np.concatenate([x, np.zeros((-x.size) % 3, np.float32)])
        got = to_uint8(_as_image(x)).transpose(2, 0, 1).ravel()
        assert np.array_equal(got, _code_f64(x)), start


# linear sRGB -> CIE L*a*b* (D65) of the primaries, as published (e.g. B. Lindbloom's
# calculator, to the 4 digits given)
PRIMARIES = [
    ((1.0, 0.0, 0.0), (53.2408, 80.0925, 67.2032)),
    ((0.0, 1.0, 0.0), (87.7347, -86.1827, 83.1793)),
    ((0.0, 0.0, 1.0), (32.2970, 79.1875, -107.8602)),
]


@pytest.mark.parametrize("rgb, lab", PRIMARIES)
def test_lab_to_linear_of_the_primaries(rgb, lab):
    from jaxfur.model import lab_to_linear

    got = np.asarray(lab_to_linear(jnp.asarray(lab, jnp.float64)))
    assert np.allclose(got, rgb, atol=2e-4), got  # the published values' 4 digits


def test_lab_to_linear_inverts_linear_to_lab():
    """Both ways round, in and out of the gamut and through the toe (L* < 8: the linear
    part of f), to float64 rounding; out-of-gamut colours are not clipped."""
    from jaxfur.model import lab_to_linear, linear_to_lab

    rng = np.random.default_rng(3)
    rgb = np.concatenate([rng.uniform(-0.2, 1.5, (3, 500)), rng.uniform(0, 2e-3, (3, 100))], axis=1)
    back = np.asarray(lab_to_linear(linear_to_lab(jnp.asarray(rgb))))
    assert np.abs(back - rgb).max() < 1e-12
    assert (back < 0).any()  # kept
