"""Rendering a G-buffer with the GLSL twin: textures in, a linear float32 image out."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model import _safe
from ..model._features import Features
from ..model._gbuffer import GBuffer, Light, check_visibility
from ..model._params import FIELDS, WET_FIELDS, FurParams, WetDry, check_fu
from ._context import gl_context
from ._program import fragment_source, vertex_source
from ._shadow import check_shadow_lights


def _interleaved(x) -> bytes:
    a = np.asarray(x, np.float32)
    a = a.transpose(1, 2, 0) if a.ndim == 3 else a
    return np.ascontiguousarray(a).tobytes()


def fur_uniforms(prefix: str, p: FurParams) -> dict[str, float]:
    """The one mapping from FurParams fields to uniforms: ``dry.Ks``, ``wet.Ks``, ..."""
    out = {}
    for name in FIELDS:
        v = np.asarray(getattr(p, name), np.float64)
        if v.ndim:
            raise ValueError(
                f"the GL renderer takes uniform parameters; FurParams.{name} has shape {v.shape}"
            )
        out[f"{prefix}.{name}"] = float(v)
    return out


def set_fur_uniforms(prog, params, fu: float | None = None) -> None:
    """The ``dry.*`` (and, for a WetDry, ``wet.*``) uniforms, and ``fu`` when given."""
    u = (
        fur_uniforms("dry", params.dry) | fur_uniforms("wet", params.wet)
        if isinstance(params, WetDry)
        else fur_uniforms("dry", params)
    )
    if fu is not None:
        u["fu"] = float(fu)
    for name, value in u.items():
        if name in prog:
            prog[name].value = value


def host_interpolate(dry: dict[str, float], wet: dict[str, float], fu: float) -> dict[str, float]:
    """``WetDry.interpolate`` (3.20) on the host, in float32 as the shader computes it.

    Arguments
    ---------
    dry, wet
        ``fur_uniforms("dry", params.dry)`` and ``fur_uniforms("dry", params.wet)``.
    fu
        The global wetness in [0, 1] (checked by the caller).

    Returns
    -------
    The ``dry.*`` uniforms of ``params.at(fu)``: ``V_dry + fu (V_wet - V_dry)`` for
    ``WET_FIELDS``, the other fields as ``dry``.
    """
    f = np.float32(fu)
    out = dict(dry)
    for name in WET_FIELDS:
        key = f"dry.{name}"
        d, w = np.float32(dry[key]), np.float32(wet[key])
        out[key] = float(d + f * (w - d))  # (3.20)
    return out


def unit_directions(lights: Sequence[Light]) -> np.ndarray:
    """The lights' directions normalised as the shading normalises them (``_safe.normalize``
    in float32: ``v / sqrt(v.v)``, ``(0, 0, 1)`` where ``v.v <= eps^2``), ``(n, 3)``: once
    a frame on the host instead of in every fragment."""
    f32 = np.float32
    v = np.stack([np.asarray(light.direction, f32) for light in lights]).astype(f32)
    n2 = (v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]).astype(f32)
    ok = n2 > f32(_safe.eps(f32)) ** 2
    inv = (f32(1) / np.sqrt(np.where(ok, n2, f32(1)))).astype(f32)
    return np.where(ok[:, None], v * inv[:, None], np.array([0, 0, 1], f32)).astype(f32)


def set_lights(prog, lights: Sequence[Light]) -> None:
    """The light uniforms ``light_dir[i]`` (unit: ``unit_directions``), ``light_color[i]``
    of the shading pass."""
    if not lights:
        return
    colors = np.stack([np.asarray(light.color, np.float32) for light in lights])
    for key, data in (("light_dir", unit_directions(lights)), ("light_color", colors)):
        if key in prog:
            prog[key].write(np.ascontiguousarray(data, np.float32).tobytes())


class GLShader:
    """A compiled program with the G-buffer uploaded as textures; ``render`` re-draws it.

    Arguments
    ---------
    gbuffer, params, lights, fu, drying, features
        As for ``jaxfur.shade``.
    ctx
        The moderngl context to use (default: ``gl_context()``, the process's one).

    Owns its program, textures, render target and vertex array: ``release()`` (or leaving a
    ``with GLShader(...) as s:`` block) frees them. Render-only timing
    (``render(read=False)`` then ``finish()``) is what the benchmarks compare with JAX.
    """

    def __init__(
        self,
        gbuffer: GBuffer,
        params,
        lights: Sequence[Light],
        *,
        fu=None,
        drying=False,
        features=None,
        ctx=None,
    ):
        self._owned = []  # every GL object made here, released in reverse order
        if isinstance(params, WetDry):
            if fu is None:
                raise ValueError(
                    "shade_gl: params is a WetDry; pass the global wetness fu in [0, 1]"
                )
            fu = float(check_fu(fu))
        elif not isinstance(params, FurParams):
            raise ValueError(
                f"shade_gl: params must be a FurParams or a WetDry, got {type(params).__name__}"
            )
        elif fu is not None:
            raise ValueError(
                "shade_gl: fu applies to a WetDry; a FurParams is already at one wetness"
            )
        lights = tuple(lights)
        f = features or Features.of(gbuffer, params, len(lights), drying)
        self.features, self.shape = f, gbuffer.shape
        self.ctx = ctx or gl_context()
        try:
            self._build(gbuffer, params, lights, fu)
        except BaseException:
            self.release()  # nothing half-made is left behind
            raise

    def _build(self, gbuffer: GBuffer, params, lights, fu) -> None:
        ctx, f = self.ctx, self.features
        h, w = gbuffer.shape
        self.prog = self._own(
            ctx.program(vertex_shader=vertex_source(), fragment_shader=fragment_source(f))
        )
        textures = {
            "gb_normal": gbuffer.normal,
            "gb_tangent": gbuffer.tangent,
            "gb_view": gbuffer.view,
            "gb_albedo": gbuffer.albedo,
        }
        if f.skin:
            textures["gb_skin"] = gbuffer.skin
        if f.tangent_map:
            textures["gb_tangent_map"] = gbuffer.tangent_map
        if f.wetness_map:
            textures["gb_wetness"] = gbuffer.wetness
        if f.drying_map:
            textures["gb_drying"] = gbuffer.drying
        if f.mask:
            textures["gb_mask"] = np.asarray(gbuffer.mask, np.float32)
        if f.cast_shadow:  # one light a channel (gl/_shadow.py: at most MAX_SHADOW_LIGHTS)
            check_shadow_lights(len(lights))
            check_visibility(gbuffer, len(lights), "shade_gl")
            textures["gb_visibility"] = gbuffer.visibility
        self.textures = []
        for unit, (name, data) in enumerate(textures.items()):
            comps = np.shape(data)[0] if np.ndim(data) == 3 else 1
            tex = self._own(ctx.texture((w, h), comps, _interleaved(data), dtype="f4"))
            tex.filter = (ctx.NEAREST, ctx.NEAREST)
            tex.use(unit)
            self.textures.append((unit, tex))
            if name in self.prog:
                self.prog[name].value = unit
        set_fur_uniforms(self.prog, params, fu)
        set_lights(self.prog, lights)
        self.target = self._own(ctx.texture((w, h), 4, dtype="f4"))
        self.fbo = self._own(ctx.framebuffer(color_attachments=[self.target]))
        self.vao = self._own(ctx.vertex_array(self.prog, []))

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def __enter__(self) -> GLShader:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def render(self, read: bool = True) -> np.ndarray | None:
        """Draw; with ``read`` return the ``(3, h, w)`` linear float32 image."""
        for unit, tex in self.textures:
            tex.use(unit)
        self.fbo.use()
        self.vao.render(mode=self.ctx.TRIANGLES, vertices=3)
        if not read:
            return None
        h, w = self.shape
        raw = np.frombuffer(self.fbo.read(components=4, dtype="f4"), np.float32).reshape(h, w, 4)
        return np.ascontiguousarray(raw[..., :3].transpose(2, 0, 1))

    def finish(self) -> None:
        self.ctx.finish()

    def release(self) -> None:
        """Free every GL object this shader made (safe to call twice)."""
        while self._owned:
            self._owned.pop().release()


def shade_gl(
    gbuffer: GBuffer, params, lights: Sequence[Light], *, fu=None, drying=False, features=None
) -> np.ndarray:
    """``shade`` through the GLSL twin: ``(3, h, w)`` linear float32 radiance.

    Arguments
    ---------
    gbuffer, params, lights, fu, drying, features
        As for ``jaxfur.shade``; the parameters must be uniform (scalars).

    Returns
    -------
    The image, read back from a ``GLShader`` that is released before returning.
    """
    with GLShader(gbuffer, params, lights, fu=fu, drying=drying, features=features) as s:
        return s.render()
