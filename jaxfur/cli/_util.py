"""What the command-line modules share: the usage error, the progress bar, path checks."""

from __future__ import annotations

import os
import sys
import time


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def progress_bar(i: int, n: int, what: str, t0: float, extra: str = "") -> None:
    """``what [#####.....] i/n  extra  1.2s`` on stderr, redrawn in place; a newline at the end."""
    if n > 1:
        done = int(30 * i / n)
        print(
            f"\r{what} [{'#' * done}{'.' * (30 - done)}] {i}/{n} {extra} {time.perf_counter() - t0:.1f}s",
            end="\n" if i == n else "",
            file=sys.stderr,
            flush=True,
        )


def check_out(path, flag) -> None:
    if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise UsageError(f"{flag} {path}: directory does not exist")
