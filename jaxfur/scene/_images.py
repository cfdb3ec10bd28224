"""Image files in and out: textures, maps and targets are read here; renders are written
here (linear float images; sRGB only in 8-bit files, SPEC 6). Both through ``jaxfur.io``:
the declared size is checked before decoding, and writes are atomic."""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, Float

from ..io._budget import photo_limit
from ..io._input import PixelLimit, read_image
from ..io._output import OutputFile, write_image, write_npy
from ..model._colour import srgb_decode, to_uint8


def _srgb_decode(codes: np.ndarray) -> np.ndarray:
    return np.asarray(srgb_decode(codes))


def load_image(
    path,
    *,
    colour: bool,
    where: str,
    limit: PixelLimit | None = None,
    size: tuple[int, int] | None = None,
) -> np.ndarray:
    """An image as float32 in [0, 1], ``(h, w, 3)``: sRGB-decoded (``colour``) or data.

    Arguments
    ---------
    path: the image file (8- and 16-bit, grey, RGB(A) and palette images).
    colour: decode from sRGB (textures); maps (tangent, wetness, drying) and targets are data.
    where: how messages name the image (``scene.toml: [mesh] albedo``, ``--dry``).
    limit: the largest image accepted, checked before decoding (default: ``io.photo_limit``).
    size: ``(width, height)`` the image must have, checked before decoding.

    Returns
    -------
    The float32 array. Raises ``jaxfur.io.InputError`` naming the file.
    """
    return read_image(
        path,
        where,
        limit=photo_limit() if limit is None else limit,
        size=size,
        transfer=_srgb_decode if colour else None,
    )


def save_png(path, linear: Float[Array | np.ndarray, "3 h w"]) -> None:
    """Write linear planar RGB as an 8-bit sRGB image, atomically (never half-written).

    The extension decides the format: ``.png`` (also ``.jpg``/``.jpeg``, ``.tif``/``.tiff``);
    any other is an ``OutputError``.

    Arguments
    ---------
    path
        The file to write (a path, or an ``OutputFile`` checked earlier); never an input.
    linear
        ``(3, h, w)`` linear RGB; encoded to sRGB, clipped to [0, 1] and rounded to 8 bits.

    Returns
    -------
    None
    """
    write_image(path if isinstance(path, OutputFile) else str(path), to_uint8(linear))


def save_npy(path, linear: Float[Array | np.ndarray, "3 h w"]) -> None:
    """Write the linear float32 image as ``.npy`` (the name must end in ``.npy``), atomically.

    Arguments
    ---------
    path
        The ``.npy`` file to write (a path, or an ``OutputFile`` checked earlier).
    linear
        ``(3, h, w)`` linear RGB, stored as float32 without clipping.

    Returns
    -------
    None
    """
    write_npy(path if isinstance(path, OutputFile) else str(path), np.asarray(linear, np.float32))
