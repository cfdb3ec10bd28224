"""The G-buffer pass: rasterise a mesh with moderngl into packed float render targets.

Targets: 0 = normal + coverage, 1 = tangent, 2 = view, 3 = albedo + wetness map,
4 = tangent map + drying map, then the skin colour, then the cast shadows' visibility (one
light a channel), each only when the scene has it. ``rasterize`` reads them back into the
planar ``GBuffer``; the realtime renderer shades them where they are.
"""

from __future__ import annotations

import numpy as np

from ..model._concrete import to_device
from ..model._gbuffer import GBuffer
from ..model._tangents import DEFAULT_LIFT
from ..scene._camera import Camera
from ..scene._mesh import Mesh
from ._context import gl_context
from ._drawing import BackFaceCulling, ClearRegion, NearestFirst, clear_targets, draw_mesh
from ._program import gbuffer_sources
from ._shadow import ShadowAtlas, check_shadow_lights

# Render-target format of the G-buffer: float32, as the JAX side reads it back. (float16
# targets were measured too: 57.7 vs 58.7 ms a 1024^2 frame, not worth the precision.)
GBUFFER_DTYPE = "f4"


def _texture(ctx, img: np.ndarray, unit: int):
    img = np.asarray(img, np.float32)
    if img.ndim == 3 and img.shape[2] == 3:  # RGBA texels: llvmpipe filters them faster
        img = np.concatenate([img, np.ones_like(img[..., :1])], axis=2)  # (shaders read .rgb)
    comps = 1 if img.ndim == 2 else img.shape[2]
    h, w = img.shape[:2]
    # image row 0 is the top; GL's texture row 0 is v = 0 (bottom)
    tex = ctx.texture((w, h), comps, np.ascontiguousarray(img[::-1]).tobytes(), dtype="f4")
    tex.filter = (ctx.LINEAR, ctx.LINEAR)
    tex.repeat_x = tex.repeat_y = True
    tex.use(unit)
    return tex


def _per_vertex(values, mesh: Mesh, what: str) -> bool:
    """Whether a wetness or drying map is given per vertex (``(n,)``) rather than as an
    image; a 1-D array of another length is an error."""
    if values is None or np.ndim(values) != 1:
        return False
    if len(values) != len(mesh.positions):
        raise ValueError(
            f"per-vertex {what} map of {len(values)} values for a mesh of "
            f"{len(mesh.positions)} vertices"
        )
    return True


def surface_flags(
    mesh: Mesh, wetness, tangent_map, drying, two_sided: bool, skin=None, cast_shadows=False
) -> dict:
    """The surface stage's shader flags (gbuffer.frag's; forward.frag shares its code)."""
    return {
        "CAST_SHADOWS": bool(cast_shadows),
        "HAS_SKIN": skin is not None,
        "HAS_WETNESS": wetness is not None,
        "HAS_TANGENT_MAP": tangent_map is not None,
        "HAS_DRYING": drying is not None,
        "TWO_SIDED": bool(two_sided),
        "VERTEX_WETNESS": _per_vertex(wetness, mesh, "wetness"),
        "VERTEX_DRYING": _per_vertex(drying, mesh, "drying"),
    }


def upload_surface(ctx, own, prog, mesh: Mesh, flags: dict, maps: tuple, lift: float, names):
    """The surface stage's inputs on the GPU, for ``prog``: the ``maps`` (albedo, wetness,
    tangent map, drying, skin; ``None`` where absent; a per-vertex wetness or drying map
    goes into the vertex buffer instead of a texture; a ``(3,)`` albedo or skin is a
    uniform colour) bound to the sampler uniforms ``names`` (in the same order), ``lift``,
    and the mesh's vertex and index buffers. ``own`` registers every GL object made.

    Returns ``(textures, vbo, ibo)``: the ``(unit, texture)`` pairs to bind before drawing
    and the buffers (for ``mesh_vertex_array``).
    """
    albedo, wetness, tangent_map, drying, skin = maps
    uniform = lambda c: np.broadcast_to(np.asarray(c, np.float32), (2, 2, 3))  # noqa: E731
    images = (
        uniform(albedo) if np.ndim(albedo) == 1 else albedo,
        None if flags["VERTEX_WETNESS"] else wetness,  # else an attribute
        tangent_map,
        None if flags["VERTEX_DRYING"] else drying,
        uniform(skin) if skin is not None and np.ndim(skin) == 1 else skin,
    )
    textures = []
    for unit, (name, img) in enumerate((k, v) for k, v in zip(names, images) if v is not None):
        textures.append((unit, own(_texture(ctx, img, unit))))
        if name in prog:
            prog[name].value = unit
    if "lift" in prog:
        prog["lift"].value = float(lift)
    n = len(mesh.positions)
    combs = mesh.combs if mesh.combs is not None else np.zeros_like(mesh.positions)
    uvs = mesh.uvs if mesh.uvs is not None else np.zeros((n, 2), np.float32)
    vmaps = np.zeros((n, 2), np.float32)
    for i, key in enumerate(("VERTEX_WETNESS", "VERTEX_DRYING")):
        if flags[key]:
            vmaps[:, i] = (wetness, drying)[i]
    vertices = np.hstack([mesh.positions, mesh.normals, uvs, combs, vmaps]).astype("f4")
    vbo = own(ctx.buffer(vertices.tobytes()))
    ibo = own(ctx.buffer(np.ascontiguousarray(mesh.faces, np.uint32).tobytes()))
    return textures, vbo, ibo


def mesh_vertex_array(ctx, prog, vbo, ibo):
    """``prog``'s vertex array over ``upload_surface``'s buffers (unused inputs skipped)."""
    layout = (vbo, "3f 3f 2f 3f 2f", "in_position", "in_normal", "in_uv", "in_comb", "in_maps")
    return ctx.vertex_array(prog, [layout], ibo, skip_errors=True)


class GBufferPass:
    """Program, mesh buffers, texture maps and render targets of the G-buffer pass.

    Arguments
    ---------
    mesh, camera
        What to draw and from where.
    albedo
        ``(h, w, 3)`` linear texture (row 0 at the top) or ``(3,)`` uniform colour.
    skin
        The skin colour, as ``albedo`` (SPEC 3, 3.16), or ``None``: the skin is the albedo.
    wetness, tangent_map, drying
        Optional ``(h, w)`` / ``(h, w, 3)`` maps, linear values in [0, 1]; ``wetness`` and
        ``drying`` may also be ``(n,)`` per-vertex values (one per mesh vertex),
        interpolated across each triangle (meshes without UVs too).
    lift
        SPEC 4's lift of the combed tangent along ``N``.
    two_sided
        Flip ``N`` toward the eye where it faces away (an open mesh). Closed meshes are
        shaded one-sided (the default, SPEC 4): there ``E.N <= 0`` gives ``alpha_f = 1``.
    scale
        Render targets at ``scale`` x the camera's resolution (SSAA).
    order
        Draw the triangles nearest first (``NearestFirst``; the realtime renderer's
        choice); by default in the mesh's order.
    cull
        Leave out back faces where that cannot uncover anything (``BackFaceCulling``;
        ``preview``'s choice); by default every triangle is drawn.
    shadow_lights
        The lights whose cast shadows to compute (``ShadowAtlas``; at most
        ``MAX_SHADOW_LIGHTS``): the G-buffer's ``visibility``, one plane each, in their
        order. ``None`` (the default): no cast shadows.
    ctx
        The moderngl context to use (default: ``gl_context()``).

    Owns every GL object it makes: ``release()`` (or leaving a ``with`` block) frees them.
    """

    def __init__(
        self,
        mesh: Mesh,
        camera: Camera,
        albedo,
        *,
        wetness=None,
        tangent_map=None,
        drying=None,
        skin=None,
        lift: float = DEFAULT_LIFT,
        two_sided: bool = False,
        scale: int = 1,
        order: bool = False,
        cull: bool = False,
        shadow_lights=None,
        ctx=None,
    ):
        self.ctx = ctx or gl_context()
        # no lights: nothing to shadow (and no N_SHADOWS = 0 arrays in the shaders)
        self.shadow_lights = tuple(shadow_lights) if shadow_lights else None
        if self.shadow_lights is not None:
            check_shadow_lights(len(self.shadow_lights))
        self.atlas = None
        self.two_sided, self.order = bool(two_sided), bool(order)
        self.culling = BackFaceCulling(mesh, self.two_sided, cull)
        self.camera, self.scale = camera, scale
        self.has = {
            "skin": skin is not None,
            "wetness": wetness is not None,
            "tangent_map": tangent_map is not None,
            "drying": drying is not None,
        }
        self._owned = []  # every GL object made here, released in reverse order
        try:
            self._build(mesh, albedo, wetness, tangent_map, drying, skin, lift)
        except BaseException:
            self.release()  # nothing half-made is left behind
            raise

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def _build(self, mesh, albedo, wetness, tangent_map, drying, skin, lift) -> None:
        ctx = self.ctx
        shadows = self.shadow_lights is not None
        flags = surface_flags(mesh, wetness, tangent_map, drying, self.two_sided, skin, shadows)
        # the tangent map + drying map target only when the scene has one of them, then the
        # skin target when it has a skin colour (gbuffer.frag's locations 4 and 5), then the
        # cast shadows' visibility
        self.has_td = tangent_map is not None or drying is not None
        n_surface = 4 + self.has_td + (skin is not None)
        self.n_targets = n_surface + shadows
        values = (
            {"N_SHADOWS": len(self.shadow_lights), "VISIBILITY_LOCATION": n_surface}
            if shadows
            else None
        )
        vert, frag = gbuffer_sources(tuple(k for k, on in flags.items() if on), values)
        self.prog = self._own(ctx.program(vertex_shader=vert, fragment_shader=frag))
        self.maps, self.vbo, self.ibo = upload_surface(
            ctx,
            self._own,
            self.prog,
            mesh,
            flags,
            (albedo, wetness, tangent_map, drying, skin),
            lift,
            ("albedo_map", "wetness_map", "tangent_map", "drying_map", "skin_map"),
        )
        self.vao = self._own(mesh_vertex_array(ctx, self.prog, self.vbo, self.ibo))
        if shadows:  # the depth from each light, before the first draw (gl/_shadow.py)
            self.atlas = self._own(ShadowAtlas(ctx, mesh, self.vbo, self.ibo, self.shadow_lights))
        self.nearest_first = NearestFirst(mesh, self.ibo) if self.order else None
        w, h = self.size
        self.targets = [
            self._own(ctx.texture((w, h), 4, dtype=GBUFFER_DTYPE)) for _ in range(self.n_targets)
        ]
        for t in self.targets:
            t.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth = self._own(ctx.depth_renderbuffer((w, h)))
        self.fbo = self._own(
            ctx.framebuffer(color_attachments=self.targets, depth_attachment=self.depth)
        )
        self.clearing = ClearRegion(mesh, (w, h))

    def __enter__(self) -> GBufferPass:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width * self.scale, self.camera.height * self.scale

    def draw(self, camera: Camera | None = None) -> None:
        """Rasterise into the render targets (with ``camera``: from there, same image size)."""
        if camera is not None:
            if (camera.width, camera.height) != (self.camera.width, self.camera.height):
                raise ValueError("GBufferPass.draw: the camera's image size cannot change")
            self.camera = camera
        ctx = self.ctx
        for unit, tex in self.maps:
            tex.use(unit)
        if self.atlas is not None:
            self.atlas.bind(self.prog, len(self.maps))
        self.prog["view_proj"].write(self.camera.view_proj().T.astype("f4").tobytes())
        self.prog["eye"].value = tuple(float(x) for x in self.camera.eye)
        self.fbo.use()
        clear_targets(self.fbo, self.clearing.update(self.camera))
        ctx.enable(ctx.DEPTH_TEST)
        draw_mesh(ctx, self.vao, self.nearest_first, self.culling, self.camera)
        ctx.disable(ctx.DEPTH_TEST)

    def read(self) -> GBuffer:
        """The render targets as a planar ``GBuffer`` (row 0 at the top)."""
        w, h = self.size
        planes = [
            np.frombuffer(
                self.fbo.read(components=4, attachment=i, dtype="f4"), np.float32
            ).reshape(h, w, 4)[::-1]
            for i in range(self.n_targets)
        ]
        planar = lambda a: to_device(np.ascontiguousarray(a.transpose(2, 0, 1)))  # noqa: E731
        n, t, e, aw = planes[:4]
        td = planes[4] if self.has_td else None
        sk = planes[4 + self.has_td] if self.has["skin"] else None
        n_vis = 0 if self.atlas is None else self.atlas.n
        return GBuffer(
            normal=planar(n[..., :3]),
            tangent=planar(t[..., :3]),
            view=planar(e[..., :3]),
            albedo=planar(aw[..., :3]),
            mask=to_device(n[..., 3] > 0.5),
            wetness=to_device(np.clip(aw[..., 3], 0, 1)) if self.has["wetness"] else None,
            tangent_map=planar(td[..., :3]) if self.has["tangent_map"] else None,
            drying=to_device(np.clip(td[..., 3], 0, 1)) if self.has["drying"] else None,
            skin=planar(sk[..., :3]) if self.has["skin"] else None,
            visibility=planar(planes[-1][..., :n_vis]) if n_vis else None,
        )

    def release(self) -> None:
        """Free every GL object this pass made (safe to call twice)."""
        while self._owned:
            self._owned.pop().release()


def rasterize(
    mesh: Mesh,
    camera: Camera,
    albedo,
    *,
    wetness=None,
    tangent_map=None,
    drying=None,
    skin=None,
    lift: float = DEFAULT_LIFT,
    two_sided: bool = False,
    scale: int = 1,
    shadow_lights=None,
    ctx=None,
) -> GBuffer:
    """The G-buffer of ``mesh`` seen by ``camera``, at ``scale`` x the camera's resolution.

    Arguments
    ---------
    mesh, camera, albedo, wetness, tangent_map, drying, skin, lift, two_sided, scale,
    shadow_lights, ctx
        As for ``GBufferPass``: texture images are ``(h, w[, c])`` float arrays, row 0 at
        the top, linear values; ``albedo`` and ``skin`` may be ``(3,)`` uniform colours.

    Returns
    -------
    The planar ``GBuffer``; the pass's GL objects are released before returning.
    """
    with GBufferPass(
        mesh,
        camera,
        albedo,
        wetness=wetness,
        tangent_map=tangent_map,
        drying=drying,
        skin=skin,
        lift=lift,
        two_sided=two_sided,
        scale=scale,
        shadow_lights=shadow_lights,
        ctx=ctx,
    ) as gp:
        gp.draw()
        return gp.read()


__all__ = ["GBufferPass", "rasterize"]
