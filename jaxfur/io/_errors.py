"""The error types of bad input: what the command line reports as one line and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """A file, key or value the tool cannot use.

    The message is one line that names the file (or option), the key and the value, and
    says what is allowed. ``SceneError`` and ``MeshError`` are subclasses; the command line
    catches this type (not every ``ValueError``) and exits with code 2.
    """


class OutputError(InputError):
    """An output path that cannot be written as asked (a folder, a read-only place, an
    unknown extension, the same file as an input or as another output)."""


class BudgetError(InputError):
    """Work that would not fit: too many pixels for an image limit, samples beyond the GL
    maximum texture size, or more memory than is available. The message says what to lower."""


def one_line(message: str) -> str:
    """``message`` with its line breaks folded, so that it prints as one line."""
    return " ".join(str(message).split("\n")).strip()
