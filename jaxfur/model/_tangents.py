"""Hair tangents (SPEC 4): the dynamic tangent map, combing, and the unit shading frame."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._safe import Vec3, dot, normalize

# A decoded tangent-map texel shorter than this counts as "no direction" (SPEC 4: "(near)
# zero"). 8-bit maps quantise each component to 2/255 ~ 0.008, so a mid-grey texel such as
# (128, 128, 128) decodes to length 0.007: noise, not a direction. 0.02 is ~2.5 steps.
TANGENT_MAP_MIN_LENGTH = 0.02


def _vec(a) -> Vec3:
    return (a[0], a[1], a[2])


def decode_tangent_map(
    rgb: Float[Array, "3 *hw"],  # noqa: F821 (a jaxtyping shape, not a name)
    fallback: Float[Array, "3 *hw"],  # noqa: F821
    min_length: float = TANGENT_MAP_MIN_LENGTH,
) -> Float[Array, "3 *hw"]:  # noqa: F821
    """``T = normalize(2 rgb - 1)`` with R = X, G = Y, B = Z (thesis 3.1.4, SPEC 4).

    ``rgb`` is the texel in [0, 1] (the 8-bit value / 255), expressed in the same frame as
    the G-buffer vectors. Where the decoded vector is shorter than ``min_length`` the
    ``fallback`` (the mesh tangent) is used instead. Output vectors are unit length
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

    ``T = normalize(c - (c.N) N + lift N)``. Where ``c`` is parallel to ``N`` (the
    projection vanishes) the tangent is ``N`` itself: hair standing up.
    """
    N = _vec(normal)
    c = tuple(jnp.asarray(comb[i], normal.dtype) for i in range(3))
    cn = dot(c, N)
    t = tuple(c[i] - cn * N[i] for i in range(3))
    t = normalize(t, N, min_length=1e-3)
    return jnp.stack(normalize(tuple(t[i] + lift * N[i] for i in range(3)), N))


_Z = (0.0, 0.0, 1.0)


def hair_frame(normal, tangent, view, tangent_map=None) -> tuple[Vec3, Vec3, Vec3]:
    """Unit ``N, T, E`` from (possibly unnormalised) G-buffer vectors.

    Fallbacks keep every pixel finite: a zero normal becomes +Z, a zero view vector becomes
    ``N``, a zero tangent becomes ``N`` (after the tangent map has fallen back to the mesh
    tangent, SPEC 4).
    """
    dt = normal.dtype
    N = normalize(_vec(normal), tuple(jnp.asarray(z, dt) for z in _Z))
    E = normalize(_vec(view), N)
    T = _vec(tangent)
    if tangent_map is not None:
        T = normalize(
            tuple(2 * tangent_map[i] - 1 for i in range(3)), T, min_length=TANGENT_MAP_MIN_LENGTH
        )
    T = normalize(T, N)
    return N, T, E
