"""The scene layer's error types: both are ``jaxfur.io.InputError`` (bad input, exit 2)."""

from ..io._errors import InputError


class SceneError(InputError):
    """A scene that cannot be used; the message names the file, the key and the problem."""


class MeshError(InputError):
    """A mesh file that cannot be used; the message names the file and the problem."""
