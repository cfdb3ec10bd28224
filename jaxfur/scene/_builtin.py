"""The built-in animal as a scene uses it, and the named maps of any mesh.

- ``builtin_mesh("dachshund")``: the shipped dachshund (``_dachshund``) as a ``Mesh``, its
  hair flow (``_flow``) as the per-vertex comb.
- Atlas textures of the built-in mesh, baked once per process and size: the breed albedos
  (``_maps.breed_albedo`` evaluated at each texel's surface point) and the dynamic tangent
  map of the hair flow (``_flow.bake_tangent_map``).
- ``vertex_map``: the named wetness and drying maps (``"height"``, ``"rain"``, ``"sun"``)
  evaluated per vertex, for the built-in mesh and for mesh files alike, with or without
  UVs; the G-buffer pass interpolates per-vertex maps across each triangle.

Cached arrays are returned read-only (one copy per process is shared by every scene).
Where a cache folder is chosen (``jaxfur.io.caching``: the command line's) the atlas
textures are also kept there between processes, keyed by the size and a digest of the
shipped mesh data and of the sources that bake them, so a changed baker never reads an old
texture.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.resources
from pathlib import Path

import numpy as np

from ..io._cache import cache_folder, has_cached, read_cached, write_cached
from . import _dachshund, _flow, _maps
from ._dachshund import Dachshund, atlas_raster, bake, bake_body, load_dachshund
from ._flow import bake_tangent_map
from ._maps import breed_albedo, check_breed, rain_wetness, sun_drying
from ._mesh import Mesh, MeshError

BUILTIN_MESHES = ("dachshund",)
ATLAS_SIZE = 512  # texels a side of the built-in mesh's atlas textures
# the texture the built-in animal wears for each preset when the scene names none
PRESET_TEXTURE = {
    "brown_dachshund": "brown_dachshund",
    "black_dachshund": "black_dachshund",
    "black_wet_dachshund": "black_dachshund",
    "basset": "basset",
    "dalmatian": "dalmatian",
    "dog": "brown_dachshund",
    "tiger": "tiger",
}
DEFAULT_FUR_PRESET = "brown_dachshund"  # a scene's [fur] preset when it names none
DEFAULT_TEXTURE = "brown_dachshund"  # the built-in mesh's breed texture for other presets
# The built-in mesh's defaults when the scene names none (README "Scenes").
BUILTIN_WETNESS_MAP = "rain"
BUILTIN_TANGENT_MAP = "flow"  # its hair flow baked into a dynamic tangent map (SPEC 4)
# no tangent map: the mesh's per-vertex combing directions (the built-in's hair flow, a
# file's [fur] comb), lifted off the skin by [fur] lift (SPEC 4's combed tangent)
COMBED_TANGENTS = "combs"
# named per-vertex maps: which scene key takes each name
WETNESS_MAPS = ("height", "rain")
DRYING_MAPS = ("sun",)
DEFAULT_SUN = (0.35, 1.0, 0.25)  # toward the sun: high, a little to the front and right
# mesh files are scaled so their longest horizontal extent is this long before the maps'
# noise and shadow grids (made for the built-in dog, ~2.85 long) are evaluated
CANONICAL_LENGTH = 2.85
OCCLUDER_SPACING = 0.02  # surface samples at most this far apart (the shadow-map cell 0.03)
MAX_OCCLUDERS = 400_000


def preset_texture(preset_name: str | None) -> str:
    """The breed texture the built-in mesh wears for a preset when the scene names none
    (``None``: a params file, no preset)."""
    return PRESET_TEXTURE.get(preset_name, DEFAULT_TEXTURE)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@functools.cache
def dachshund() -> Dachshund:
    """The shipped dachshund (loaded once per process)."""
    return load_dachshund()


def builtin_mesh(name: str) -> Mesh:
    """The built-in mesh ``name`` (``"dachshund"``), its hair flow as the per-vertex comb.

    Arguments
    ---------
    name : str
        One of ``BUILTIN_MESHES``.

    Returns
    -------
    Mesh
        Raises ``MeshError`` for any other name.
    """
    if name not in BUILTIN_MESHES:
        raise MeshError(
            f"unknown built-in mesh {name!r}; built-in meshes: {', '.join(BUILTIN_MESHES)}"
        )
    d = dachshund()
    return Mesh(d.positions, d.normals, d.uvs, d.faces, d.flow)


@functools.cache
def _atlas(size: int):
    """The built-in atlas: raster, and per valid texel its point, unit normal and body
    coordinates."""
    d = dachshund()
    r = atlas_raster(d.uvs, d.faces, size)
    pts = bake(d.positions, d.faces, r)
    nrm = bake(d.normals, d.faces, r)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
    body = bake_body({k: v for k, v in d.body.items() if k != "comb"}, d.faces, r)
    v = r.valid
    body_v = {
        "regions": {k: a[v] for k, a in body["regions"].items()},
        "along": body["along"][v],
        "landmarks": body["landmarks"],
    }
    return r, pts[v], nrm[v], body_v


@functools.cache
def _bake_digest() -> str:
    """SHA-256 (16 hex digits) of the shipped mesh data, the bakers' sources and NumPy's
    version: what an atlas texture depends on."""
    h = hashlib.sha256(np.__version__.encode())
    data = importlib.resources.files(_dachshund.DATA_PACKAGE).joinpath(_dachshund.DATA_FILE)
    h.update(data.read_bytes())
    for module in (_dachshund, _flow, _maps):
        h.update(Path(module.__file__).read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:16]


def _atlas_key(name: str, size: int) -> str:
    """The asset cache key of atlas texture ``name`` (``albedo-<breed>``, ``tangent``)."""
    return f"{name}-{size}-{_bake_digest()}"


def atlas_cached(name: str, size: int = ATLAS_SIZE) -> bool:
    """Whether the cache folder chosen holds atlas texture ``name`` (not read)."""
    return cache_folder() is not None and has_cached("atlas", _atlas_key(name, size))


def _kept(name: str, size: int, make) -> np.ndarray:
    """``make()``, a ``(size, size, 3)`` float32 atlas texture, through the cache folder
    when there is one (a hit of another shape or type is a miss)."""
    if cache_folder() is None:
        return _frozen(make())
    from . import _prebake

    _prebake.wait()  # the baking process of the command line, if one runs
    key = _atlas_key(name, size)
    hit = read_cached("atlas", key, ("texture",))
    if hit is not None:
        a = hit["texture"]
        if a.shape == (size, size, 3) and a.dtype == np.float32 and np.isfinite(a).all():
            return _frozen(a)
    a = make()
    write_cached("atlas", key, {"texture": a})
    return _frozen(a)


@functools.cache
def builtin_albedo(breed: str, size: int = ATLAS_SIZE) -> np.ndarray:
    """The built-in mesh's ``(size, size, 3)`` linear albedo atlas of a breed.

    Arguments
    ---------
    breed : str
        One of ``_maps.BREEDS``.
    size : int
        Atlas texels a side.

    Returns
    -------
    (size, size, 3) float32 read-only array; texels off the charts are 0.
    """
    check_breed(breed)

    def make():
        r, pts, nrm, body = _atlas(size)
        out = np.zeros((size, size, 3), np.float32)
        out[r.valid] = breed_albedo(breed, pts, nrm, body)
        return out

    return _kept(f"albedo-{breed}", size, make)


@functools.cache
def atlas_placeholder(breed: str | None = None, size: int = ATLAS_SIZE) -> np.ndarray:
    """What stands in for an atlas texture left unbaked (``load_scene(bake=False)``): ones,
    of the baked texture's shape and type (a tangent map of ones decodes to a non-zero
    vector, as the baked one does); ``breed`` is checked as ``builtin_albedo`` checks it.

    Returns
    -------
    (size, size, 3) float32 read-only array of ones.
    """
    if breed is not None:
        check_breed(breed)
    return _frozen(np.ones((size, size, 3), np.float32))


@functools.cache
def builtin_tangent_map(size: int = ATLAS_SIZE) -> np.ndarray:
    """The built-in mesh's dynamic tangent map (SPEC 4) of its hair flow.

    Returns
    -------
    (size, size, 3) float32 read-only array in [0, 1]; mid-grey (decodes to zero: the
    comb is used) off the charts.
    """

    def make():
        d = dachshund()
        return np.asarray(bake_tangent_map(d.flow, d.normals, d.faces, _atlas(size)[0]))

    return _kept("tangent", size, make)


def _welded(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One point per position (copies split at UV seams merged, their normals averaged):
    ``(points, unit normals, inverse)`` with ``points[inverse]`` per vertex."""
    p = np.asarray(mesh.positions, np.float64)
    scale = max(float(np.ptp(p, 0).max()), 1e-30)
    key = np.round(p / (scale * 1e-7)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    n = np.zeros((len(first), 3))
    np.add.at(n, inverse, np.asarray(mesh.normals, np.float64))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 1e-12, n / np.maximum(length, 1e-30), [0.0, 1.0, 0.0])
    return p[first], n, inverse


def _canonical(points: np.ndarray) -> np.ndarray:
    """Points moved and scaled into the built-in frame's size: the lowest point at y = 0,
    the longest horizontal (x or z) extent ``CANONICAL_LENGTH``."""
    lo, hi = points.min(0), points.max(0)
    ext = max(hi[0] - lo[0], hi[2] - lo[2], 1e-30)
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return (points - centre) * (CANONICAL_LENGTH / ext)


def surface_samples(points: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """The vertices plus points spread over the triangles, about ``spacing`` apart (so a
    shadow map made from them has no holes where the mesh is coarse).

    Arguments
    ---------
    points : (n, 3) array
    faces : (m, 3) integer array
    spacing : float

    Returns
    -------
    (k, 3) float64 array, at most ``n + MAX_OCCLUDERS`` points (a fixed random pattern).
    """
    p = np.asarray(points, np.float64)
    f = np.asarray(faces, np.int64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2
    count = np.ceil(area / spacing**2).astype(np.int64) - 1  # the corners are there already
    count = np.clip(count, 0, None)
    total = int(count.sum())
    if total > MAX_OCCLUDERS:
        count = np.floor(count * (MAX_OCCLUDERS / total)).astype(np.int64)
    idx = np.repeat(np.arange(len(f)), count)
    rng = np.random.default_rng(0)
    s, t = rng.random(len(idx)), rng.random(len(idx))
    flip = s + t > 1
    s, t = np.where(flip, 1 - s, s), np.where(flip, 1 - t, t)
    extra = a[idx] + s[:, None] * (b[idx] - a[idx]) + t[:, None] * (c[idx] - a[idx])
    return np.concatenate([p, extra])


def vertex_map(name: str, mesh: Mesh, *, sun=DEFAULT_SUN) -> np.ndarray:
    """A named wetness or drying map evaluated at the vertices of ``mesh`` (y up).

    - ``"height"``: wetness map, the top wets first: ``(y_max - y) / (y_max - y_min)``
      (0 at the top, 1 at the bottom).
    - ``"rain"``: wetness map from height, facing up and exposure to the sky, with noise
      (``_maps.rain_wetness``): the back, the top of the head and the ears wet first,
      the belly and the inside of the legs last.
    - ``"sun"``: drying map, white where the sun's rays hit (they dry first, SPEC 5.2
      revision 2), dark in the body's shadow (``_maps.sun_drying``); ``sun`` is the
      direction toward the sun.

    Mesh files are moved and scaled into the built-in frame's size first (``_canonical``),
    so the maps' noise and shadow grids have the same size relative to the animal, and
    their surface is sampled densely enough for the shadows (``surface_samples``).

    Arguments
    ---------
    name : str
        ``"height"``, ``"rain"`` or ``"sun"``.
    mesh : Mesh
    sun : (3,) sequence
        Toward the sun (``"sun"`` only), not zero.

    Returns
    -------
    (n,) float32 array in [0, 1], one value per vertex of ``mesh``. Where a cache folder
    is chosen, ``"rain"`` and ``"sun"`` are kept there, keyed by the map, ``sun``, the
    mesh's positions, normals and faces and the bakers' digest.
    """
    if name not in ("height", "rain", "sun"):
        raise ValueError(f"unknown named map {name!r}; known: height, rain, sun")
    if name == "height" or cache_folder() is None:
        return _vertex_map(name, mesh, sun)
    h = hashlib.sha256(f"{name} {np.asarray(sun, np.float64).tobytes().hex()}".encode())
    for a, dt in ((mesh.positions, np.float32), (mesh.normals, np.float32), (mesh.faces, np.int64)):
        h.update(np.ascontiguousarray(np.asarray(a), dt).tobytes())
    key = f"{name}-{h.hexdigest()[:32]}-{_bake_digest()}"
    n_vertices = len(mesh.positions)
    from . import _prebake

    _prebake.wait()  # the baking process of the command line, if one runs
    hit = read_cached("vertex_maps", key, ("map",))
    if hit is not None:
        m = hit["map"]
        if m.shape == (n_vertices,) and m.dtype == np.float32 and ((m >= 0) & (m <= 1)).all():
            return m
    m = _vertex_map(name, mesh, sun)
    write_cached("vertex_maps", key, {"map": m})
    return m


def _vertex_map(name: str, mesh: Mesh, sun) -> np.ndarray:
    p, n, inverse = _welded(mesh)
    if name == "height":
        y = p[:, 1]
        m = (y.max() - y) / max(float(np.ptp(y)), 1e-30)
        return np.clip(m, 0, 1).astype(np.float32)[inverse]
    q = _canonical(p)
    occ = surface_samples(q, _welded_faces(mesh, inverse), OCCLUDER_SPACING)
    if name == "rain":
        m = rain_wetness(q, n, occluders=occ)
    else:
        m = sun_drying(q, n, sun=sun, occluders=occ)
    return np.asarray(m, np.float32)[inverse]


def _welded_faces(mesh: Mesh, inverse: np.ndarray) -> np.ndarray:
    return inverse[np.asarray(mesh.faces, np.int64)]
