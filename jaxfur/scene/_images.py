"""Image files in and out: textures, maps and targets are read here; renders are written
here (linear float images; sRGB only in 8-bit files, SPEC 6)."""

from __future__ import annotations

import os

import numpy as np
from jaxtyping import Array, Float
from PIL import Image, UnidentifiedImageError

from ..io._atomic import write_atomic
from ..model._colour import to_uint8
from ._errors import SceneError


def load_image(path, *, colour: bool, where: str) -> np.ndarray:
    """An image as float32 in [0, 1]: ``(h, w, 3)`` (colour, sRGB-decoded) or ``(h, w)`` data.

    8- and 16-bit, grey, RGB(A) and palette images are accepted; maps (tangent, wetness,
    drying) are data and are not sRGB-decoded.
    """
    if not os.path.isfile(path):
        raise SceneError(f"{where}: image file {path} not found")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, np.float64) / 65535.0
                a = np.repeat(a[..., None], 3, -1)
            else:
                a = np.asarray(im.convert("RGB"), np.float64) / 255.0
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise SceneError(f"{where}: cannot read image {path} ({e})") from None
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise SceneError(f"{where}: image {path} is empty")
    if colour:
        a = np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)
    return a.astype(np.float32)


def save_png(path, linear: Float[Array | np.ndarray, "3 h w"]) -> None:
    """Write linear planar RGB as an 8-bit sRGB PNG, atomically (never half-written)."""
    img = Image.fromarray(to_uint8(linear), "RGB")
    write_atomic(path, lambda tmp: img.save(tmp, format="PNG"))


def save_npy(path, linear: Float[Array | np.ndarray, "3 h w"]) -> None:
    """Write the linear float32 image as ``.npy``, atomically."""
    arr = np.asarray(linear, dtype=np.float32)
    write_atomic(path, lambda tmp: np.save(tmp, arr))
