"""The per-pixel inputs of the model: the G-buffer and the lights.

Layout is planar: vectors ``(3, h, w)``, scalars ``(h, w)``. A prototype measured the same
jitted shading 3.2x faster planar than ``(h, w, 3)`` at 1024^2: XLA vectorises across
pixels. All vectors are in one (world) frame and point away from the surface.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._concrete import as_float, concrete

# The G-buffer's float planes, in field order (the C kernel takes them in this order; the
# fit's split names its roots by them); the mask is the one bool plane.
FLOAT_PLANES = (
    "normal",
    "tangent",
    "view",
    "albedo",
    "skin",
    "tangent_map",
    "wetness",
    "drying",
    "visibility",
)


def _check(name: str, x, shape: tuple[int, ...]) -> None:
    if x is None:
        return
    if tuple(x.shape) != shape:
        raise ValueError(f"GBuffer.{name} has shape {tuple(x.shape)}; expected {shape}")


class GBuffer(eqx.Module):
    """Per-pixel geometry and textures: what ``shade`` reads of a scene.

    Arguments
    ---------
    normal, tangent, view
        ``(3, h, w)`` surface normal, mesh/comb hair tangent, direction to the eye.
        Normalised by the shader (zero vectors fall back, see ``tangents.hair_frame``).
    albedo
        ``(3, h, w)`` linear RGB of the fur texture.
    mask
        ``(h, w)`` bool, covered pixels; others shade to 0. Optional.
    wetness
        ``(h, w)`` wetness-map value in [0, 1] (the 8-bit value / 255, SPEC 5.2). Optional.
    skin
        ``(3, h, w)`` skin colour; defaults to ``albedo`` (SPEC 3).
    tangent_map
        ``(3, h, w)`` dynamic tangent map texel in [0, 1] (SPEC 4), same frame as the other
        vectors; falls back to ``tangent`` where it decodes to ~zero. Optional.
    drying
        ``(h, w)`` drying-map value in [0, 1]; defaults to ``1 - wetness``.
    visibility
        ``(n, h, w)`` cast-shadow visibility of each of the ``n`` lights in [0, 1]: the
        share of light ``i`` that reaches the surface under the pixel past the rest of the
        mesh (1 = unshadowed; docs/model.md, "Cast shadows"). ``shade`` multiplies light
        ``i``'s term of (3.19) by it. Optional: without it nothing is shadowed by the body
        (the thesis' model). The G-buffer pass makes it from shadow maps
        (``rasterize(..., lights=...)``).

    All arrays share one float dtype (the dtype ``shade`` computes in) and one ``h w``.
    """

    normal: Float[Array, "3 h w"]
    tangent: Float[Array, "3 h w"]
    view: Float[Array, "3 h w"]
    albedo: Float[Array, "3 h w"]
    mask: Bool[Array, "h w"] | None = None
    wetness: Float[Array, "h w"] | None = None
    skin: Float[Array, "3 h w"] | None = None
    tangent_map: Float[Array, "3 h w"] | None = None
    drying: Float[Array, "h w"] | None = None
    visibility: Float[Array, "n h w"] | None = None

    def __check_init__(self):
        n = self.normal
        if n.ndim != 3 or n.shape[0] != 3:
            raise ValueError(
                f"GBuffer.normal has shape {tuple(n.shape)}; expected (3, h, w) (planar)"
            )
        hw = tuple(n.shape[1:])
        for name in ("tangent", "view", "albedo", "skin", "tangent_map"):
            _check(name, getattr(self, name), (3, *hw))
        for name in ("mask", "wetness", "drying"):
            _check(name, getattr(self, name), hw)
        vis = self.visibility
        if vis is not None and (vis.ndim != 3 or tuple(vis.shape[1:]) != hw):
            raise ValueError(
                f"GBuffer.visibility has shape {tuple(vis.shape)}; expected (n_lights, {hw[0]}, "
                f"{hw[1]})"
            )
        for name in FLOAT_PLANES:
            x = getattr(self, name)
            if x is not None and not jnp.issubdtype(x.dtype, jnp.floating):
                raise ValueError(f"GBuffer.{name} has dtype {x.dtype}; expected a floating dtype")
        if self.mask is not None and self.mask.dtype != jnp.bool_:
            raise ValueError(f"GBuffer.mask has dtype {self.mask.dtype}; expected bool")
        for name in ("wetness", "drying", "visibility"):
            v = concrete(getattr(self, name))
            if v is not None and not ((v >= 0) & (v <= 1)).all():
                bad = v[~((v >= 0) & (v <= 1))].flat[0]
                what = (
                    "values must lie in [0, 1] (1 = unshadowed)"
                    if name == "visibility"
                    else "map values must lie in [0, 1] (8-bit value / 255)"
                )
                raise ValueError(f"GBuffer.{name} holds {bad:g}; {what}")

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.normal.shape[1:])

    @property
    def dtype(self):
        return self.normal.dtype

    def astype(self, dtype) -> GBuffer:
        def cast(x):
            return None if x is None or x.dtype == jnp.bool_ else x.astype(dtype)

        return GBuffer(
            cast(self.normal),
            cast(self.tangent),
            cast(self.view),
            cast(self.albedo),
            self.mask,
            cast(self.wetness),
            cast(self.skin),
            cast(self.tangent_map),
            cast(self.drying),
            cast(self.visibility),
        )


def check_visibility(gbuffer: GBuffer, n_lights: int, where: str) -> None:
    """A ValueError unless ``gbuffer.visibility`` (if any) has one plane a light."""
    vis = gbuffer.visibility
    if vis is not None and vis.shape[0] != n_lights:
        raise ValueError(
            f"{where}: GBuffer.visibility has {vis.shape[0]} planes for {n_lights} lights "
            "(one cast-shadow plane a light, in the lights' order)"
        )


class Light(eqx.Module):
    """A directional light.

    Arguments
    ---------
    direction
        ``(3,)`` direction toward the light (any non-zero length: normalised when shading).
    color
        ``(3,)`` linear RGB intensity ``I`` of (3.17-3.18); default white 1.
    """

    direction: Float[Array, "3"] = eqx.field(converter=as_float)
    color: Float[Array, "3"] = eqx.field(default=(1.0, 1.0, 1.0), converter=as_float)

    def __check_init__(self):
        for name in ("direction", "color"):
            x = getattr(self, name)
            if x.shape != (3,):
                raise ValueError(f"Light.{name} has shape {tuple(x.shape)}; expected (3,)")
        d, c = concrete(self.direction), concrete(self.color)
        if d is not None and (not np.isfinite(d).all() or np.linalg.norm(d) == 0):
            raise ValueError(f"Light.direction = {d.tolist()}; expected a finite non-zero vector")
        if c is not None and (not np.isfinite(c).all() or (c < 0).any()):
            raise ValueError(f"Light.color = {c.tolist()}; expected finite values >= 0")
