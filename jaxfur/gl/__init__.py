"""The GLSL twin of the model (moderngl on one headless EGL context): the G-buffer pass,
the shading pass of ``shaders/*.glsl`` and the realtime renderers (G-buffer + shading;
forward: one shading pass over the mesh).
"""

from ._context import GLUnavailableError as GLUnavailableError
from ._context import gl_context as gl_context
from ._forward import ForwardRenderer as ForwardRenderer
from ._raster import GBufferPass as GBufferPass
from ._raster import rasterize as rasterize
from ._realtime import RealtimeRenderer as RealtimeRenderer
from ._shade import GLShader as GLShader
from ._shade import shade_gl as shade_gl
