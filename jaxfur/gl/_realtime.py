"""The realtime renderer: G-buffer pass, shading pass and SSAA resolve, all on the GPU.

Nothing leaves GL between passes: the shading pass reads the G-buffer pass's packed render
targets (``GBUFFER_PACKED``), the resolve pass box-filters the SSAA samples and, for a
window, encodes sRGB (at ``ssaa=1`` without sRGB the samples are the offscreen image and the
resolve runs only into a ``target``). ``preview`` and the fps benchmarks use this;
``parity`` compares its image with JAX shading the read-back G-buffer.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..model._features import Features
from ..model._gbuffer import GBuffer
from ..model._params import WET_FIELDS, check_fu
from ..scene._camera import Camera
from ..scene._file import Scene
from ._context import gl_context
from ._program import fragment_source, resolve_source, vertex_source
from ._raster import GBufferPass
from ._shade import fur_uniforms, host_interpolate, set_fur_uniforms, set_lights


def _features(scene: Scene, drying: bool) -> Features:
    """The scene's Features, from a 1x1 stand-in G-buffer with the same optional planes."""
    z3, z1 = jnp.zeros((3, 1, 1)), jnp.zeros((1, 1))
    stand_in = GBuffer(
        z3,
        z3,
        z3,
        z3,
        mask=jnp.ones((1, 1), bool),
        wetness=z1 if scene.wetness_map is not None else None,
        tangent_map=z3 if scene.tangent_map is not None else None,
        drying=z1 if scene.drying_map is not None else None,
        skin=z3 if scene.skin is not None else None,
        visibility=(
            jnp.ones((len(scene.lights), 1, 1)) if scene.cast_shadows and scene.lights else None
        ),
    )
    return Features.of(stand_in, scene.fur, len(scene.lights), drying)


class _SceneRenderer:
    """What the realtime and the forward renderer share: a private copy of the scene (so
    ``set_fur`` never writes into the caller's), the programs' ``Features``, the GL objects
    it owns, the fur and wetness uniforms, and reading images back.

    Subclasses build their passes in ``_build`` (from ``program_features``) and name the
    program that carries the fur uniforms in ``_fur_program``.

    With ``hoist`` (the default) a ``WetDry`` whose wetness is the same at every pixel (no
    wetness or drying map: ``fu`` is a uniform) is interpolated (3.20) once a frame on the
    host (``host_interpolate``, float32) and the program is the one of a ``FurParams``
    (``program_features``: no ``WET_DRY``), instead of every fragment interpolating the
    same parameters. With maps, or ``hoist=False``, each fragment interpolates.
    """

    def __init__(
        self, scene: Scene, *, ssaa: int, drying: bool, srgb: bool, ctx, hoist: bool = True
    ):
        if ssaa not in (1, 2, 4, 8):
            raise ValueError(f"ssaa = {ssaa}; allowed: 1, 2, 4, 8")
        self.ctx = ctx or gl_context()
        self.scene = dataclasses.replace(scene)  # ours: set_fur must not write into the caller's
        self.ssaa, self.drying, self.srgb = ssaa, drying, srgb
        self.features = f = _features(scene, drying)
        self.hoist = bool(hoist) and f.wet_dry and not f.local_wetness
        self.program_features = dataclasses.replace(f, wet_dry=False) if self.hoist else f
        self._fu = float(scene.fu)  # the global wetness the hoisted parameters are at
        self._owned = []  # every GL object made here, released in reverse order
        try:
            self._build()
        except BaseException:
            self.release()  # nothing half-made is left behind
            raise

    def _build(self) -> None:
        raise NotImplementedError

    def _fur_program(self):
        raise NotImplementedError

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def set_fur(self, fur, fu: float | None = None) -> None:
        """New parameters (same structure) and/or a new global wetness."""
        new = _features(dataclasses.replace(self.scene, fur=fur), self.drying)
        if new != self.features:
            raise ValueError(
                "set_fur: the new parameters need another program (make a new renderer)"
            )
        self.scene.fur = fur
        fu = None if fu is None else float(check_fu(fu))
        if not self.hoist:
            set_fur_uniforms(self._fur_program(), fur, fu)
            return
        self._dry_wet = fur_uniforms("dry", fur.dry), fur_uniforms("dry", fur.wet)
        self._set_hoisted(self._fu if fu is None else fu, self._dry_wet[0])

    def _set_hoisted(self, fu: float, keys) -> None:
        """The ``dry.*`` uniforms named in ``keys`` at the hoisted ``params.at(fu)``."""
        self._fu = fu
        u = host_interpolate(*self._dry_wet, fu)
        prog = self._fur_program()
        for name in keys:
            if name in prog:
                prog[name].value = u[name]

    def set_fu(self, fu: float) -> None:
        """A new global wetness ``fu`` in [0, 1]."""
        fu = float(check_fu(fu))
        if self.hoist:  # only the interpolated fields change
            self._set_hoisted(fu, [f"dry.{name}" for name in WET_FIELDS])
            return
        prog = self._fur_program()
        if "fu" in prog:
            prog["fu"].value = fu

    def _build_resolve(self, fbo) -> None:
        """The resolve pass of ``self.samples`` (drawn through ``fbo``) and the offscreen
        image it fills; at ``ssaa=1`` without sRGB the box filter of one sample is the
        identity, so the samples are the image (``direct``) and the pass runs only into a
        ``target``."""
        ctx, cam = self.ctx, self.scene.camera
        self.resolve_prog = self._own(
            ctx.program(
                vertex_shader=vertex_source(),
                fragment_shader=resolve_source(self.ssaa, self.srgb),
            )
        )
        self.direct = self.ssaa == 1 and not self.srgb
        if self.direct:
            self.out, self.out_fbo = self.samples, fbo
        else:
            self.out = self._own(ctx.texture((cam.width, cam.height), 4, dtype="f4"))
            self.out_fbo = self._own(ctx.framebuffer(color_attachments=[self.out]))
        self.empty_resolve = self._own(ctx.vertex_array(self.resolve_prog, []))

    def _resolve(self, target) -> None:
        """The resolve pass into ``target`` (``None``: the offscreen image)."""
        if self.direct and target is None:
            return  # the samples are the image
        self.samples.use(0)
        self.resolve_prog["samples"].value = 0
        (target or self.out_fbo).use()
        self.empty_resolve.render(mode=self.ctx.TRIANGLES, vertices=3)

    @staticmethod
    def _read(fbo, w: int, h: int) -> np.ndarray:
        raw = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(h, w, 4)
        return np.ascontiguousarray(raw[::-1, :, :3].transpose(2, 0, 1))

    def read(self) -> np.ndarray:
        """The last offscreen image, ``(3, h, w)`` float32 (linear unless ``srgb``)."""
        return self._read(self.out_fbo, self.scene.camera.width, self.scene.camera.height)

    def release(self) -> None:
        """Free every GL object this renderer made (safe to call twice)."""
        while self._owned:
            self._owned.pop().release()


class RealtimeRenderer(_SceneRenderer):
    """G-buffer, shading and resolve passes of a scene, kept on the GPU between frames.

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
    hoist
        Interpolate a ``WetDry`` on the host when no map makes the wetness vary per pixel
        (``_SceneRenderer``); ``False``: in every fragment.
    cull
        The G-buffer pass leaves out back faces where that cannot uncover anything
        (``BackFaceCulling``; ``preview``'s choice); by default it draws every triangle.
    ctx
        The moderngl context to use (default: ``gl_context()``).

    Owns every GL object it makes: ``release()`` (or leaving a ``with`` block) frees them.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        ssaa: int = 1,
        drying: bool = False,
        srgb: bool = False,
        hoist: bool = True,
        cull: bool = False,
        ctx=None,
    ):
        self.gpass = None  # the G-buffer pass owns its own objects
        self.cull = bool(cull)
        super().__init__(scene, ssaa=ssaa, drying=drying, srgb=srgb, ctx=ctx, hoist=hoist)

    def _fur_program(self):
        return self.shade_prog

    def _build(self) -> None:
        ctx, scene, f, ssaa = self.ctx, self.scene, self.program_features, self.ssaa
        self.gpass = GBufferPass(
            scene.mesh,
            scene.camera,
            scene.albedo,
            wetness=scene.wetness_map,
            tangent_map=scene.tangent_map,
            drying=scene.drying_map,
            skin=scene.skin,
            lift=scene.lift,
            two_sided=scene.two_sided,
            scale=ssaa,
            order=True,  # nearest first: fewer hidden fragments written to the targets
            cull=self.cull,
            shadow_lights=scene.lights if scene.cast_shadows else None,
            ctx=ctx,
        )
        self.shade_prog = self._own(
            ctx.program(
                vertex_shader=vertex_source(),
                fragment_shader=fragment_source(f, ("GBUFFER_PACKED",)),
            )
        )
        t = self.gpass.targets
        self.bindings = {
            "gb_normal": t[0],
            "gb_tangent": t[1],
            "gb_view": t[2],
            "gb_albedo": t[3],
            "gb_wetness": t[3],  # albedo + wetness map
        }
        if self.gpass.has_td:
            self.bindings["gb_tangent_map"] = t[4]  # tangent map + drying map
            if f.drying_map:
                self.bindings["gb_drying"] = t[4]
        if f.skin:
            self.bindings["gb_skin"] = t[4 + self.gpass.has_td]
        if f.cast_shadow:
            self.bindings["gb_visibility"] = t[-1]  # the last target (gl/_raster.py)
        w, h = self.gpass.size
        self.samples = self._own(ctx.texture((w, h), 4, dtype="f4"))
        self.samples.filter = (ctx.NEAREST, ctx.NEAREST)
        self.shade_fbo = self._own(ctx.framebuffer(color_attachments=[self.samples]))
        self._build_resolve(self.shade_fbo)
        self.empty = self._own(ctx.vertex_array(self.shade_prog, []))
        self.set_fur(scene.fur, scene.fu)
        set_lights(self.shade_prog, scene.lights)

    def draw(self, camera: Camera | None = None, target=None) -> None:
        """G-buffer, shading and resolve passes, into ``target`` (default: the offscreen image)."""
        ctx = self.ctx
        self.gpass.draw(camera)
        for unit, (name, tex) in enumerate(self.bindings.items()):
            tex.use(unit)
            if name in self.shade_prog:
                self.shade_prog[name].value = unit
        self.shade_fbo.use()
        self.empty.render(mode=ctx.TRIANGLES, vertices=3)
        self._resolve(target)

    def read_samples(self) -> np.ndarray:
        """The shaded SSAA samples before the resolve, ``(3, s h, s w)``."""
        return self._read(self.shade_fbo, *self.gpass.size)

    def release(self) -> None:
        """Free every GL object this renderer made (safe to call twice)."""
        super().release()
        if self.gpass is not None:
            self.gpass.release()
