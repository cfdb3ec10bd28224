"""The built-in dachshund mesh (package data) and its UV atlas rasteriser.

The mesh is made once by ``tools/make_dachshund.py`` (an implicit surface meshed by
manifold3d, charted by xatlas) and shipped as ``data/dachshund.npz``; this module only
loads it, with NumPy. Frame: x points to the head, y up, the paws stand on y = 0, the body
is about 2.9 long. Vertices are split along UV chart seams (``weld`` maps them back to the
welded, watertight surface).

The rasteriser turns any UV layout into per-texel surface points, so solid (point -> value)
textures can be baked into the atlas; texels a few past each chart border are filled from
the nearest chart, so bilinear lookups never reach the background.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass

import numpy as np

DATA_PACKAGE, DATA_FILE = "jaxfur.scene", "data/dachshund.npz"


@dataclass(frozen=True)
class Dachshund:
    """The built-in dog: a closed genus-0 triangle mesh with UVs and body coordinates.

    Attributes
    ----------
    positions, normals : (n, 3) float32
        Vertex positions and unit normals (the implicit surface's gradient).
    uvs : (n, 2) float32
        Atlas coordinates in [0, 1], v up.
    faces : (m, 3) uint32
        Counter-clockwise triangles seen from outside.
    flow : (n, 3) float32
        Unit hair-flow directions in each vertex's tangent plane.
    weld : (n,) int32
        Index of each vertex in the welded mesh (equal positions, one id).
    comb : (n, 3) float32
        The skeleton's combing direction before noise and whorls (see ``_flow``).
    regions : dict of str to (n,) float32
        Soft memberships in [0, 1] of the body regions (they sum to 1 per vertex).
    along : (n,) float32
        Position along the region's skeleton chain: legs 0 at the shoulder or hip to 1 at
        the paw, tail 0 at its root to 1 at the tip, ears 0 at the top to 1 at the tip,
        muzzle 0 at the nose, torso 0 at the chest to 1 at the rump.
    landmarks : dict of str to (3,) float32
        Named points (eyes, nose, chest, withers, whorls, ...).
    """

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    flow: np.ndarray
    weld: np.ndarray
    comb: np.ndarray
    regions: dict
    along: np.ndarray
    landmarks: dict

    @property
    def body(self) -> dict:
        """Body coordinates as ``_flow`` and ``_maps`` take them (per vertex)."""
        return {
            "regions": self.regions,
            "along": self.along,
            "comb": self.comb,
            "landmarks": self.landmarks,
        }


def load_dachshund() -> Dachshund:
    """Load the built-in dachshund from the package data.

    Returns
    -------
    Dachshund
        The arrays of the mesh, its hair flow and its body coordinates.
    """
    path = importlib.resources.files(DATA_PACKAGE).joinpath(DATA_FILE)
    with path.open("rb") as f, np.load(f, allow_pickle=False) as z:
        return from_arrays({k: z[k] for k in z.files})


def from_arrays(d: dict) -> Dachshund:
    """A ``Dachshund`` from the arrays of the npz file (as ``np.load`` gives them)."""
    names = [str(s) for s in d["region_names"]]
    weights = np.asarray(d["regions"], np.float32) / 255.0
    weights /= np.maximum(weights.sum(1, keepdims=True), 1e-6)
    marks = {str(k): np.asarray(v, np.float32) for k, v in zip(d["landmark_names"], d["landmarks"])}
    return Dachshund(
        positions=np.asarray(d["positions"], np.float32),
        normals=np.asarray(d["normals"], np.float32),
        uvs=np.asarray(d["uvs"], np.float32),
        faces=np.asarray(d["faces"], np.uint32),
        flow=np.asarray(d["flow"], np.float32),
        weld=np.asarray(d["weld"], np.int32),
        comb=np.asarray(d["comb"], np.float32),
        regions={n: np.ascontiguousarray(weights[:, i]) for i, n in enumerate(names)},
        along=np.asarray(d["along"], np.float32),
        landmarks=marks,
    )


@dataclass(frozen=True)
class AtlasRaster:
    """Which triangle each texel of a square atlas samples, and where in it.

    Attributes
    ----------
    face : (size, size) int32
        Triangle index per texel, -1 for background.
    bary : (size, size, 3) float32
        Barycentric coordinates of the texel centre in that triangle (clamped to the
        triangle for the dilated border texels).
    valid : (size, size) bool
        Covered or dilated texels (``face >= 0``).
    covered : (size, size) bool
        Texels whose centre lies inside a triangle, and the centroid texel of each
        triangle too small to hold a texel centre.
    """

    face: np.ndarray
    bary: np.ndarray
    valid: np.ndarray
    covered: np.ndarray


def _barycentric(tri: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(k, 3)`` of points ``(x, y)`` in 2D triangles ``(k, 3, 2)``."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    det = np.where(np.abs(det) < 1e-30, 1e-30, det)
    l1 = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    return np.stack([1 - l1 - l2, l1, l2], -1)


def rasterize_triangles(
    tri: np.ndarray, shape: tuple, chunk: int = 1 << 21
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (pixel, triangle) pairs whose pixel centre lies inside a 2D triangle.

    Arguments
    ---------
    tri : (m, 3, 2) array
        Triangles in pixel units: x to the right, y down; pixel (i, j) has its centre at
        (j + 0.5, i + 0.5).
    shape : (h, w)
        Image size.
    chunk : int
        Candidate pixels handled at once (bounds the memory).

    Returns
    -------
    pixel : (k,) int64
        Flat pixel index ``i * w + j``.
    face : (k,) int64
        Triangle index.
    bary : (k, 3) float64
        Barycentric coordinates of the pixel centre.
    """
    h, w = shape
    tri = np.asarray(tri, np.float64)
    lo = np.floor(tri.min(1) - 0.5).astype(np.int64) + 1  # first centre >= min
    hi = np.floor(tri.max(1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [w - 1, h - 1])
    nx, ny = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0), np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    counts = nx * ny
    ends = np.cumsum(counts)
    out_p, out_f, out_b = [], [], []
    start_face = 0
    while start_face < len(tri):
        base = ends[start_face - 1] if start_face else 0
        stop_face = int(np.searchsorted(ends, base + chunk, side="right"))
        stop_face = max(stop_face, start_face + 1)
        f = np.repeat(np.arange(start_face, stop_face), counts[start_face:stop_face])
        if len(f):
            first = (ends[start_face:stop_face] - counts[start_face:stop_face])[f - start_face]
            k = np.arange(base, base + len(f)) - first
            j = lo[f, 0] + k % nx[f]
            i = lo[f, 1] + k // nx[f]
            bc = _barycentric(tri[f], j + 0.5, i + 0.5)
            inside = (bc >= -1e-9).all(1)
            out_p.append((i * w + j)[inside])
            out_f.append(f[inside])
            out_b.append(bc[inside])
        start_face = stop_face
    if not out_p:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    return np.concatenate(out_p), np.concatenate(out_f), np.concatenate(out_b)


def atlas_raster(
    mesh_uvs: np.ndarray, faces: np.ndarray, size: int, dilate: int = 4
) -> AtlasRaster:
    """Rasterise the UV triangles of a mesh into a ``size x size`` atlas.

    Arguments
    ---------
    mesh_uvs : (n, 2) array
        Per-vertex UVs in [0, 1], v up (texel row 0 is the top, v = 1).
    faces : (m, 3) integer array
        Triangles.
    size : int
        Atlas width and height in texels.
    dilate : int
        Rings of background texels around the charts that take the nearest chart's
        triangle (and the nearest point in it).

    Returns
    -------
    AtlasRaster
        Per-texel triangle, barycentric coordinates and masks.
    """
    uv = np.asarray(mesh_uvs, np.float64)
    f = np.asarray(faces, np.int64)
    tri = np.stack([uv[f, 0] * size, (1 - uv[f, 1]) * size], -1)  # (m, 3, 2) pixels
    pixel, face_of, _ = rasterize_triangles(tri, (size, size))
    face = np.full(size * size, -1, np.int64)
    face[pixel] = face_of
    # triangles too small to cover a texel centre still claim the texel of their centroid
    cen = tri.mean(1)
    ci = np.clip(cen[:, 1].astype(np.int64), 0, size - 1)
    cj = np.clip(cen[:, 0].astype(np.int64), 0, size - 1)
    claim = np.nonzero(np.bincount(face_of, minlength=len(f)) == 0)[0]
    free = face[ci[claim] * size + cj[claim]] < 0
    face[ci[claim[free]] * size + cj[claim[free]]] = claim[free]
    face = face.reshape(size, size)
    covered = face >= 0
    for _ in range(dilate):
        pad = np.pad(face, 1, constant_values=-1)
        grown = face.copy()
        for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            nb = pad[1 + di : 1 + di + size, 1 + dj : 1 + dj + size]
            grown = np.where((grown < 0) & (nb >= 0), nb, grown)
        face = grown
    valid = face >= 0
    bary = np.zeros((size, size, 3), np.float64)
    ii, jj = np.nonzero(valid)
    fi = face[ii, jj]
    bc = _barycentric(tri[fi], jj + 0.5, ii + 0.5)
    bc = np.clip(bc, 0, None)  # dilated texels: the nearest point of the triangle
    bary[ii, jj] = bc / bc.sum(1, keepdims=True)
    return AtlasRaster(face.astype(np.int32), bary.astype(np.float32), valid, covered)


def bake(values: np.ndarray, faces: np.ndarray, raster: AtlasRaster) -> np.ndarray:
    """Interpolate per-vertex values into the atlas (barycentric; background is 0).

    Arguments
    ---------
    values : (n,) or (n, k) array
        Per-vertex values.
    faces : (m, 3) integer array
        The triangles the raster was made from.
    raster : AtlasRaster
        From ``atlas_raster``.

    Returns
    -------
    (size, size) or (size, size, k) float32 array
    """
    v = np.asarray(values, np.float32)
    f = np.asarray(faces, np.int64)
    size = raster.face.shape[0]
    out = np.zeros((size, size) + v.shape[1:], np.float32)
    valid = raster.valid
    corner = f[raster.face[valid]]  # (k, 3) vertex indices
    b = raster.bary[valid].reshape((-1, 3) + (1,) * (v.ndim - 1))
    # v0 b0 + v1 b1 + v2 b2, added in that order (the bits of a sum over the corner axis)
    acc = v[corner[:, 0]] * b[:, 0]
    acc += v[corner[:, 1]] * b[:, 1]
    acc += v[corner[:, 2]] * b[:, 2]
    out[valid] = acc
    return out


def atlas_points(
    mesh_uvs: np.ndarray, faces: np.ndarray, positions: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """For each texel of a ``size x size`` atlas, the 3D surface point it maps to.

    Solid (3D) textures evaluated at these points and stored in the atlas are continuous
    across chart seams; texels up to 4 past a chart border are filled from the nearest
    chart, so bilinear lookups never read the background.

    Arguments
    ---------
    mesh_uvs : (n, 2) array
        Per-vertex UVs in [0, 1], v up.
    faces : (m, 3) integer array
        Triangles.
    positions : (n, 3) array
        Vertex positions.
    size : int
        Atlas width and height in texels.

    Returns
    -------
    points : (size, size, 3) float32
        Surface point per texel (0 for background).
    valid : (size, size) bool
        Texels that map to the surface (covered or dilated).
    """
    raster = atlas_raster(mesh_uvs, faces, size)
    return bake(positions, faces, raster), raster.valid


def bake_body(body: dict, faces: np.ndarray, raster: AtlasRaster) -> dict:
    """Per-vertex body coordinates (``Dachshund.body``) interpolated per texel.

    Arguments
    ---------
    body : dict
        ``regions`` (dict of (n,)), ``along`` (n,), optional ``comb`` (n, 3), ``landmarks``.
    faces : (m, 3) integer array
    raster : AtlasRaster

    Returns
    -------
    dict
        The same keys, arrays of shape (size, size[, 3]); landmarks unchanged.
    """
    names = list(body["regions"])  # the regions and ``along`` as one (n, k) bake
    stacked = np.stack([*(body["regions"][k] for k in names), body["along"]], axis=-1)
    baked = bake(stacked, faces, raster)
    out = {
        "regions": {k: np.ascontiguousarray(baked[..., i]) for i, k in enumerate(names)},
        "along": np.ascontiguousarray(baked[..., -1]),
        "landmarks": dict(body.get("landmarks", {})),
    }
    if body.get("comb") is not None:
        out["comb"] = bake(body["comb"], faces, raster)
    return out
