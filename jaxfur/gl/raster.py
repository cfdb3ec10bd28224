"""The G-buffer pass: rasterise a mesh with moderngl into the planar ``GBuffer``."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..camera import Camera
from ..gbuffer import GBuffer
from ..mesh import Mesh
from .context import gl_context
from .program import shader_source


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


def rasterize(
    mesh: Mesh,
    camera: Camera,
    albedo: np.ndarray,
    *,
    wetness: np.ndarray | None = None,
    tangent_map: np.ndarray | None = None,
    drying: np.ndarray | None = None,
    lift: float = 0.15,
    scale: int = 1,
) -> GBuffer:
    """The G-buffer of ``mesh`` seen by ``camera``, at ``scale`` x the camera's resolution.

    Texture images are ``(h, w[, c])`` float arrays, row 0 at the top, linear values;
    ``albedo`` may be ``(3,)`` for a uniform colour.
    """
    ctx = gl_context()
    w, h = camera.width * scale, camera.height * scale
    flags = {"HAS_WETNESS": wetness is not None, "HAS_TANGENT_MAP": tangent_map is not None, "HAS_DRYING": drying is not None}
    header = "#version 330 core\n" + "".join(f"#define {k}\n" for k, on in flags.items() if on)
    frag = header + shader_source("safe.glsl") + shader_source("gbuffer.frag")
    prog = ctx.program(vertex_shader="#version 330 core\n" + shader_source("gbuffer.vert"), fragment_shader=frag)
    if np.ndim(albedo) == 1:
        albedo = np.broadcast_to(np.asarray(albedo, np.float32), (2, 2, 3))
    maps = {"albedo_map": albedo, "wetness_map": wetness, "tangent_map": tangent_map, "drying_map": drying}
    textures = []
    for unit, (name, img) in enumerate((k, v) for k, v in maps.items() if v is not None):
        textures.append(_texture(ctx, img, unit))
        if name in prog:
            prog[name].value = unit
    prog["view_proj"].write(camera.view_proj().T.astype("f4").tobytes())
    prog["eye"].value = tuple(float(x) for x in camera.eye)
    if "lift" in prog:
        prog["lift"].value = float(lift)
    combs = mesh.combs if mesh.combs is not None else np.zeros_like(mesh.positions)
    uvs = mesh.uvs if mesh.uvs is not None else np.zeros((len(mesh.positions), 2), np.float32)
    vbo = ctx.buffer(np.hstack([mesh.positions, mesh.normals, uvs, combs]).astype("f4").tobytes())
    ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, np.uint32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f 3f 2f 3f", "in_position", "in_normal", "in_uv", "in_comb")], ibo,
                           skip_errors=True)  # fmt: skip
    targets = [ctx.texture((w, h), 4, dtype="f4") for _ in range(5)]
    depth = ctx.depth_renderbuffer((w, h))
    fbo = ctx.framebuffer(color_attachments=targets, depth_attachment=depth)
    try:
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        vao.render()
        ctx.disable(ctx.DEPTH_TEST)
        planes = [
            np.frombuffer(fbo.read(components=4, attachment=i, dtype="f4"), np.float32).reshape(h, w, 4)[::-1]
            for i in range(5)
        ]
    finally:
        for obj in (*targets, depth, fbo, vao, vbo, ibo, prog, *textures):
            obj.release()
    planar = lambda a: jnp.asarray(np.ascontiguousarray(a.transpose(2, 0, 1)))  # noqa: E731
    n, t, e, aw, td = planes
    mask = n[..., 3] > 0.5
    return GBuffer(
        normal=planar(n[..., :3]), tangent=planar(t[..., :3]), view=planar(e[..., :3]),
        albedo=planar(aw[..., :3]), mask=jnp.asarray(mask),
        wetness=jnp.asarray(np.clip(aw[..., 3], 0, 1)) if wetness is not None else None,
        tangent_map=planar(td[..., :3]) if tangent_map is not None else None,
        drying=jnp.asarray(np.clip(td[..., 3], 0, 1)) if drying is not None else None,
    )  # fmt: skip
