"""The one OpenGL context factory of the package: headless EGL (Mesa llvmpipe on CPUs)."""

from __future__ import annotations

import functools


class GLUnavailableError(RuntimeError):
    """No OpenGL 3.3+ context could be created."""


@functools.cache
def gl_context():
    """A standalone moderngl context (EGL, OpenGL >= 3.3 core), created once per process."""
    import moderngl

    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:  # moderngl raises plain Exceptions for driver/loader failures
        raise GLUnavailableError(
            f"no OpenGL context could be created through EGL ({e}); on Debian/Ubuntu install "
            "Mesa's EGL and drivers: apt-get install libegl1 libgl1-mesa-dri"
        ) from None
    return ctx
