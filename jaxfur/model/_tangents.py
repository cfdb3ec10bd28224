"""Hair tangents (SPEC 4): the dynamic tangent map, combing, and the unit shading frame.

The constants here are shared with the GLSL twin (``shaders/tangents.glsl``), which gets
them as generated ``#define``s (``jaxfur/gl/_program.py``); the analytic scenes' NumPy
geometry uses the same ones.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._safe import Vec3, dot, normalize

# A decoded tangent-map texel shorter than this counts as "no direction" (SPEC 4: "(near)
# zero"; docs/model.md R18). 8-bit maps quantise each component to 2/255 ~ 0.008, so a
# mid-grey texel such as (128, 128, 128) decodes to length 0.007: noise, not a direction.
# 0.02 is ~2.5 steps.
TANGENT_MAP_MIN_LENGTH = 0.02
# A combing direction whose projection on the tangent plane is shorter than this is
# parallel to N: the hair stands up, T = N (docs/model.md R20).
COMB_MIN_LENGTH = 1e-3
# How far hairs stand off the skin when a scene does not say (SPEC 4's lift, along N).
DEFAULT_LIFT = 0.15


def _vec(a) -> Vec3:
    return (a[0], a[1], a[2])


def decode_tangent_map(
    rgb: Float[Array, "3 *hw"],  # noqa: F821 (a jaxtyping shape, not a name)
    fallback: Float[Array, "3 *hw"],  # noqa: F821
    *,
    min_length: float = TANGENT_MAP_MIN_LENGTH,
) -> Float[Array, "3 *hw"]:  # noqa: F821
    """The dynamic tangent map's hair direction (thesis 3.1.4, SPEC 4).

    Arguments
    ---------
    rgb
        The texel in [0, 1] (the 8-bit value / 255), R = X, G = Y, B = Z of the same frame
        as the G-buffer vectors.
    fallback
        The mesh tangent, used where the decoded vector is shorter than ``min_length``.

    Returns
    -------
    ``T = normalize(2 rgb - 1)``, or ``fallback`` where the texel decodes to ~zero; unit
    wherever the fallback is.
    """
    v = tuple(2 * rgb[i] - 1 for i in range(3))
    return jnp.stack(normalize(v, _vec(fallback), min_length=min_length))


def comb_tangent(
    normal: Float[Array, "3 *hw"],  # noqa: F821
    comb: Float[Array, "3"],
    lift: float = 0.0,
) -> Float[Array, "3 *hw"]:  # noqa: F821
    """A combing direction projected on the tangent plane, lifted by ``lift`` along ``N``.

    Arguments
    ---------
    normal
        Unit surface normals.
    comb
        The combing direction ``(3,)``, one for all pixels.
    lift
        SPEC 4's ``lift >= 0`` (0 = hair lying flat).

    Returns
    -------
    ``T = normalize(c - (c.N) N + lift N)``. Where the projection is shorter than
    ``COMB_MIN_LENGTH`` (``c`` parallel to ``N``) the tangent is ``N`` itself: hair
    standing up (docs/model.md R20).
    """
    N = _vec(normal)
    c = tuple(jnp.asarray(comb[i], normal.dtype) for i in range(3))
    cn = dot(c, N)
    t = tuple(c[i] - cn * N[i] for i in range(3))
    t = normalize(t, N, min_length=COMB_MIN_LENGTH)
    return jnp.stack(normalize(tuple(t[i] + lift * N[i] for i in range(3)), N))


def specular_tangent(T: Vec3, N: Vec3, shift) -> Vec3:
    """The tangent the specular lobe sees: ``T`` tilted toward ``N``, ``normalize(T +
    shift N)`` (docs/model.md R30; the reflecting cuticle is tilted, so the highlight moves
    along the hair). ``T`` itself where the sum vanishes (``T = -shift N``).

    Arguments
    ---------
    T, N
        Unit tangent and normal (component tuples).
    shift
        The tilt, in [-1, 1] (0: ``T``).

    Returns
    -------
    The unit tangent ``T_s`` (a component tuple).
    """
    return normalize(tuple(T[i] + shift * N[i] for i in range(3)), T)


_Z = (0.0, 0.0, 1.0)


def hair_frame(normal, tangent, view, tangent_map=None) -> tuple[Vec3, Vec3, Vec3]:
    """Unit ``N, T, E`` from (possibly unnormalised) G-buffer vectors.

    Arguments
    ---------
    normal, tangent, view
        ``(3, ...)`` G-buffer planes.
    tangent_map
        ``(3, ...)`` dynamic tangent map texels in [0, 1], or ``None``; decoded by
        ``decode_tangent_map`` with ``tangent`` as its fallback.

    Returns
    -------
    ``(N, T, E)`` as tuples of components. Fallbacks keep every pixel finite: a zero normal
    becomes +Z, a zero view vector becomes ``N``, a zero tangent becomes ``N`` (after the
    tangent map has fallen back to the mesh tangent, SPEC 4; docs/model.md R19).
    """
    dt = normal.dtype
    N = normalize(_vec(normal), tuple(jnp.asarray(z, dt) for z in _Z))
    E = normalize(_vec(view), N)
    T = _vec(tangent)
    if tangent_map is not None:
        T = _vec(decode_tangent_map(tangent_map, jnp.stack(T)))
    T = normalize(T, N)
    return N, T, E
