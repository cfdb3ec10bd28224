"""Wetness and drying maps (thesis 3.2.2, Table 3.1; SPEC 5.2 rev. 2; docs/model.md R24, R25).

Table 3.1 and the floor below are shared with ``shaders/wetness.glsl``, which gets them as
generated ``#define``s (``jaxfur/gl/_program.py``).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

# Table 3.1: map value (0..255) <-> wetness level w.
TABLE_3_1_MAP_VALUES = (0.0, 100.0, 150.0, 200.0, 255.0)
TABLE_3_1_LEVELS = (1.00, 0.75, 0.50, 0.25, 0.00)
# Floor on w(m) in the division of SPEC 5.2 ("max(1 - onset(m), eps)").
WETNESS_FLOOR = 1e-6


def wetness_level(m: Float[Array, "*hw"]) -> Float[Array, "*hw"]:
    """``w(m)`` of Table 3.1, piecewise linear between its five rows.

    Arguments
    ---------
    m
        The map value in [0, 1] (the 8-bit value / 255).

    Returns
    -------
    The wetness level ``w = 1 - onset(m)``, written as a sum of clipped ramps (elementwise,
    so it fuses with the shading kernel; ``jnp.interp`` would be a search and a gather).
    """
    xs, ys = TABLE_3_1_MAP_VALUES, TABLE_3_1_LEVELS
    m255 = 255 * m
    w = jnp.full_like(m, ys[0])
    for i in range(len(xs) - 1):
        w = w + (ys[i + 1] - ys[i]) * jnp.clip((m255 - xs[i]) / (xs[i + 1] - xs[i]), 0, 1)
    return w


def map_wetness(fu: Float[Array, "*#hw"], m: Float[Array, "*hw"]) -> Float[Array, "*hw"]:
    """SPEC 5.2's local wetness for one map: ``clamp(1 - (1 - fu) / max(w(m), eps), 0, 1)``.

    Arguments
    ---------
    fu
        The global wetness in [0, 1].
    m
        The map value in [0, 1]; ``w(m) = 1 - onset(m)`` of Table 3.1.

    Returns
    -------
    The local wetness: black follows ``fu`` from the start, white is wet only at ``fu = 1``.
    """
    return jnp.clip(1 - (1 - fu) / jnp.maximum(wetness_level(m), WETNESS_FLOOR), 0, 1)


def local_wetness(
    fu: Float[Array, ""],
    wetness_map: Float[Array, "*hw"] | None = None,
    drying_map: Float[Array, "*hw"] | None = None,
    *,
    drying: bool = False,
) -> Float[Array, "*hw"]:
    """Per-pixel wetness from the global wetness ``fu`` (SPEC 5.2).

    Arguments
    ---------
    fu
        The global wetness in [0, 1].
    wetness_map, drying_map
        Map values in [0, 1], or ``None``.
    drying
        The animal is drying (``fu`` falls from 1 to 0): the drying map is read instead of
        the wetness map, by default the inverted wetness map (``m -> 255 - m``; done here,
        as in ``wetness.glsl``).

    Returns
    -------
    ``map_wetness(fu, m)`` of the map in use: a region of map value ``m`` starts to get wet
    when ``fu`` reaches ``onset(m) = 1 - w(m)`` and is fully wet at ``fu = 1``. While drying,
    the drying map is read exactly like a wetness map (SPEC 5.2 rev. 2): with the inverted
    default, the regions that got wet first (dark in the wetness map, white in the drying
    map) are the first to be dry again. Without a map, ``fu`` everywhere.
    """
    if drying:
        if drying_map is None and wetness_map is not None:
            drying_map = 1 - wetness_map  # the default drying map
        if drying_map is None:
            return fu
        return map_wetness(fu, drying_map)
    if wetness_map is None:
        return fu
    return map_wetness(fu, wetness_map)


def local_params(f, params, fu, wetness_map=None, drying_map=None):
    """The parameters each pixel is shaded with, and its wetness: ``(P, fu_local)``.

    ``params`` itself for a ``FurParams``; for a ``WetDry`` (``f.wet_dry``) the wetness
    function (3.20) at ``fu``, or at the local wetness of SPEC 5.2 when ``f.local_wetness``
    (the maps are read only where ``f`` says: ``f.wetness_map``, ``f.drying_map``).
    ``f`` is the program's ``Features``; ``fu`` is returned as given without a WetDry.
    """
    if not f.wet_dry:
        return params, fu
    if f.local_wetness:
        fu = local_wetness(
            fu,
            wetness_map if f.wetness_map else None,
            drying_map if f.drying_map else None,
            drying=f.drying,
        )  # SPEC 5.2
    return params.interpolate(fu), fu  # (3.20)
