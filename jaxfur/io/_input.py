"""The one input layer: every file the tool reads (scenes, manifests, parameter files,
meshes, images, masks, photographs, ``.npy`` targets) is opened here.

Each reader checks the path first (missing, a folder, a symbolic-link loop, unreadable, not
a regular file, too large for its kind) and turns every failure into an ``InputError``
whose one-line message names the file. Images are opened lazily: their declared size is
checked against the caller's ``PixelLimit`` before a pixel is decoded. While an
``InputLog`` is recording (``recording_inputs``), every file read is logged by resolved
path and inode, so that the output layer can refuse to overwrite any of them.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import json
import os
import stat
import tomllib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ._errors import BudgetError, InputError

MAX_TEXT_BYTES = 16 * 2**20  # scene files, manifests, parameter files
MAX_MESH_BYTES = 2**30  # OBJ/PLY/STL/OFF mesh files
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")
_TEXT_MESHES = (".obj", ".off")


@dataclass(frozen=True)
class InputFile:
    """A file that was read: as given, what named it, resolved path, device and inode."""

    path: str
    what: str
    real: str
    dev: int
    ino: int


@dataclass
class InputLog:
    """The files read while it records; ``find`` says whether a path is one of them."""

    files: list[InputFile] = field(default_factory=list)

    def add(self, path: str, what: str, st: os.stat_result) -> None:
        self.files.append(InputFile(path, what, os.path.realpath(path), st.st_dev, st.st_ino))

    def find(self, path) -> InputFile | None:
        """The input that ``path`` names (same resolved path, or same device and inode)."""
        real = os.path.realpath(path)
        try:
            st = os.stat(path)
            key = (st.st_dev, st.st_ino)
        except OSError:
            key = None
        for f in self.files:
            if f.real == real or (key is not None and (f.dev, f.ino) == key):
                return f
        return None


_LOG: contextvars.ContextVar[InputLog | None] = contextvars.ContextVar(
    "jaxfur_inputs", default=None
)


@contextlib.contextmanager
def recording_inputs() -> Iterator[InputLog]:
    """Log every file the input layer reads inside the ``with`` block (nested: one log)."""
    log = _LOG.get()
    if log is not None:
        yield log
        return
    log = InputLog()
    token = _LOG.set(log)
    try:
        yield log
    finally:
        _LOG.reset(token)


def current_inputs() -> InputLog | None:
    """The log that is recording now, or ``None``."""
    return _LOG.get()


def _name(path, what: str) -> str:
    return f"{what} {path}" if what else str(path)


def check_input(path, what: str = "", max_bytes: int | None = None) -> os.stat_result:
    """Check that ``path`` is a readable regular file (at most ``max_bytes``); log it.

    Arguments
    ---------
    path: the file, as the user gave it.
    what: how messages name it (an option such as ``--scene``, or ``scene.toml: [mesh] albedo``).
    max_bytes: the largest file of this kind, or ``None``.

    Returns
    -------
    The file's ``os.stat`` result. Raises ``InputError`` naming the file and the problem.
    """
    if path is None or os.fspath(path) == "":
        raise InputError(f"{what or 'input'}: empty file name")
    path = os.fspath(path)
    name = _name(path, what)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{name}: file not found") from None
    except NotADirectoryError:
        raise InputError(f"{name}: file not found (a part of the path is not a folder)") from None
    except PermissionError:
        raise InputError(f"{name}: permission denied") from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise InputError(f"{name}: symbolic link loop") from None
        raise InputError(f"{name}: cannot be read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{name}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{name}: is not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise BudgetError(
            f"{name}: is {st.st_size / 2**20:.1f} MiB; files of this kind are read up to "
            f"{max_bytes / 2**20:.0f} MiB"
        )
    if not os.access(path, os.R_OK):
        raise InputError(f"{name}: permission denied")
    log = _LOG.get()
    if log is not None:
        log.add(path, what, st)
    return st


def _open(path: str, what: str):
    try:
        return open(path, "rb")
    except OSError as e:
        raise InputError(f"{_name(path, what)}: cannot be read ({e.strerror})") from None


def read_bytes(path, what: str = "", max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The contents of a file of at most ``max_bytes``, checked and logged."""
    check_input(path, what, max_bytes)
    with _open(os.fspath(path), what) as f:
        try:
            return f.read(max_bytes + 1)
        except OSError as e:
            raise InputError(f"{_name(path, what)}: cannot be read ({e.strerror})") from None


def decode_utf8(data: bytes, name: str) -> str:
    """``data`` as UTF-8 text (a leading byte-order mark dropped); ``InputError`` otherwise."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(
            f"{name}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})"
        ) from None
    return text.removeprefix("\ufeff")


def read_text(path, what: str = "", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A UTF-8 text file, checked and logged."""
    return decode_utf8(read_bytes(path, what, max_bytes), _name(path, what))


def read_toml(path, what: str = "") -> dict:
    """A TOML file as a dict; syntax errors name the file, line and column."""
    text = read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{_name(path, what)}: not valid TOML ({e})") from None
    except RecursionError:
        raise InputError(f"{_name(path, what)}: not valid TOML (nested too deeply)") from None


def read_json(path, what: str = ""):
    """A JSON file (``NaN``/``Infinity`` allowed: validation decides); errors name the file."""
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(
            f"{_name(path, what)}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})"
        ) from None
    except RecursionError:
        raise InputError(f"{_name(path, what)}: not valid JSON (nested too deeply)") from None


def read_mesh_bytes(path, what: str = "") -> tuple[bytes, str]:
    """A mesh file's bytes and its type (``obj``, ``ply``, ``stl``, ``off``, from the
    extension); text formats must be UTF-8."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in MESH_SUFFIXES:
        raise InputError(
            f"{_name(path, what)}: mesh files end in {', '.join(MESH_SUFFIXES)}, got "
            f"{ext or 'no extension'}"
        )
    data = read_bytes(path, what, MAX_MESH_BYTES)
    if ext in _TEXT_MESHES:
        decode_utf8(data, _name(path, what))
    return data, ext[1:]


# -- images ------------------------------------------------------------------------------


@dataclass(frozen=True)
class PixelLimit:
    """The largest image a reader accepts: ``pixels`` in all, ``side`` per axis (or None),
    and ``why`` (the limit's origin, for the message: how to raise it)."""

    pixels: int
    side: int | None = None
    why: str = ""


def _pixels(n: int) -> str:
    return f"{n / 1e6:.1f} M" if n >= 1e6 else f"{n:,}"


def _check_declared(name: str, w: int, h: int, limit: PixelLimit | None, size) -> None:
    if w < 1 or h < 1:
        raise InputError(f"{name}: the image is empty ({w}x{h})")
    if size is not None and (w, h) != tuple(size):
        raise InputError(f"{name}: the image is {w}x{h}, expected {size[0]}x{size[1]}")
    if limit is None:
        return
    if w * h > limit.pixels:
        raise BudgetError(
            f"{name}: declares {w}x{h} = {_pixels(w * h)} pixels, over the limit of "
            f"{_pixels(limit.pixels)} pixels{limit.why}"
        )
    if limit.side is not None and max(w, h) > limit.side:
        raise BudgetError(
            f"{name}: is {w}x{h}; the OpenGL maximum texture size here is {limit.side} a side"
        )


@contextlib.contextmanager
def _pil_open(path: str, what: str):
    from PIL import Image, UnidentifiedImageError

    name = _name(path, what)
    check_input(path, what)
    f = _open(path, what)
    old = Image.MAX_IMAGE_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            Image.MAX_IMAGE_PIXELS = None  # our limit replaces PIL's guard: nothing is
            # decoded here, and read_image checks the declared size before it decodes
            try:
                im = Image.open(f)
            except Image.DecompressionBombError as e:
                raise BudgetError(f"{name}: too large to decode ({e})") from None
            except UnidentifiedImageError:
                raise InputError(f"{name}: cannot read image (not a format PIL reads)") from None
            except Exception as e:  # PIL raises many types for corrupt headers
                raise InputError(f"{name}: cannot read image ({type(e).__name__}: {e})") from None
            finally:
                Image.MAX_IMAGE_PIXELS = old
        with im:
            yield im
    finally:
        f.close()


def image_size(path, what: str = "") -> tuple[int, int]:
    """``(width, height)`` as the file declares them; nothing is decoded."""
    with _pil_open(os.fspath(path), what) as im:
        return im.size


_SIXTEEN = ("I;16", "I;16B", "I;16L", "I;16N")


def read_image(
    path,
    what: str = "",
    *,
    limit: PixelLimit | None,
    size: tuple[int, int] | None = None,
    transfer: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """An image file as float32 ``(h, w, 3)`` in [0, 1].

    Arguments
    ---------
    path, what: the file and how messages name it.
    limit: checked against the declared size before decoding (``BudgetError``); ``None``
        for no limit.
    size: ``(width, height)`` the image must have, checked before decoding, or ``None``.
    transfer: applied to the code values in [0, 1] (e.g. an sRGB decode), through a lookup
        table of the 256 or 65536 levels.

    Returns
    -------
    8- and 16-bit grey, grey + alpha, RGB(A), palette and CMYK images, as RGB (alpha
    ignored); 16-bit grey keeps 16 bits. Floating-point images (PIL mode ``F``) are refused.
    """
    path = os.fspath(path)
    name = _name(path, what)
    with _pil_open(path, what) as im:
        _check_declared(name, *im.size, limit, size)
        try:
            im.load()
            if im.mode in _SIXTEEN or im.mode == "I":
                a = np.asarray(im)
                if a.size and (a.min() < 0 or a.max() > 65535):
                    raise InputError(f"{name}: 32-bit integer image with values outside 0..65535")
                a, levels = a.astype(np.uint16), 65536
            elif im.mode == "F":
                raise InputError(f"{name}: floating-point images are not read; save 8 or 16 bits")
            else:
                a, levels = np.asarray(im.convert("RGB")), 256
        except InputError:
            raise
        except MemoryError:
            raise BudgetError(f"{name}: not enough memory to decode the image") from None
        except Exception as e:  # truncated or corrupt data: PIL raises many types
            raise InputError(f"{name}: cannot read image ({type(e).__name__}: {e})") from None
    codes = np.arange(levels, dtype=np.float64) / (levels - 1)
    lut = np.asarray(transfer(codes) if transfer is not None else codes, np.float32)
    out = lut[a]
    return out if out.ndim == 3 else np.repeat(out[..., None], 3, axis=-1)


def read_npy(path, what: str = "", *, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A ``.npy`` array of floats as float32 (no pickles); ``shape`` checked from the header
    before the data is read; NaN/Inf values are an error."""
    path = os.fspath(path)
    name = _name(path, what)
    check_input(path, what)
    try:
        m = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as e:  # NumPy raises ValueError/OSError/EOFError for bad headers
        raise InputError(f"{name}: not a readable .npy array ({type(e).__name__}: {e})") from None
    if not isinstance(m, np.ndarray) or not np.issubdtype(m.dtype, np.floating):
        raise InputError(f"{name}: expected an array of floats, got {getattr(m, 'dtype', m)}")
    if shape is not None and tuple(m.shape) != tuple(shape):
        raise InputError(f"{name}: array of shape {tuple(m.shape)}, expected {tuple(shape)}")
    try:
        a = np.array(m, dtype=np.float32)
    except (OSError, ValueError) as e:
        raise InputError(f"{name}: cannot read the array ({e})") from None
    bad = ~np.isfinite(a)
    if bad.any():
        raise InputError(f"{name}: {int(bad.sum())} NaN/Inf values")
    return a
