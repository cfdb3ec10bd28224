"""The scene layer's error type."""


class SceneError(ValueError):
    """A scene that cannot be used; the message names the file, the key and the problem."""
