"""Wetness and drying maps (thesis 3.2.2, Table 3.1; SPEC 5.2)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

# Table 3.1: map value (0..255) <-> wetness level w.
_MAP_VALUES = (0.0, 100.0, 150.0, 200.0, 255.0)
_LEVELS = (1.00, 0.75, 0.50, 0.25, 0.00)
# Floor on w(m) in the division of SPEC 5.2 ("max(1 - onset(m), eps)").
_W_FLOOR = 1e-6


def wetness_level(m: Float[Array, "*hw"]) -> Float[Array, "*hw"]:
    """``w(m)`` of Table 3.1, piecewise linear; ``m`` is the map value in [0, 1] (= /255).

    Written as a sum of clipped ramps (elementwise, so it fuses with the shading kernel;
    ``jnp.interp`` would be a search and a gather).
    """
    m255 = 255 * m
    w = jnp.full_like(m, _LEVELS[0])
    for (x0, x1), (y0, y1) in zip(zip(_MAP_VALUES, _MAP_VALUES[1:]), zip(_LEVELS, _LEVELS[1:])):
        w = w + (y1 - y0) * jnp.clip((m255 - x0) / (x1 - x0), 0, 1)
    return w


def _ramp(progress, m):
    # clamp(1 - (1 - progress) / max(1 - onset(m), eps), 0, 1) with 1 - onset = w(m)
    return jnp.clip(1 - (1 - progress) / jnp.maximum(wetness_level(m), _W_FLOOR), 0, 1)


def local_wetness(
    fu: Float[Array, ""],
    wetness_map: Float[Array, "*hw"] | None = None,
    drying_map: Float[Array, "*hw"] | None = None,
    drying: bool = False,
) -> Float[Array, "*hw"]:
    """Per-pixel wetness from the global wetness ``fu`` (SPEC 5.2).

    Wetting: a region of map value ``m`` starts to get wet when ``fu`` reaches
    ``onset(m) = 1 - w(m)`` and is fully wet at ``fu = 1``; black follows ``fu``, white is
    wet only at ``fu = 1``. Drying (``drying=True``): the drying progress ``d = 1 - fu``
    drives the drying map the same way, so regions dark in the drying map dry first. The
    drying map defaults to the inverted wetness map (``m -> 255 - m``), as in the thesis.
    Without any map the wetness is ``fu`` everywhere.
    """
    if drying:
        if drying_map is None and wetness_map is not None:
            drying_map = 1 - wetness_map
        if drying_map is None:
            return fu
        return 1 - _ramp(1 - fu, drying_map)
    if wetness_map is None:
        return fu
    return _ramp(fu, wetness_map)
