"""The forward realtime renderer: one pass shades the mesh's fragments, then the SSAA resolve.

The fragment shader is the shading pass itself (``shading.frag`` with ``FORWARD``): it reads
the surface from the interpolated vertex attributes and the texture maps
(``forward.frag``, the same expressions as ``gbuffer.frag``) instead of a float G-buffer, so
no render target is written and read back between rasterisation and shading. ``preview``
uses this; ``RealtimeRenderer`` (G-buffer, shading, resolve) stays for parity with JAX.

Each sample is shaded about once without a depth pre-pass: the triangles are drawn nearest
first (``NearestFirst``: sorted by their centroids' depth along the view, again whenever
the camera moves), so the depth test rejects the fragments behind before they are shaded.
At ``ssaa=1`` without sRGB the shaded samples are the offscreen image itself (the box filter
of one sample is the identity): no resolve pass runs unless a ``target`` is given.

With ``cull`` (``preview``'s choice) the back faces of a closed, outward-wound, one-sided
mesh are not drawn while the whole mesh lies beyond the near plane (``BackFaceCulling``):
only samples where a back face won a depth tie with the front face at a silhouette can
change, and about half the triangles are drawn.
"""

from __future__ import annotations

import numpy as np

from ..scene._camera import Camera
from ..scene._file import Scene
from ._drawing import BackFaceCulling, ClearRegion, NearestFirst, clear_targets, draw_mesh
from ._program import depth_sources, forward_sources
from ._raster import mesh_vertex_array, surface_flags, upload_surface
from ._realtime import _SceneRenderer
from ._shade import set_lights
from ._shadow import ShadowAtlas


class ForwardRenderer(_SceneRenderer):
    """Forward shading and resolve passes of a scene, kept on the GPU between frames.

    Arguments
    ---------
    scene
        The scene; the renderer keeps its own copy (``set_fur`` changes the copy, never the
        caller's scene).
    ssaa
        Samples per pixel axis (1, 2, 4, 8).
    drying
        Drive the drying map (SPEC 5.2).
    srgb
        Encode the resolved image as sRGB (for a window).
    prepass
        Lay down depth first (a program that shades nothing), then shade only the nearest
        fragment of each sample (depth test "<="). Off by default: the nearest-first order
        does the same for less (one pass over the mesh, not two).
    order
        Draw the triangles nearest first (``NearestFirst``; ``False``: the mesh's order).
    hoist
        Interpolate a ``WetDry`` on the host when no map makes the wetness vary per pixel
        (``_SceneRenderer``); ``False``: in every fragment.
    cull
        Leave out back faces where that cannot uncover anything (``BackFaceCulling``);
        otherwise every triangle is drawn. ``culls`` says whether the last frame culled.
    ctx
        The moderngl context to use (default: ``gl_context()``).

    The same interface as ``RealtimeRenderer``. Owns every GL object it makes:
    ``release()`` (or leaving a ``with`` block) frees them.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        ssaa: int = 1,
        drying: bool = False,
        srgb: bool = False,
        prepass: bool = False,
        order: bool = True,
        hoist: bool = True,
        cull: bool = False,
        ctx=None,
    ):
        self.camera = scene.camera
        self.prepass, self.order = bool(prepass), bool(order)
        self.culling = BackFaceCulling(scene.mesh, scene.two_sided, cull)
        super().__init__(scene, ssaa=ssaa, drying=drying, srgb=srgb, ctx=ctx, hoist=hoist)

    def _fur_program(self):
        return self.prog

    @property
    def cull(self) -> bool:
        """Whether this scene's back faces may be culled (``BackFaceCulling.possible``)."""
        return self.culling.possible

    @property
    def culls(self) -> bool:
        """Whether the last frame culled its back faces."""
        return self.culling.on

    @property
    def size(self) -> tuple[int, int]:
        """The sample grid: ``ssaa`` x the camera's resolution."""
        return self.camera.width * self.ssaa, self.camera.height * self.ssaa

    def _build(self) -> None:
        ctx, sc = self.ctx, self.scene
        mesh, wetness, drying = sc.mesh, sc.wetness_map, sc.drying_map
        shadows = sc.cast_shadows and len(sc.lights) > 0  # (no lights: nothing to shadow)
        flags = surface_flags(mesh, wetness, sc.tangent_map, drying, sc.two_sided, sc.skin, shadows)
        vert, frag = forward_sources(
            self.program_features,
            tuple(k for k, on in flags.items() if on),
            {"N_SHADOWS": len(sc.lights)} if shadows else None,
        )
        self.prog = self._own(ctx.program(vertex_shader=vert, fragment_shader=frag))
        self.maps, vbo, ibo = upload_surface(
            ctx,
            self._own,
            self.prog,
            mesh,
            flags,
            (sc.albedo, wetness, sc.tangent_map, drying, sc.skin),
            sc.lift,
            ("albedo_tex", "wetness_tex", "tangent_tex", "drying_tex", "skin_tex"),
        )
        self.vao = self._own(mesh_vertex_array(ctx, self.prog, vbo, ibo))
        # the shadow maps, looked up by each fragment (forward.frag, shadow.glsl)
        self.atlas = self._own(ShadowAtlas(ctx, mesh, vbo, ibo, sc.lights)) if shadows else None
        self.nearest_first = NearestFirst(mesh, ibo) if self.order else None
        if self.prepass:
            vert, frag = depth_sources()
            self.depth_prog = self._own(ctx.program(vertex_shader=vert, fragment_shader=frag))
            self.depth_vao = self._own(mesh_vertex_array(ctx, self.depth_prog, vbo, ibo))
        w, h = self.size
        self.samples = self._own(ctx.texture((w, h), 4, dtype="f4"))
        self.samples.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth = self._own(ctx.depth_renderbuffer((w, h)))
        self.fbo = self._own(
            ctx.framebuffer(color_attachments=[self.samples], depth_attachment=self.depth)
        )
        self.clearing = ClearRegion(sc.mesh, (w, h))
        self._build_resolve(self.fbo)
        self.set_fur(sc.fur, sc.fu)
        set_lights(self.prog, sc.lights)

    def draw(self, camera: Camera | None = None, target=None) -> None:
        """Forward and resolve passes, into ``target`` (default: the offscreen image); with
        ``camera``, from there (same image size)."""
        if camera is not None:
            if (camera.width, camera.height) != (self.camera.width, self.camera.height):
                raise ValueError("ForwardRenderer.draw: the camera's image size cannot change")
            self.camera = camera
        ctx = self.ctx
        for unit, tex in self.maps:
            tex.use(unit)
        if self.atlas is not None:
            self.atlas.bind(self.prog, len(self.maps))
        view_proj = self.camera.view_proj().T.astype("f4").tobytes()
        self.prog["view_proj"].write(view_proj)
        if "eye" in self.prog:  # (without lights the shader reads no view vector)
            self.prog["eye"].value = tuple(float(x) for x in self.camera.eye)
        self.fbo.use()
        clear_targets(self.fbo, self.clearing.update(self.camera))
        ctx.enable(ctx.DEPTH_TEST)
        if self.prepass:
            self.depth_prog["view_proj"].write(view_proj)
            self.fbo.color_mask = (False, False, False, False)
            draw_mesh(ctx, self.depth_vao, self.nearest_first, self.culling, self.camera)
            self.fbo.color_mask = (True, True, True, True)
            ctx.depth_func = "<="  # the same vertex stage, so the same depths: equal passes
        draw_mesh(ctx, self.vao, self.nearest_first, self.culling, self.camera)
        ctx.depth_func = "<"
        ctx.disable(ctx.DEPTH_TEST)
        self._resolve(target)

    def read_samples(self) -> np.ndarray:
        """The shaded SSAA samples before the resolve, ``(3, s h, s w)``."""
        return self._read(self.fbo, *self.size)
