"""Cast shadows from shadow maps: the twin of ``shaders/shadow.glsl`` (docs/model.md).

The body shadows its own fur: a crease under the head, the belly between the legs. The
G-buffer pass renders the mesh's depth as seen from each directional light (an
orthographic view of its bounding sphere, ``light_view_proj``) into one atlas of
``SHADOW_MAP_SIZE``-square slots, and looks each pixel's surface point up in it
(``cast_shadow``): a percentage-closer filter, the mean of 3 x 3 bilinear depth tests one
texel apart (``shadow_filter``: 16 texels, each tested once), gives the share of the light
that passes, ``lit`` in [0, 1]. The point is moved off
the surface along its normal first (``SHADOW_OFFSET_TEXELS`` texels) and each test has a
depth bias (``SHADOW_DEPTH_BIAS``), so that a surface does not shadow itself.

The side of the body turned away from a light is the surface shadow's (``f_surface``,
3.6): there the cast shadow must not darken again. So the visibility is
``V = 1 - facing (1 - lit)`` with ``facing = clamp(N.L / SHADOW_FACING, 0, 1)``: the cast
shadow counts in full where the surface faces the light by more than ``SHADOW_FACING``,
not at all where it faces away, linearly between.

These functions take the atlas as it was rendered (GL's row order: row 0 at the bottom)
and compute what the shader computes, in the inputs' dtype; they serve tests and
reference checks. The renderer computes the visibility in GL and hands it to ``shade`` as
``GBuffer.visibility``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# Lights the GL passes shadow: their visibilities share one RGBA target of the G-buffer
# pass (and one texture of the shading pass); the JAX shading takes any number.
MAX_SHADOW_LIGHTS = 4
SHADOW_MAP_SIZE = 1024  # texels per side of one light's slot in the atlas
SHADOW_FACING = 0.1  # N.L from which a cast shadow counts in full (0 at N.L <= 0)
SHADOW_OFFSET_TEXELS = 1.5  # the normal offset of the looked-up point, in texels
SHADOW_NEAR, SHADOW_FAR = 0.5, 3.5  # the depth range, in bounding radii from the light's eye
SHADOW_EYE = 2.0  # the light's eye: this many bounding radii from the centre toward it
# the slot's margin, a share of the bounding radius: 1 % is 5 texels of a 1024 slot, more
# than the normal offset (1.5) and the filter's reach (2) together
SHADOW_MARGIN = 0.01
# the depth bias of one test: 2 texels' worth of depth (window depth spans the range)
SHADOW_DEPTH_BIAS = 2 * (2.0 / SHADOW_MAP_SIZE) / (SHADOW_FAR - SHADOW_NEAR)


def bounding_sphere(positions) -> tuple[np.ndarray, float]:
    """Centre (of the bounding box) and radius of a mesh's vertices, float64, the radius
    grown by ``SHADOW_MARGIN``: a surface point moved by the normal offset, and the 4 x 4
    texels the filter reads around it, stay inside the light's slot."""
    p = np.asarray(positions, np.float64)
    c = (p.min(0) + p.max(0)) / 2
    r = float(np.sqrt(((p - c) ** 2).sum(1).max()))
    return c, max(r, 1e-12) * (1 + SHADOW_MARGIN)


def light_view_proj(center, radius: float, direction) -> np.ndarray:
    """The ``(4, 4)`` float64 orthographic view-projection of a directional light toward
    ``direction``: looking along ``-direction`` at the sphere ``(center, radius)``, which
    fills the slot (x, y in [-radius, radius]) and the depth range."""
    L = np.asarray(direction, np.float64)
    L = L / np.linalg.norm(L)
    up = np.array([0.0, 1.0, 0.0]) if abs(L[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, L)
    x /= np.linalg.norm(x)
    y = np.cross(L, x)
    eye = np.asarray(center, np.float64) + SHADOW_EYE * radius * L
    view = np.eye(4)
    view[:3, :3] = np.stack([x, y, L])  # the camera looks down its -z: toward -L
    view[:3, 3] = -view[:3, :3] @ eye
    n, f = SHADOW_NEAR * radius, SHADOW_FAR * radius
    proj = np.diag([1 / radius, 1 / radius, -2 / (f - n), 1.0])
    proj[2, 3] = -(f + n) / (f - n)
    return proj @ view


def shadow_frames(positions, directions) -> tuple[np.ndarray, float]:
    """The lights' view-projections ``(n, 4, 4)`` and the normal offset (a world length)
    for a mesh's vertex positions and the lights' directions."""
    c, r = bounding_sphere(positions)
    m = np.stack([light_view_proj(c, r, d) for d in directions]) if len(directions) else None
    return (np.zeros((0, 4, 4)) if m is None else m), SHADOW_OFFSET_TEXELS * 2 * r / SHADOW_MAP_SIZE


def shadow_texel(x, y, slot, ref, *, atlas):
    """1 where the depth stored at texel ``(x, y)`` of light ``slot`` is not in front of
    ``ref`` (less the bias), else 0; coordinates clamped to the slot (its margin,
    ``SHADOW_MARGIN``, keeps every surface point's texels inside)."""
    S = SHADOW_MAP_SIZE
    d = atlas[jnp.clip(y, 0, S - 1), jnp.clip(x, 0, S - 1) + slot * S]
    return jnp.where(ref <= d + SHADOW_DEPTH_BIAS, 1.0, 0.0).astype(atlas.dtype)


def shadow_filter(st, slot, ref, *, atlas):
    """The percentage-closer filter at texel coordinates ``st`` ``(2, ...)`` (texel ``k``'s
    centre at ``k + 1/2``): the mean of 3 x 3 bilinear depth tests one texel apart, as the
    separable filter of the 4 x 4 texels around ``st`` with weights ``(1 - f, 1, 1, f) / 3``
    along each axis (each texel tested once)."""
    g = (st[0] - 0.5, st[1] - 0.5)
    bx, by = jnp.floor(g[0]), jnp.floor(g[1])
    fx, fy = g[0] - bx, g[1] - by
    x, y = bx.astype(jnp.int32) - 1, by.astype(jnp.int32) - 1
    wx = (1 - fx, 1.0, 1.0, fx)
    wy = (1 - fy, 1.0, 1.0, fy)
    lit = 0.0
    for j in range(4):
        row = 0.0
        for k in range(4):
            row = row + wx[k] * shadow_texel(x + k, y + j, slot, ref, atlas=atlas)
        lit = lit + wy[j] * row
    return lit / 9


def cast_shadow(P, N, i, *, atlas, view_proj, L, offset):
    """The visibility ``V`` of light ``i`` at surface points ``P`` ``(3, ...)`` with unit
    normals ``N``: ``view_proj`` ``(n, 4, 4)`` and unit directions ``L`` ``(n, 3)`` of
    the lights, ``offset`` the normal offset (``shadow_frames``)."""
    Li = L[i]
    NL = N[0] * Li[0] + N[1] * Li[1] + N[2] * Li[2]
    facing = jnp.clip(NL / SHADOW_FACING, 0.0, 1.0)
    Q = [P[k] + offset * N[k] for k in range(3)]
    m = view_proj[i]
    clip = [m[r, 0] * Q[0] + m[r, 1] * Q[1] + m[r, 2] * Q[2] + m[r, 3] for r in range(3)]
    S = SHADOW_MAP_SIZE
    s, t = (clip[0] * 0.5 + 0.5) * S, (clip[1] * 0.5 + 0.5) * S  # orthographic: w = 1
    ref = clip[2] * 0.5 + 0.5
    lit = shadow_filter((s, t), i, ref, atlas=atlas)
    return jnp.where(facing > 0, 1 - facing * (1 - lit), jnp.ones_like(lit))
