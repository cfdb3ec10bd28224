"""The shadow maps of cast shadows: the mesh's depth from each light, in one atlas.

``ShadowAtlas`` renders, for each directional light, the mesh seen along the light
(``model._cast_shadow.light_view_proj``: an orthographic view of its bounding sphere) into
a ``SHADOW_MAP_SIZE``-square slot of one R32F texture, the window depth of the nearest
surface (1 where nothing is). ``shaders/shadow.glsl`` looks surface points up in it (the
G-buffer pass and the forward pass); ``model._cast_shadow`` is the same lookup in JAX.
Every triangle is drawn (no culling): what faces away from the light casts too.
"""

from __future__ import annotations

import numpy as np

from ..model._cast_shadow import MAX_SHADOW_LIGHTS, SHADOW_MAP_SIZE, shadow_frames
from ..scene._mesh import Mesh
from ._program import shadow_sources


def check_shadow_lights(n: int) -> None:
    """A ValueError for more lights than a pass can shadow."""
    if n > MAX_SHADOW_LIGHTS:
        raise ValueError(
            f"cast shadows: {n} lights; the GL passes shadow at most {MAX_SHADOW_LIGHTS} "
            "(turn cast_shadows off, or use fewer lights)"
        )


def unit_directions(lights) -> np.ndarray:
    """``(n, 3)`` float64 unit directions toward the lights."""
    d = np.array([np.asarray(li.direction, np.float64) for li in lights]).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


class ShadowAtlas:
    """The depth atlas of ``lights`` over ``mesh``, drawn at construction.

    Arguments
    ---------
    ctx
        The moderngl context.
    mesh
        The mesh that casts (and receives) the shadows.
    vbo, ibo
        Its vertex and index buffers (``_raster.upload_surface``'s), shared with the pass
        that reads the atlas.
    lights
        The ``Light`` sequence (at most ``MAX_SHADOW_LIGHTS``).

    Owns its GL objects: ``release()`` frees them.
    """

    def __init__(self, ctx, mesh: Mesh, vbo, ibo, lights):
        check_shadow_lights(len(lights))
        self.ctx, self.n = ctx, len(lights)
        self.directions = unit_directions(lights)
        self.view_proj, self.offset = shadow_frames(mesh.positions, self.directions)
        self._owned = []
        try:
            self._build(vbo, ibo)
            self.draw()
        except BaseException:
            self.release()
            raise

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def _build(self, vbo, ibo) -> None:
        from ._raster import mesh_vertex_array

        ctx, S = self.ctx, SHADOW_MAP_SIZE
        vert, frag = shadow_sources()
        self.prog = self._own(ctx.program(vertex_shader=vert, fragment_shader=frag))
        self.vao = self._own(mesh_vertex_array(ctx, self.prog, vbo, ibo))
        size = (S * max(self.n, 1), S)
        self.texture = self._own(ctx.texture(size, 1, dtype="f4"))
        self.texture.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth = self._own(ctx.depth_renderbuffer(size))
        self.fbo = self._own(
            ctx.framebuffer(color_attachments=[self.texture], depth_attachment=self.depth)
        )

    def draw(self) -> None:
        """Render every light's slot (1 where no surface is)."""
        ctx, S = self.ctx, SHADOW_MAP_SIZE
        self.fbo.use()
        self.fbo.clear(1.0, 1.0, 1.0, 1.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        for i in range(self.n):
            self.fbo.viewport = (i * S, 0, S, S)
            self.prog["view_proj"].write(self.view_proj[i].T.astype("f4").tobytes())
            self.vao.render()
        ctx.disable(ctx.DEPTH_TEST)
        self.fbo.viewport = (0, 0, S * max(self.n, 1), S)

    def bind(self, prog, unit: int) -> None:
        """The atlas on texture ``unit`` and ``shadow.glsl``'s uniforms of ``prog``."""
        self.texture.use(unit)
        if "shadow_atlas" not in prog:
            return
        prog["shadow_atlas"].value = unit
        prog["light_view_proj"].write(
            np.ascontiguousarray(self.view_proj.transpose(0, 2, 1), np.float32).tobytes()
        )
        prog["shadow_light"].write(np.ascontiguousarray(self.directions, np.float32).tobytes())
        prog["shadow_offset"].value = float(self.offset)

    def read(self) -> np.ndarray:
        """The atlas ``(S, n S)`` float32, in GL's row order (row 0 at the bottom), as
        ``model._cast_shadow`` reads it."""
        S = SHADOW_MAP_SIZE
        raw = self.texture.read(alignment=1)
        return np.frombuffer(raw, np.float32).reshape(S, S * max(self.n, 1)).copy()

    def release(self) -> None:
        while self._owned:
            self._owned.pop().release()
