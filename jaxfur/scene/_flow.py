"""Procedural hair flow: unit directions in the tangent plane, per vertex, and their bake
into a dynamic tangent map (SPEC 4).

With body knowledge (``_dachshund.Dachshund.body``), the flow follows the skeleton's
combing direction: from the nose back over the head and neck, head to tail along the body
and down its sides, down the legs and the hanging ears, along the tail to its tip; the
whorls a dog has (on the chest between the front legs and on each flank behind the elbow)
are added at the body's landmarks; smooth noise makes it look groomed rather than drawn.

For a mesh without body knowledge, the documented fallback rule (``fallback_comb``):
comb toward the negative end of the mesh's longest horizontal axis and downward, projected
onto the tangent plane, plus the same noise.
"""

from __future__ import annotations

import numpy as np

from ._maps import value_noise

DOWN = np.array([0.0, -1.0, 0.0])
# name -> (radius, turns: + counter-clockwise about the outward normal, - clockwise,
# strength: the largest share of the flow the whorl takes). The flank whorls stay below
# half, so the flow there only swirls and keeps no singular point: a full whorl on the
# visible flank turned the sheen through every direction around its centre and read as a
# ring (a navel) in renders; the chest whorl, between the front legs, is a full one.
WHORLS = {
    "chest_whorl": (0.09, 1.0, 1.0),
    "flank_whorl_r": (0.12, 1.0, 0.4),
    "flank_whorl_l": (0.12, -1.0, 0.4),
}


def tangent_project(v: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit projections of directions onto the tangent planes.

    Where a direction is (near) parallel to the normal, an arbitrary tangent is used.

    Arguments
    ---------
    v, normals : (n, 3) arrays
        Directions and unit normals.

    Returns
    -------
    (n, 3) float64 array, unit, perpendicular to the normals
    """
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    t = v - (v * n).sum(1, keepdims=True) * n
    length = np.linalg.norm(t, axis=1)
    bad = length < 1e-6 * np.maximum(np.linalg.norm(v, axis=1), 1e-30)
    if bad.any():
        alt = np.where(np.abs(n[bad, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 0, 1.0]])
        t[bad] = np.cross(n[bad], alt)
        length[bad] = np.linalg.norm(t[bad], axis=1)
    t = t / length[:, None]
    t -= (t * n).sum(1, keepdims=True) * n  # one more pass against rounding
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def fallback_comb(points: np.ndarray) -> np.ndarray:
    """The combing rule for a mesh without body knowledge.

    Hair runs toward the negative end of the longest horizontal (x or z) axis of the
    bounding box and downward (y up): ``-e_long + 0.6 * (0, -1, 0)``, the same everywhere.
    With the head toward +x, as in the built-in frame, that is head to tail and down the
    sides and legs.

    Arguments
    ---------
    points : (n, 3) array

    Returns
    -------
    (n, 3) float64 array (not yet projected)
    """
    p = np.asarray(points, np.float64)
    ext = np.ptp(p, axis=0)
    axis = np.zeros(3)
    axis[0 if ext[0] >= ext[2] else 2] = 1.0
    return np.broadcast_to(-axis + 0.6 * DOWN, p.shape).copy()


def vector_noise(points: np.ndarray, scale: float, seed: int = 0) -> np.ndarray:
    """Smooth 3D vector noise, each component in about [-1, 1]."""
    return np.stack([2 * value_noise(points, scale, seed + 11 * k) - 1 for k in range(3)], -1)


def whorl(
    points: np.ndarray,
    normals: np.ndarray,
    centre: np.ndarray,
    radius: float,
    turns: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A whorl: hair spiralling out of a point, and how much it overrides the flow.

    Arguments
    ---------
    points, normals : (n, 3) arrays
    centre : (3,) array
        The whorl's centre on the surface.
    radius : float
        Its size: the weight is ``exp(-(d / radius)^2)``.
    turns : float
        Swirl: positive counter-clockwise about the outward normal, negative clockwise.

    Returns
    -------
    direction : (n, 3) float64 array
        Spiral direction (outward plus swirl), not projected.
    weight : (n,) float64 array in [0, 1]
    """
    r = np.asarray(points, np.float64) - np.asarray(centre, np.float64)
    d = np.linalg.norm(r, axis=1, keepdims=True)
    radial = r / np.maximum(d, 1e-12)
    swirl = np.cross(normals, radial) * np.sign(turns)
    direction = 0.55 * radial + abs(turns) * swirl
    return direction, np.exp(-((d[:, 0] / radius) ** 2))


def hair_flow(
    points: np.ndarray,
    normals: np.ndarray,
    body: dict | None = None,
    noise: float = 0.2,
    seed: int = 0,
) -> np.ndarray:
    """Per-point unit hair directions in the tangent plane.

    Arguments
    ---------
    points, normals : (n, 3) arrays
        Surface points and unit normals.
    body : dict, optional
        ``{"comb": (n, 3) skeleton combing directions, "landmarks": {name: (3,)}}``, as
        ``Dachshund.body`` gives them; whorls are placed at the landmarks named in
        ``WHORLS``. Without it: ``fallback_comb``.
    noise : float
        Strength of the smooth noise added before projecting (0: none).
    seed : int

    Returns
    -------
    (n, 3) float32 array: unit, perpendicular to the normals
    """
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    if body is not None and body.get("comb") is not None:
        base = np.asarray(body["comb"], np.float64)
        landmarks = body.get("landmarks", {})
    else:
        base, landmarks = fallback_comb(p), {}
    base = tangent_project(base, n)
    v = base + noise * (0.8 * vector_noise(p, 0.2, seed) + 0.2 * vector_noise(p, 0.06, seed + 1))
    for name, (radius, turns, strength) in WHORLS.items():
        if name in landmarks:
            direction, w = whorl(p, n, landmarks[name], radius, turns)
            w = strength * w
            v = v * (1 - w[:, None]) + tangent_project(direction, n) * w[:, None]
    t = tangent_project(v, n).astype(np.float32)
    # renormalise in float32 and remove the normal component left by rounding
    n32 = n.astype(np.float32)
    t -= (t * n32).sum(1, keepdims=True) * n32
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def encode_tangent_map(tangents: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """SPEC 4 encoding: ``rgb = (T + 1) / 2`` (R = X, G = Y, B = Z); invalid texels get
    mid-grey, which decodes to zero (the mesh tangent is used there).

    Arguments
    ---------
    tangents : (h, w, 3) array
        Unit tangents per texel.
    valid : (h, w) bool array, optional

    Returns
    -------
    (h, w, 3) float32 array in [0, 1]
    """
    rgb = (np.asarray(tangents, np.float64) + 1) / 2
    if valid is not None:
        rgb = np.where(np.asarray(valid)[..., None], rgb, 0.5)
    return np.clip(rgb, 0, 1).astype(np.float32)


def bake_tangent_map(
    flow: np.ndarray, normals: np.ndarray, faces: np.ndarray, raster
) -> np.ndarray:
    """Bake per-vertex hair flow into a dynamic tangent map.

    Flow and normals are interpolated barycentrically per texel, the flow projected onto
    the interpolated tangent plane and normalised, then encoded (``encode_tangent_map``).

    Arguments
    ---------
    flow, normals : (n, 3) arrays
        Per-vertex unit flow and normals.
    faces : (m, 3) integer array
    raster : AtlasRaster
        From ``_dachshund.atlas_raster`` (uses ``face``, ``bary`` and ``valid``).

    Returns
    -------
    (size, size, 3) float32 array in [0, 1]
    """
    f = np.asarray(faces, np.int64)
    valid = np.asarray(raster.valid)
    ii, jj = np.nonzero(valid)
    tri = f[np.asarray(raster.face)[ii, jj]]
    b = np.asarray(raster.bary, np.float64)[ii, jj][..., None]
    t = (np.asarray(flow, np.float64)[tri] * b).sum(1)
    nrm = (np.asarray(normals, np.float64)[tri] * b).sum(1)
    out = np.zeros(valid.shape + (3,))
    out[ii, jj] = tangent_project(t, nrm)
    return encode_tangent_map(out, valid)
