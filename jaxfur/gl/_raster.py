"""The G-buffer pass: rasterise a mesh with moderngl into packed float render targets.

Targets: 0 = normal + coverage, 1 = tangent, 2 = view, 3 = albedo + wetness map,
4 = tangent map + drying map. ``rasterize`` reads them back into the planar ``GBuffer``;
the realtime renderer shades them where they are.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..model._gbuffer import GBuffer
from ..model._tangents import DEFAULT_LIFT
from ..scene._camera import Camera
from ..scene._mesh import Mesh
from ._context import gl_context
from ._program import gbuffer_sources

# Render-target format of the G-buffer: float32, as the JAX side reads it back. (float16
# targets were measured too: 57.7 vs 58.7 ms a 1024^2 frame, not worth the precision.)
GBUFFER_DTYPE = "f4"


def _texture(ctx, img: np.ndarray, unit: int):
    img = np.asarray(img, np.float32)
    comps = 1 if img.ndim == 2 else img.shape[2]
    h, w = img.shape[:2]
    # image row 0 is the top; GL's texture row 0 is v = 0 (bottom)
    tex = ctx.texture((w, h), comps, np.ascontiguousarray(img[::-1]).tobytes(), dtype="f4")
    tex.filter = (ctx.LINEAR, ctx.LINEAR)
    tex.repeat_x = tex.repeat_y = True
    tex.use(unit)
    return tex


class GBufferPass:
    """Program, mesh buffers, texture maps and render targets of the G-buffer pass."""

    def __init__(
        self,
        mesh: Mesh,
        camera: Camera,
        albedo,
        *,
        wetness=None,
        tangent_map=None,
        drying=None,
        lift: float = DEFAULT_LIFT,
        scale: int = 1,
        ctx=None,
    ):
        ctx = self.ctx = ctx or gl_context()
        self.camera, self.scale = camera, scale
        self.has = {
            "wetness": wetness is not None,
            "tangent_map": tangent_map is not None,
            "drying": drying is not None,
        }
        flags = {
            "HAS_WETNESS": wetness is not None,
            "HAS_TANGENT_MAP": tangent_map is not None,
            "HAS_DRYING": drying is not None,
        }
        vert, frag = gbuffer_sources(tuple(k for k, on in flags.items() if on))
        self.prog = ctx.program(vertex_shader=vert, fragment_shader=frag)
        if np.ndim(albedo) == 1:
            albedo = np.broadcast_to(np.asarray(albedo, np.float32), (2, 2, 3))
        maps = {
            "albedo_map": albedo,
            "wetness_map": wetness,
            "tangent_map": tangent_map,
            "drying_map": drying,
        }
        self.maps = []
        for unit, (name, img) in enumerate((k, v) for k, v in maps.items() if v is not None):
            self.maps.append((unit, _texture(ctx, img, unit)))
            if name in self.prog:
                self.prog[name].value = unit
        if "lift" in self.prog:
            self.prog["lift"].value = float(lift)
        combs = mesh.combs if mesh.combs is not None else np.zeros_like(mesh.positions)
        uvs = mesh.uvs if mesh.uvs is not None else np.zeros((len(mesh.positions), 2), np.float32)
        self.vbo = ctx.buffer(
            np.hstack([mesh.positions, mesh.normals, uvs, combs]).astype("f4").tobytes()
        )
        self.ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, np.uint32).tobytes())
        self.vao = ctx.vertex_array(
            self.prog,
            [(self.vbo, "3f 3f 2f 3f", "in_position", "in_normal", "in_uv", "in_comb")],
            self.ibo,
            skip_errors=True,
        )
        w, h = self.size
        # the fifth target (tangent map + drying map) only when the scene has one of them
        self.n_targets = 5 if (tangent_map is not None or drying is not None) else 4
        self.targets = [ctx.texture((w, h), 4, dtype=GBUFFER_DTYPE) for _ in range(self.n_targets)]
        for t in self.targets:
            t.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth = ctx.depth_renderbuffer((w, h))
        self.fbo = ctx.framebuffer(color_attachments=self.targets, depth_attachment=self.depth)

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width * self.scale, self.camera.height * self.scale

    def draw(self, camera: Camera | None = None) -> None:
        if camera is not None:
            if (camera.width, camera.height) != (self.camera.width, self.camera.height):
                raise ValueError("GBufferPass.draw: the camera's image size cannot change")
            self.camera = camera
        ctx = self.ctx
        for unit, tex in self.maps:
            tex.use(unit)
        self.prog["view_proj"].write(self.camera.view_proj().T.astype("f4").tobytes())
        self.prog["eye"].value = tuple(float(x) for x in self.camera.eye)
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        self.vao.render()
        ctx.disable(ctx.DEPTH_TEST)

    def read(self) -> GBuffer:
        w, h = self.size
        planes = [
            np.frombuffer(
                self.fbo.read(components=4, attachment=i, dtype="f4"), np.float32
            ).reshape(h, w, 4)[::-1]
            for i in range(self.n_targets)
        ] + [None] * (5 - self.n_targets)
        planar = lambda a: jnp.asarray(np.ascontiguousarray(a.transpose(2, 0, 1)))  # noqa: E731
        n, t, e, aw, td = planes
        return GBuffer(
            normal=planar(n[..., :3]),
            tangent=planar(t[..., :3]),
            view=planar(e[..., :3]),
            albedo=planar(aw[..., :3]),
            mask=jnp.asarray(n[..., 3] > 0.5),
            wetness=jnp.asarray(np.clip(aw[..., 3], 0, 1)) if self.has["wetness"] else None,
            tangent_map=planar(td[..., :3]) if self.has["tangent_map"] else None,
            drying=jnp.asarray(np.clip(td[..., 3], 0, 1)) if self.has["drying"] else None,
        )

    def release(self) -> None:
        for obj in (
            *self.targets,
            self.depth,
            self.fbo,
            self.vao,
            self.vbo,
            self.ibo,
            self.prog,
            *(t for _, t in self.maps),
        ):
            obj.release()


def rasterize(
    mesh: Mesh,
    camera: Camera,
    albedo,
    *,
    wetness=None,
    tangent_map=None,
    drying=None,
    lift: float = DEFAULT_LIFT,
    scale: int = 1,
) -> GBuffer:
    """The G-buffer of ``mesh`` seen by ``camera``, at ``scale`` x the camera's resolution.

    Texture images are ``(h, w[, c])`` float arrays, row 0 at the top, linear values;
    ``albedo`` may be ``(3,)`` for a uniform colour.
    """
    gp = GBufferPass(
        mesh,
        camera,
        albedo,
        wetness=wetness,
        tangent_map=tangent_map,
        drying=drying,
        lift=lift,
        scale=scale,
    )
    try:
        gp.draw()
        return gp.read()
    finally:
        gp.release()


__all__ = ["GBufferPass", "rasterize"]
