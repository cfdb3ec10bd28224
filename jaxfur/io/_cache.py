"""The user's cache folder: arrays the tool may keep between runs to save work.

A cache is never an input a result depends on: a cache file that is missing, unreadable,
corrupt or of another shape reads as a miss, and a cache that cannot be written is skipped.
Entries are written atomically through the output layer (``write_atomic``), so a reader
never sees half a file. Which folder is used is the caller's choice (``cache_folder``);
the library itself caches nothing unless asked (``caching``).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import stat
import zipfile
from collections.abc import Iterator

import numpy as np

from ._errors import InputError
from ._output import bytes_writer, write_atomic

MAX_CACHE_BYTES = 2**30  # one entry; a larger one is not read


def user_cache() -> str:
    """``$XDG_CACHE_HOME/jaxfur`` (default ``~/.cache/jaxfur``); not created."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxfur")


_FOLDER: contextvars.ContextVar[str | None] = contextvars.ContextVar("jaxfur_cache", default=None)


@contextlib.contextmanager
def caching(folder) -> Iterator[None]:
    """Inside the ``with`` block, cache entries live under ``folder`` (``None``: no cache)."""
    token = _FOLDER.set(None if folder is None else os.fspath(folder))
    try:
        yield
    finally:
        _FOLDER.reset(token)


def cache_folder() -> str | None:
    """The folder ``caching`` chose, or ``None`` (the default: nothing is cached)."""
    return _FOLDER.get()


def _chosen(folder) -> str | None:
    """``folder`` as a string, or ``cache_folder()``'s when ``None``."""
    return cache_folder() if folder is None else os.fspath(folder)


def _entry(folder: str | None, kind: str, name: str) -> str | None:
    """The path of entry ``name`` of ``kind`` if it is a regular file no larger than
    ``MAX_CACHE_BYTES`` (a larger one is not read), else ``None``."""
    if folder is None:
        return None
    path = os.path.join(folder, kind, name)
    try:
        st = os.stat(path)
    except OSError:
        return None
    return path if stat.S_ISREG(st.st_mode) and st.st_size <= MAX_CACHE_BYTES else None


def has_cached(kind: str, key: str) -> bool:
    """Whether entry ``key`` of ``kind`` is there to read (``read_cached`` may still find it
    unreadable), without reading it."""
    return _entry(cache_folder(), kind, key + ".npz") is not None


def read_cached(kind: str, key: str, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` of entry ``key`` of ``kind`` (``<folder>/<kind>/<key>.npz``), or
    ``None`` when there is no cache, no such entry, or the entry cannot be read whole."""
    path = _entry(cache_folder(), kind, key + ".npz")
    if path is None:
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if set(z.files) != set(names):
                return None
            return {n: z[n] for n in names}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def read_cached_bytes(kind: str, key: str, folder: str | os.PathLike | None = None) -> bytes | None:
    """The bytes of entry ``key`` of ``kind`` (``<folder>/<kind>/<key>.bin``; ``folder``
    defaults to ``cache_folder()``), or ``None`` when there is no such entry or it cannot be
    read whole."""
    path = _entry(_chosen(folder), kind, key + ".bin")
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            data = f.read()
            if len(data) != os.fstat(f.fileno()).st_size:  # changed while read
                return None
    except OSError:
        return None
    with contextlib.suppress(OSError):  # its last use, for trim_cache
        os.utime(path)
    return data


def write_cached_bytes(
    kind: str, key: str, data: bytes, folder: str | os.PathLike | None = None
) -> bool:
    """Keep ``data`` as entry ``key`` of ``kind`` (see ``read_cached_bytes``); ``False``
    (and nothing written) when there is no cache or its folder cannot be written."""
    folder = _chosen(folder)
    if folder is None:
        return False
    return _write_entry(folder, kind, key + ".bin", bytes_writer(data))


def trim_cache(kind: str, max_bytes: int, folder: str | os.PathLike | None = None) -> int:
    """Remove the least recently used ``.bin`` entries of ``kind`` (by modification time:
    ``read_cached_bytes`` renews it) until the rest hold at most ``max_bytes``; the number
    removed. Entries another process removes meanwhile are skipped."""
    folder = _chosen(folder)
    if folder is None:
        return 0
    directory = os.path.join(folder, kind)
    entries = []
    try:
        with os.scandir(directory) as it:
            for e in it:
                if e.name.endswith(".bin") and e.is_file(follow_symlinks=False):
                    st = e.stat(follow_symlinks=False)
                    entries.append((st.st_mtime, st.st_size, e.path))
    except OSError:
        return 0
    total = sum(size for _, size, _ in entries)
    removed = 0
    for _, size, path in sorted(entries):
        if total <= max_bytes:
            break
        with contextlib.suppress(OSError):
            os.remove(path)
            removed += 1
        total -= size
    return removed


def write_cached(kind: str, key: str, arrays: dict[str, np.ndarray]) -> bool:
    """Keep ``arrays`` as entry ``key`` of ``kind``; ``False`` (and nothing written) when
    there is no cache or its folder cannot be written."""
    folder = cache_folder()
    if folder is None:
        return False
    return _write_entry(folder, kind, key + ".npz", lambda tmp: np.savez(tmp, **arrays))


def kind_folder(kind: str, folder: str | os.PathLike) -> str | None:
    """The cache folder ``folder/kind``, made if need be; ``None`` where it cannot be made
    or written (a cache that cannot be written is skipped)."""
    directory = os.path.join(os.fspath(folder), kind)
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError:
        return None
    return directory if os.access(directory, os.W_OK | os.X_OK) else None


def _write_entry(folder: str, kind: str, name: str, write) -> bool:
    directory = kind_folder(kind, folder)
    if directory is None:
        return False
    try:
        write_atomic(os.path.join(directory, name), write, "cache", complete_stays=True)
    except (OSError, InputError):  # OutputError is an InputError: read-only, full, ...
        return False
    return True
