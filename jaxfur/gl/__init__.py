"""The GLSL twin of the model (moderngl on a headless EGL context)."""

from .context import gl_context
from .renderer import GLShader, shade_gl

__all__ = ["GLShader", "gl_context", "shade_gl"]
