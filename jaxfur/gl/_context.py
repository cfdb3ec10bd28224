"""The one OpenGL context factory of the package: headless EGL (Mesa llvmpipe on CPUs)."""

from __future__ import annotations

import functools
import os

import moderngl


class GLUnavailableError(RuntimeError):
    """No OpenGL 3.3+ context could be created."""


@functools.cache
def gl_context():
    """A standalone moderngl context (EGL, OpenGL >= 3.3 core), created once per process."""
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:  # moderngl raises plain Exceptions for driver/loader failures
        raise GLUnavailableError(
            f"no OpenGL context could be created through EGL ({e}); on Debian/Ubuntu install "
            "Mesa's EGL and drivers: apt-get install libegl1 libgl1-mesa-dri"
        ) from None
    return ctx


def window_context(width: int, height: int, title: str, *, visible: bool = True):
    """A GLFW window with an OpenGL 3.3 core context: ``(glfw, window, moderngl context)``.

    The preview's on-screen context (the offscreen one is ``gl_context``). Open it before
    ``gl_context`` is first called in the process: with the EGL context current on the
    thread, Mesa's GLX refuses to make the window's context current (X error BadAccess on
    X_GLXMakeCurrent, which ends the process). ``visible=False`` opens it hidden (show it
    with ``glfw.show_window``). Raises ``GLUnavailableError`` without a display or without
    the ``glfw`` package.
    """
    try:
        import glfw  # optional (jaxfur[preview]): only the preview window needs it
    except ImportError:
        raise GLUnavailableError(
            "the preview window needs the glfw package: pip install 'jaxfur[preview]'"
        ) from None
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise GLUnavailableError(
            "no display (DISPLAY is not set); use `jaxfur render`, or `preview --offscreen`"
        )
    if not glfw.init():
        raise GLUnavailableError("GLFW could not initialise the display; use `jaxfur render`")
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.VISIBLE, visible)
    window = glfw.create_window(width, height, title, None, None)
    if not window:
        glfw.terminate()
        raise GLUnavailableError(
            "GLFW could not open an OpenGL 3.3 window on this display; use `jaxfur render`"
        )
    glfw.make_context_current(window)
    glfw.swap_interval(0)
    return glfw, window, moderngl.create_context()


def close_window(window) -> None:
    """Release a ``window_context`` result: its moderngl context, the window, GLFW."""
    glfw, win, ctx = window
    ctx.release()
    glfw.destroy_window(win)
    glfw.terminate()
