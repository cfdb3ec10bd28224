"""Analytic test scenes: a sphere or a flat patch seen by a pinhole camera.

The default scene of the main job and the workhorse of the tests until meshes arrive.
Geometry is computed in float64 NumPy (exact ray-sphere / ray-plane hits) and returned in
the requested dtype.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..model._gbuffer import GBuffer, Light
from ..model._presets import PRESET_ALBEDO
from ..model._tangents import COMB_MIN_LENGTH, DEFAULT_LIFT
from ._camera import Camera

# (direction toward the light, linear RGB colour); Light objects are made per call, so
# importing the package creates no arrays.
_DEFAULT_LIGHTS = (
    ((-0.5, 0.6, 0.8), (1.0, 0.96, 0.9)),  # key, upper left front
    ((0.9, 0.1, -0.45), (0.35, 0.38, 0.45)),  # rim, from behind right
)


def default_lights() -> tuple[Light, ...]:
    """The analytic scenes' two lights: a warm key from the upper left front and a cool rim
    from behind right.

    Arguments
    ---------
    None.

    Returns
    -------
    tuple of two ``Light``
        Made per call (importing creates no arrays).
    """
    return tuple(Light(direction=d, color=c) for d, c in _DEFAULT_LIGHTS)


class AnalyticScene(NamedTuple):
    """A G-buffer made in closed form (sphere, plane...) and its lights, for tests and
    benchmarks that need no rasteriser.

    Arguments
    ---------
    gbuffer
        The ``GBuffer``.
    lights
        The ``Light`` tuple to shade it with.
    """

    gbuffer: GBuffer
    lights: tuple[Light, ...]


def _unit(v):
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"expected a finite non-zero vector, got {v.tolist()}")
    return v / n


def _comb(normal: np.ndarray, comb, lift: float) -> np.ndarray:
    """``model.comb_tangent``'s rule in float64 NumPy: ``normalize(c - (c.N) N + lift N)``,
    ``T = N`` where the projection is shorter than ``COMB_MIN_LENGTH`` (docs/model.md R20)."""
    c = np.asarray(comb, np.float64)[:, None, None]
    t = c - (c * normal).sum(0, keepdims=True) * normal
    n = np.linalg.norm(t, axis=0, keepdims=True)
    t = np.where(n > COMB_MIN_LENGTH, t / np.maximum(n, COMB_MIN_LENGTH), normal)
    t = t + lift * normal
    return t / np.linalg.norm(t, axis=0, keepdims=True)


def analytic_scene(
    shape: Literal["sphere", "patch"] = "sphere",
    width: int = 256,
    height: int | None = None,
    *,
    albedo=PRESET_ALBEDO["brown_dachshund"],
    comb=(0.0, -1.0, 0.0),
    lift: float = DEFAULT_LIFT,
    wetness: Literal["height"] | None = None,
    tangent_map: bool = False,
    lights=None,
    eye=None,
    fov_y: float = 30.0,
    dtype=jnp.float32,
) -> AnalyticScene:
    """A G-buffer of a unit sphere (or the square ``[-1, 1]^2`` of the plane ``z = 0``).

    - ``comb``: combing direction, projected on the tangent plane and lifted by ``lift``
      along the normal (the tangent field without a tangent map, SPEC 4).
    - ``wetness="height"``: a wetness map dark at the top (wets first, as in rain).
    - ``tangent_map=True``: also an 8-bit-quantised dynamic tangent map (a swirl around
      the combing field), so the decode path of SPEC 4 is exercised.

    Arguments:
        shape: ``"sphere"`` or ``"patch"``.
        width, height: image size (height defaults to width).
        albedo: linear RGB of the fur.
        comb, lift: the combing direction and the lift of SPEC 4.
        wetness: ``"height"`` or None.
        tangent_map: add a quantised dynamic tangent map.
        lights: the lights (default: ``default_lights()``).
        eye, fov_y: the pinhole camera (looking at the origin).
        dtype: float dtype of the G-buffer.

    Returns:
        ``AnalyticScene(gbuffer, lights)``; geometry exact in float64, then cast.
    """
    height = width if height is None else height
    if width < 1 or height < 1:
        raise ValueError(f"image size {width}x{height}; expected positive integers")
    if shape == "sphere":
        eye = (0.0, 0.0, 4.0) if eye is None else eye
    elif shape == "patch":
        eye = (0.0, -2.4, 2.4) if eye is None else eye
    else:
        raise ValueError(f"shape = {shape!r}; expected 'sphere' or 'patch'")
    o = np.asarray(eye, np.float64)
    up = (0.0, 1.0, 0.0) if shape == "sphere" else (0.0, 0.0, 1.0)
    d = Camera(tuple(float(x) for x in o), (0.0, 0.0, 0.0), up, fov_y, width, height).rays()
    if shape == "sphere":
        b = np.einsum("i,ihw->hw", o, d)
        disc = b * b - (o @ o - 1)
        mask = disc > 0
        t = -b - np.sqrt(np.maximum(disc, 0))
        P = o[:, None, None] + t * d
        normal = np.where(mask, P, np.array([0.0, 0.0, 1.0])[:, None, None])
        height01 = (1 - P[1]) / 2
    else:
        t = -o[2] / np.where(np.abs(d[2]) > 1e-12, d[2], 1e-12)
        P = o[:, None, None] + t * d
        mask = (t > 0) & (np.abs(P[0]) <= 1) & (np.abs(P[1]) <= 1)
        normal = np.broadcast_to(np.array([0.0, 0.0, 1.0])[:, None, None], d.shape).copy()
        height01 = (1 - P[1]) / 2
    normal = normal / np.linalg.norm(normal, axis=0, keepdims=True)
    view = np.where(mask, -d, normal)
    tangent = _comb(normal, _unit(comb), lift)
    alb = np.broadcast_to(np.asarray(albedo, np.float64)[:, None, None], d.shape)
    fields = dict(mask=jnp.asarray(mask))
    if wetness == "height":
        fields["wetness"] = jnp.asarray(np.clip(np.where(mask, height01, 1.0), 0, 1), dtype)
    elif wetness is not None:
        raise ValueError(f"wetness = {wetness!r}; expected 'height' or None")
    if tangent_map:
        swirl = np.cross(normal, tangent, axis=0)
        ang = 0.6 * np.sin(6 * np.arctan2(P[1], P[0]))
        tm = np.cos(ang) * tangent + np.sin(ang) * swirl
        fields["tangent_map"] = jnp.asarray(np.round((tm + 1) / 2 * 255) / 255, dtype)
    gb = GBuffer(
        normal=jnp.asarray(normal, dtype),
        tangent=jnp.asarray(tangent, dtype),
        view=jnp.asarray(view, dtype),
        albedo=jnp.asarray(alb, dtype),
        **fields,
    )
    return AnalyticScene(gb, default_lights() if lights is None else tuple(lights))
