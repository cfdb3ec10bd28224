"""Scene -> image on either backend: the GL G-buffer, then JAX or GLSL shading, then SSAA."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..gl._raster import rasterize
from ..gl._realtime import RealtimeRenderer
from ..gl._shade import shade_gl
from ..model._concrete import to_device
from ..model._gbuffer import GBuffer
from ..model._shading import shade
from ..scene._file import Scene

SSAA_FACTORS = (1, 2, 4, 8)


def _check_ssaa(ssaa: int) -> None:
    if ssaa not in SSAA_FACTORS:
        raise ValueError(f"ssaa = {ssaa}; allowed samples per pixel axis: {SSAA_FACTORS}")


def scene_gbuffer(scene: Scene, ssaa: int = 1) -> GBuffer:
    """The scene's G-buffer, rasterised on the GL context.

    Arguments:
        scene: a ``Scene`` (``load_scene``).
        ssaa: samples per pixel axis, one of ``SSAA_FACTORS``.

    Returns:
        The planar ``GBuffer`` at ``ssaa`` times the camera resolution.
    """
    _check_ssaa(ssaa)
    return rasterize(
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
        shadow_lights=scene.lights if scene.cast_shadows else None,
    )


def placeholder_gbuffer(scene: Scene, ssaa: int = 1) -> GBuffer:
    """A G-buffer of the layout ``scene_gbuffer(scene, ssaa)`` has (the same planes and
    maps, shapes and dtypes) without rendering it: its values stand in (unit vectors,
    every pixel covered), for planning and compiling a program before the data exist
    (``scene`` may be ``load_scene(..., bake=False)``'s).

    Arguments:
        scene: a ``Scene``.
        ssaa: samples per pixel axis, one of ``SSAA_FACTORS``.

    Returns:
        The planar ``GBuffer``; which optional planes it has follows the scene's maps as
        the G-buffer pass's do (``wetness``, ``tangent_map``, ``drying``, ``skin``,
        ``visibility`` with cast shadows).
    """
    _check_ssaa(ssaa)
    h, w = scene.camera.height * ssaa, scene.camera.width * ssaa

    def plane(c: int):
        shape = (c, h, w) if c else (h, w)
        return to_device(np.full(shape, 0.5 if c else 1.0, np.float32))

    return GBuffer(
        normal=plane(3),
        tangent=plane(3),
        view=plane(3),
        albedo=plane(3),
        mask=to_device(np.ones((h, w), bool)),
        wetness=None if scene.wetness_map is None else plane(0),
        tangent_map=None if scene.tangent_map is None else plane(3),
        drying=None if scene.drying_map is None else plane(0),
        skin=None if scene.skin is None else plane(3),
        visibility=(
            to_device(np.ones((len(scene.lights), h, w), np.float32))
            if scene.cast_shadows and scene.lights
            else None
        ),
    )


def downsample(img: np.ndarray, ssaa: int) -> np.ndarray:
    """Box filter ``(3, s h, s w) -> (3, h, w)``: the mean of each pixel's ``s x s`` samples."""
    if ssaa == 1:
        return np.asarray(img)
    c, H, W = img.shape
    return np.asarray(img).reshape(c, H // ssaa, ssaa, W // ssaa, ssaa).mean(axis=(2, 4))


def shade_with(backend: str, gb: GBuffer, fur, lights, fu, drying: bool) -> np.ndarray:
    """Shade a G-buffer on ``backend`` ("jax" or "gl"): ``(3, h, w)`` linear float32."""
    if backend == "jax":
        return np.asarray(shade(gb, fur, lights, fu=fu, drying=drying))
    if backend == "gl":
        return shade_gl(gb, fur, lights, fu=fu, drying=drying)
    raise ValueError(f"backend = {backend!r}; expected 'jax' or 'gl'")


def shade_gbuffer(gb: GBuffer, scene: Scene, backend: str, fu: float, drying: bool) -> np.ndarray:
    return shade_with(backend, gb, scene.fur, scene.lights, fu, drying)


def render_scene(
    scene: Scene, backend: str = "jax", fu: float | None = None, drying: bool = False, ssaa: int = 1
) -> np.ndarray:
    """A scene rendered on either backend, supersampled and box-filtered.

    Arguments:
        scene: a ``Scene``.
        backend: ``"jax"`` (shade the read-back G-buffer) or ``"gl"`` (the realtime GLSL
            renderer).
        fu: global wetness in [0, 1] (default: the scene's).
        drying: drive the drying map instead of the wetness map.
        ssaa: samples per pixel axis, one of ``SSAA_FACTORS``.

    Returns:
        The linear float32 ``(3, h, w)`` image.
    """
    gb = scene_gbuffer(scene, ssaa)
    return downsample(
        shade_gbuffer(gb, scene, backend, scene.fu if fu is None else fu, drying), ssaa
    ).astype(np.float32)


def parity(scene: Scene, fu: float | None = None, drying: bool = False, ssaa: int = 1) -> dict:
    """The realtime GLSL renderer against JAX shading its read-back G-buffer.

    Compared over the covered samples, before the SSAA resolve (the same box filter on
    both sides).

    Arguments:
        scene: a ``Scene``.
        fu: global wetness in [0, 1] (default: the scene's).
        drying: drive the drying map.
        ssaa: samples per pixel axis.

    Returns:
        ``{"max_abs_error", "mean_abs_error", "frac_over_1e-4"}``.
    """
    _check_ssaa(ssaa)
    fu = scene.fu if fu is None else fu
    with RealtimeRenderer(dataclasses.replace(scene, fu=fu), ssaa=ssaa, drying=drying) as r:
        r.draw()
        b = r.read_samples().astype(np.float64)
        gb = r.gpass.read()
    a = shade_gbuffer(gb, scene, "jax", fu, drying).astype(np.float64)
    m = np.asarray(gb.mask)
    if not m.any():
        raise ValueError(f"{scene.name}: the camera sees no part of the mesh; nothing to compare")
    d = np.abs(a - b)[:, m]
    return {
        "max_abs_error": float(d.max()),
        "mean_abs_error": float(d.mean()),
        "frac_over_1e-4": float((d > 1e-4).mean()),
    }
