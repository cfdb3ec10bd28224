"""The one output layer: output paths are resolved and checked before any work, and every
file is written atomically.

``output_file`` and ``output_folder`` check a path as soon as it is known (empty, a folder,
a trailing slash, a missing or read-only folder, an extension this output cannot write:
the extension decides the format). ``check_outputs`` then refuses an output that is the
same file as any input (by resolved path or by device and inode) or as another output.
``write_atomic`` writes a temporary file beside the target whose name ends in the final
suffix (``.fur.png.k3j9.tmp.png``), then renames it over the target; on any failure or
interrupt the temporary is removed, so nothing is half-written and nothing stray is left.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ._errors import OutputError
from ._input import InputLog, current_inputs

# extension -> the format written (PIL's name for images)
IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF"}
NPY_FORMATS = {".npy": "NPY"}
JSON_FORMATS = {".json": "JSON"}
GIF_FORMATS = {".gif": "GIF"}


_ON_CREATE: contextvars.ContextVar[Callable[[str], object] | None] = contextvars.ContextVar(
    "jaxfur_on_create", default=None
)


@contextlib.contextmanager
def on_create(register: Callable[[str], object]) -> Iterator[None]:
    """Inside the block, call ``register(path)`` for every temporary, new output file and new
    folder this layer creates, before it exists (the command line's ``remove_on_interrupt``:
    a forced stop removes them)."""
    token = _ON_CREATE.set(register)
    try:
        yield
    finally:
        _ON_CREATE.reset(token)


def _created(path: str) -> None:
    register = _ON_CREATE.get()
    if register is not None:
        register(path)


@dataclass(frozen=True)
class OutputFile:
    """A checked output file: the path as given, the option that named it, its format."""

    path: str
    flag: str
    format: str


@dataclass(frozen=True)
class OutputFolder:
    """A checked output folder (created only when the first file is written into it) and
    the files a command writes into it."""

    path: str
    flag: str
    files: tuple[str, ...] = ()

    def file(self, name: str) -> OutputFile:
        return OutputFile(os.path.join(self.path, name), self.flag, _format_of(name))

    def create(self) -> None:
        """Create the folder (and missing parents)."""
        top = os.path.abspath(self.path)
        while not os.path.lexists(os.path.dirname(top)):
            top = os.path.dirname(top)
        if not os.path.lexists(top):
            _created(top)  # the highest folder this creates
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as e:
            raise OutputError(
                f"{self.flag} {self.path}: cannot create the folder ({e.strerror})"
            ) from None


def _format_of(name: str) -> str:
    ext = os.path.splitext(name)[1].lower()
    for table in (IMAGE_FORMATS, NPY_FORMATS, JSON_FORMATS, GIF_FORMATS):
        if ext in table:
            return table[ext]
    return ""


def _name(path, flag):
    return f"{flag} {path}" if flag else str(path)


def _writable_folder(folder: str, name: str) -> None:
    if not os.path.exists(folder):
        raise OutputError(f"{name}: folder {folder} does not exist")
    if not os.path.isdir(folder):
        raise OutputError(f"{name}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{name}: folder {folder} is not writable")


def output_file(path, flag: str, formats: dict[str, str]) -> OutputFile:
    """Check an output file path before any work.

    Arguments
    ---------
    path: as the user gave it.
    flag: the option that named it (``--out``), for messages.
    formats: extension -> format this output can write (e.g. ``IMAGE_FORMATS``).

    Returns
    -------
    An ``OutputFile``. Raises ``OutputError`` for an empty name, a trailing slash, an existing
    folder, an existing file that is read-only or not a regular file, a missing or read-only
    folder, or an extension not in ``formats``.
    """
    if path is None or os.fspath(path) == "":
        raise OutputError(f"{flag}: empty file name")
    path = os.fspath(path)
    name = _name(path, flag)
    if path.endswith(("/", os.sep)):
        raise OutputError(f"{name}: ends in '/', which names a folder; give a file name")
    if os.path.isdir(path):
        raise OutputError(f"{name}: is an existing folder; give a file name")
    ext = os.path.splitext(path)[1].lower()
    if ext not in formats:
        raise OutputError(
            f"{name}: the extension decides the format; {ext or 'no extension'} is not one of "
            f"{', '.join(formats)}"
        )
    _writable_folder(os.path.dirname(os.path.abspath(path)), name)
    if os.path.lexists(path):
        st = os.lstat(path)
        if stat.S_ISLNK(st.st_mode):
            st = _stat_or_none(path) or st
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
            raise OutputError(f"{name}: exists and is not a regular file")
        if stat.S_ISREG(st.st_mode) and not os.access(path, os.W_OK):
            raise OutputError(f"{name}: exists and is read-only")
    return OutputFile(path, flag, formats[ext])


def _stat_or_none(path):
    try:
        return os.stat(path)
    except OSError:
        return None


def output_folder(path, flag: str, files: Iterable[str] = ()) -> OutputFolder:
    """Check an output folder path before any work (it is not created here).

    Arguments
    ---------
    path: the folder; missing parents are created with it.
    flag: the option that named it.
    files: the names the command writes into it (checked by ``check_outputs``).

    Returns
    -------
    An ``OutputFolder``. Raises ``OutputError`` for an empty name, an existing file, a
    read-only folder, or a place where the folder cannot be created.
    """
    if path is None or os.fspath(path) == "":
        raise OutputError(f"{flag}: empty folder name")
    path = os.fspath(path)
    name = _name(path, flag)
    if os.path.lexists(path) and not os.path.isdir(path):
        raise OutputError(f"{name}: exists and is not a folder")
    if os.path.isdir(path):
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"{name}: the folder is not writable")
    else:
        parent = os.path.dirname(os.path.abspath(path))
        while not os.path.lexists(parent):
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent):
            raise OutputError(f"{name}: cannot create the folder ({parent} is not a folder)")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(f"{name}: cannot create the folder ({parent} is not writable)")
    folder = OutputFolder(path, flag, tuple(files))
    for f in folder.files:
        p = os.path.join(path, f)
        if os.path.isdir(p):
            raise OutputError(f"{name}: {p} is a folder; this command writes a file there")
    return folder


def check_outputs(
    outputs: Iterable[OutputFile | OutputFolder | None], inputs: InputLog | None
) -> None:
    """Refuse an output that is the same file as an input or as another output.

    Arguments
    ---------
    outputs: the checked outputs (a folder stands for the files it will hold).
    inputs: the files read so far (``recording_inputs``), or ``None``.
    """
    files: list[OutputFile] = []
    for o in outputs:
        if isinstance(o, OutputFolder):
            files.extend(o.file(f) for f in o.files)
        elif o is not None:
            files.append(o)
    seen: dict[str, OutputFile] = {}
    for o in files:
        _not_an_input(o.path, o.flag, inputs)
        real = os.path.realpath(o.path)
        if real in seen:
            a = seen[real]
            raise OutputError(
                f"{_name(a.path, a.flag)} and {_name(o.path, o.flag)} are the same file"
            )
        seen[real] = o


def _not_an_input(path, flag, inputs: InputLog | None) -> None:
    if inputs is None:
        return
    hit = inputs.find(path)
    if hit is not None:
        by = f" ({hit.what})" if hit.what else ""
        raise OutputError(
            f"{_name(path, flag)}: is the input {hit.path}{by}; an input is never overwritten"
        )


def write_atomic(
    path, write: Callable[[str], None], flag: str = "", complete_stays: bool = False
) -> None:
    """Write ``path`` through ``write(tmp)``, then rename ``tmp`` over it.

    ``tmp`` lies beside ``path`` and ends in the same suffix (``np.save`` and PIL see the
    right extension). The rename happens only if ``write`` returned and left a non-empty
    file; on any error or interrupt ``tmp`` is removed. While inputs are being recorded
    (``recording_inputs``), a ``path`` that is one of them is refused. The new file's mode
    follows the umask. Both ``tmp`` and a new ``path`` are reported to ``on_create``
    (a forced stop removes them), or, ``complete_stays``, ``tmp`` only: a cache entry,
    complete once renamed, outlives an interrupted command (its compiled programs and
    baked textures serve the next one).
    """
    path = os.fspath(path)
    name = _name(path, flag)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise OutputError(f"{name}: folder {directory} does not exist")
    _not_an_input(path, flag, current_inputs())
    base = os.path.basename(path)
    try:
        fd, tmp = tempfile.mkstemp(
            dir=directory, prefix=f".{base}.", suffix=".tmp" + os.path.splitext(path)[1]
        )
    except OSError as e:
        raise OutputError(f"{name}: cannot write in {directory} ({e.strerror})") from None
    os.close(fd)
    _created(tmp)
    if not complete_stays and not os.path.lexists(path):
        _created(path)
    try:
        write(tmp)
        if os.path.getsize(tmp) == 0:
            raise OutputError(f"{name}: the writer produced an empty file; nothing was written")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"{name}: cannot write ({e.strerror or e})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def remove_stale(out: OutputFile | str | os.PathLike) -> None:
    """Remove an earlier run's file at ``out`` (e.g. the ``params.json`` a failed fit must
    not leave behind, where it would read as a success); nothing if there is none."""
    path, flag, _ = _target(out)
    _not_an_input(path, flag, current_inputs())
    try:
        if os.path.isfile(path):
            os.unlink(path)
    except OSError as e:
        raise OutputError(
            f"{_name(path, flag)}: cannot remove the stale file ({e.strerror})"
        ) from None


def _target(out) -> tuple[str, str, str]:
    if isinstance(out, OutputFile):
        return out.path, out.flag, out.format
    path = os.fspath(out)
    return path, "", _format_of(path)


def write_image(out: OutputFile | str | os.PathLike, rgb8) -> None:
    """An 8-bit RGB image (``(h, w, 3)`` uint8 array or PIL image) in the format of the
    extension (PNG, JPEG at quality 95, TIFF)."""
    write_encoded(out, encode_image(out, rgb8))


@dataclass(frozen=True)
class EncodedImage:
    """``encode_image``'s result: the bytes of the file ``path`` (``write_encoded``)."""

    path: str
    data: bytes


def encode_image(out: OutputFile | str | os.PathLike, rgb8, fast: bool = False) -> EncodedImage:
    """``write_image``'s file for ``out``, encoded in memory and not yet written: so that
    images can be encoded on worker threads (PIL's encoders release the GIL) and written
    in order (``write_encoded``). The extension's format is checked here. ``fast``: a PNG
    at zlib level 1 instead of PIL's 6 (faster, larger files: for diagnostic figures;
    other formats are unchanged)."""
    import io

    from PIL import Image

    path, flag, fmt = _target(out)
    if fmt not in IMAGE_FORMATS.values():
        raise OutputError(
            f"{_name(path, flag)}: not an image extension ({', '.join(IMAGE_FORMATS)})"
        )
    img = (
        rgb8
        if isinstance(rgb8, Image.Image)
        else Image.fromarray(np.asarray(rgb8, np.uint8), "RGB")
    )
    extra = (
        {"quality": 95} if fmt == "JPEG" else {"compress_level": 1} if fast and fmt == "PNG" else {}
    )
    buf = io.BytesIO()
    img.save(buf, format=fmt, **extra)
    return EncodedImage(path, buf.getvalue())


def write_encoded(out: OutputFile | str | os.PathLike, image: EncodedImage) -> None:
    """Write ``encode_image(out, ...)``'s bytes as ``out``, atomically."""
    path, flag, _ = _target(out)
    if os.path.abspath(image.path) != os.path.abspath(path):
        raise OutputError(f"{_name(path, flag)}: encoded for {image.path}, not this file")

    write_atomic(path, bytes_writer(image.data), flag)


def bytes_writer(data: bytes) -> Callable[[str], None]:
    """A ``write_atomic`` writer that puts ``data`` in the temporary file."""

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(data)

    return write


def write_npy(out: OutputFile | str | os.PathLike, array) -> None:
    """A NumPy array as ``.npy`` (the name must end in ``.npy``)."""
    path, flag, fmt = _target(out)
    if fmt != "NPY":
        raise OutputError(f"{_name(path, flag)}: a .npy array needs a name ending in .npy")
    a = np.asarray(array)
    write_atomic(path, lambda tmp: np.save(tmp, a, allow_pickle=False), flag)


def write_text(out: OutputFile | str | os.PathLike, text: str) -> None:
    """UTF-8 text."""
    path, flag, _ = _target(out)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    write_atomic(path, write, flag)


def write_json(out: OutputFile | str | os.PathLike, obj) -> None:
    """``obj`` as indented JSON (``Infinity`` allowed: ``ni = inf``)."""
    write_text(out, json.dumps(obj, indent=2, allow_nan=True) + "\n")


def write_gif(
    out: OutputFile | str | os.PathLike, frames: Iterable, duration_ms: int = 150
) -> None:
    """An animated GIF from PIL images; ``frames`` may be a generator (rendered as the file
    is written: only the palette images are held)."""
    path, flag, fmt = _target(out)
    if fmt != "GIF":
        raise OutputError(f"{_name(path, flag)}: an animation needs a name ending in .gif")
    it = iter(frames)

    def write(tmp):
        first = next(it)
        first.save(tmp, format="GIF", save_all=True, append_images=it, duration=duration_ms, loop=0)

    write_atomic(path, write, flag)
