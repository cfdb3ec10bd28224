"""Atomic file output: write to a temporary file beside the target, then rename over it,
so no reader ever sees a half-written file."""

from __future__ import annotations

import os
import tempfile


def write_atomic(path, write) -> None:
    """Call ``write(tmp_path)``, then move the result to ``path`` (mode per the umask)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ValueError(f"{path}: directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp" + os.path.splitext(path)[1])
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
