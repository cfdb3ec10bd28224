"""Triangle meshes: the ``Mesh`` record and the trimesh boundary (OBJ/PLY files); the
built-in animal (``_builtin.builtin_mesh``) is a ``Mesh`` too."""

from __future__ import annotations

import hashlib
import io
import os
from dataclasses import dataclass

import numpy as np

from ..io._cache import cache_folder, read_cached, write_cached
from ..io._input import read_mesh_bytes
from ._errors import MeshError as MeshError


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh with what the G-buffer pass reads per vertex.

    Arguments
    ---------
    positions, normals
        ``(n, 3)`` float32 vertex positions and unit normals.
    uvs
        ``(n, 2)`` float32 texture coordinates, or ``None``.
    faces
        ``(m, 3)`` uint32 vertex indices.
    combs
        ``(n, 3)`` per-vertex combing direction (the hair flow), or ``None`` (the mesh
        tangent; ``with_comb`` sets one direction everywhere).
    """

    positions: np.ndarray  # (n, 3) float32
    normals: np.ndarray  # (n, 3) float32, unit
    uvs: np.ndarray | None  # (n, 2) float32 or None
    faces: np.ndarray  # (m, 3) uint32
    combs: np.ndarray | None = None  # (n, 3) per-vertex combing direction, or None

    def with_comb(self, comb) -> Mesh:
        c = np.broadcast_to(np.asarray(comb, np.float32), self.positions.shape).copy()
        return Mesh(self.positions, self.normals, self.uvs, self.faces, c)


def _planar_uvs(p: np.ndarray) -> np.ndarray:
    """Procedural mapping for meshes without UVs: a projection on the two widest axes."""
    lo, hi = p.min(0), p.max(0)
    ax = np.argsort(hi - lo)[::-1][:2]
    return ((p[:, ax] - lo[ax]) / np.maximum(hi[ax] - lo[ax], 1e-12)).astype(np.float32)


def load_mesh(path, need_uvs: bool = False, what: str = "mesh file") -> Mesh:
    """Load an OBJ/PLY with trimesh; clear errors for missing, corrupt or degenerate meshes.

    Without UVs: an error if a texture map needs them (``need_uvs``), else a procedural
    planar mapping. Degenerate (zero-area) triangles are dropped; a mesh with none left,
    or with non-finite vertices, is an error. Vertex normals come from the file where it
    has them (SPEC 4: authored normals are the artist's; docs/model.md R22), else from the
    geometry (area-weighted face normals); a file of several geometries is joined into one
    mesh, whose normals are computed.

    Arguments
    ---------
    path
        The ``.obj`` or ``.ply`` file (read through ``jaxfur.io``'s input layer).
    need_uvs
        Whether a texture map will be sampled: a file without UVs is then an error.
    what
        How errors name the file (e.g. ``"[mesh] path"`` of a scene file).

    Returns
    -------
    Mesh
        float32 positions and normals, uint32 faces, UVs (the file's or planar).

    Raises ``MeshError`` (a ``jaxfur.io.InputError``) naming the file and the problem.
    """
    path = os.fspath(path)
    data, kind = read_mesh_bytes(path, what)  # checked and logged; text formats UTF-8
    key = (hashlib.sha256(data).digest(), kind, bool(need_uvs))
    if key not in _PARSED:  # the same bytes parse to the same mesh (one fit's scenes)
        if len(_PARSED) >= _PARSED_MAX:
            _PARSED.pop(next(iter(_PARSED)))
        kept = _cache_key(key) if cache_folder() is not None else None
        mesh = None if kept is None else _cached_mesh(kept)
        if mesh is None:
            mesh = _parse_mesh(path, data, kind, need_uvs)
            if kept is not None:
                write_cached("mesh", kept, {k: getattr(mesh, k) for k in _FIELDS})
        for a in (mesh.positions, mesh.normals, mesh.uvs, mesh.faces):
            a.flags.writeable = False  # shared by every load of these bytes
        _PARSED[key] = mesh
    return _PARSED[key]


# Meshes parsed in this process, by the SHA-256 of their bytes: several scenes of one fit
# (one per target) usually share a mesh file, and parsing a large OBJ takes ~1 s.
_PARSED: dict = {}
_PARSED_MAX = 4

# Between processes, where a cache folder is chosen (``jaxfur.io.caching``: the command
# line's ``$XDG_CACHE_HOME/jaxfur``, unless ``--no-asset-cache``): the parsed arrays by the
# same key, the parser's version and trimesh's. A hit skips importing trimesh (~1 s here).
_PARSER_VERSION = 1
_FIELDS = ("positions", "normals", "uvs", "faces")


def _cache_key(key) -> str:
    from importlib.metadata import version

    digest, kind, need_uvs = key
    uvs = "uv" if need_uvs else "any"
    return f"{digest.hex()}-{kind}-{uvs}-p{_PARSER_VERSION}-trimesh{version('trimesh')}"


def _cached_mesh(kept: str) -> Mesh | None:
    """The mesh kept under the cache key ``kept``, or None (no entry, or not a mesh)."""
    a = read_cached("mesh", kept, _FIELDS)
    if a is None:
        return None
    p, n, uv, f = (a[k] for k in _FIELDS)
    ok = (
        p.dtype == np.float32
        and n.dtype == np.float32
        and uv.dtype == np.float32
        and f.dtype == np.uint32
        and p.ndim == 2
        and p.shape[1] == 3
        and n.shape == p.shape
        and uv.shape == (len(p), 2)
        and f.ndim == 2
        and f.shape[1] == 3
        and (len(f) == 0 or int(f.max()) < len(p))
    )
    return Mesh(p, n, uv, f) if ok else None  # anything else: a miss, parsed again


def _parse_mesh(path: str, data: bytes, kind: str, need_uvs: bool) -> Mesh:
    import trimesh  # local: it pulls in scipy and networkx (~1 s), needed only for files

    try:
        m = trimesh.load(io.BytesIO(data), file_type=kind, process=False)
        if isinstance(m, trimesh.Scene):  # several geometries: joined (normals computed)
            m = trimesh.load(io.BytesIO(data), file_type=kind, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read mesh ({type(e).__name__}: {e})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise MeshError(f"{path}: no triangles in the file")
    # the file's normals, if it has any: trimesh caches them at load, before anything
    # could compute them (reading the cache does not compute)
    file_normals = getattr(getattr(m, "_cache", None), "cache", {}).get("vertex_normals")
    v = np.asarray(m.vertices, np.float64)
    if not np.isfinite(v).all():
        raise MeshError(f"{path}: vertices hold NaN or Inf")
    f = np.asarray(m.faces, np.int64)
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) / 2
    scale = max(np.ptp(v, axis=0).max(), 1e-30)
    good = area > 1e-12 * scale**2
    if not good.any():
        raise MeshError(f"{path}: all {len(f)} triangles are degenerate (zero area)")
    f = f[good]
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, uses = np.unique(edges, axis=0, return_counts=True)
    if (uses > 2).any():
        raise MeshError(
            f"{path}: non-manifold: {int((uses > 2).sum())} edge(s) "
            "shared by more than two triangles"
        )
    uv = getattr(m.visual, "uv", None)
    if uv is not None and len(uv) == len(v):
        uv = np.asarray(uv, np.float32)
        e1, e2 = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
        uva = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        if need_uvs and not (uva > 0).any():
            raise MeshError(
                f"{path}: every triangle has zero UV area; the texture maps cannot be applied"
            )
    else:
        if need_uvs:
            raise MeshError(
                f"{path}: the mesh has no UV coordinates, but the scene gives texture maps"
            )
        uv = _planar_uvs(v)
    n = np.array(trimesh.Trimesh(v, f, process=False).vertex_normals, np.float64)
    if file_normals is not None and np.shape(file_normals) == v.shape:
        fn = np.asarray(file_normals, np.float64)
        ok = np.isfinite(fn).all(1) & (np.linalg.norm(fn, axis=1) > 1e-12)
        n[ok] = fn[ok]  # a zero or broken normal in the file: the geometry's
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return Mesh(v.astype(np.float32), n.astype(np.float32), uv, f.astype(np.uint32))
