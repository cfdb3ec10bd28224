"""The built-in short-haired animal: a procedural dachshund assembled from ellipsoids.

No downloaded asset: every part is a latitude-longitude ellipsoid with analytic normals,
its own tile of a UV atlas, and a combing direction (head to tail along the body, down the
legs). Units are arbitrary (the body is ~2 long), x points to the head, y up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._mesh import Mesh, MeshError


@dataclass(frozen=True)
class Part:
    name: str
    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    comb: tuple[float, float, float]
    tilt: float = 0.0  # rotation about z, radians


PARTS = (
    Part("body", (0.0, 0.55, 0.0), (0.95, 0.27, 0.27), (-1.0, -0.15, 0.0)),
    Part("chest", (0.62, 0.52, 0.0), (0.32, 0.28, 0.25), (-1.0, -0.4, 0.0)),
    Part("neck", (0.95, 0.72, 0.0), (0.22, 0.17, 0.16), (-1.0, -0.5, 0.0), tilt=0.7),
    Part("head", (1.18, 0.88, 0.0), (0.23, 0.19, 0.17), (-1.0, 0.0, 0.0)),
    Part("snout", (1.42, 0.82, 0.0), (0.17, 0.09, 0.09), (-1.0, 0.0, 0.0)),
    Part("ear_l", (1.12, 0.8, 0.17), (0.09, 0.19, 0.03), (0.0, -1.0, 0.0), tilt=0.2),
    Part("ear_r", (1.12, 0.8, -0.17), (0.09, 0.19, 0.03), (0.0, -1.0, 0.0), tilt=0.2),
    Part("leg_fl", (0.62, 0.2, 0.14), (0.07, 0.2, 0.07), (0.0, -1.0, 0.0)),
    Part("leg_fr", (0.62, 0.2, -0.14), (0.07, 0.2, 0.07), (0.0, -1.0, 0.0)),
    Part("leg_bl", (-0.65, 0.2, 0.14), (0.08, 0.2, 0.08), (0.0, -1.0, 0.0)),
    Part("leg_br", (-0.65, 0.2, -0.14), (0.08, 0.2, 0.08), (0.0, -1.0, 0.0)),
    Part("tail", (-1.1, 0.72, 0.0), (0.32, 0.035, 0.035), (-1.0, 0.0, 0.0), tilt=-0.5),
)
ATLAS = (4, 3)  # tiles across, down


def _unit_sphere(part: Part, th, ph) -> np.ndarray:
    """Points of the unit sphere with the polar axis along the part's longest radius, so
    the atlas tile's resolution follows the part's length."""
    axis = int(np.argmax(part.radii))
    perm = (axis, (axis + 1) % 3, (axis + 2) % 3)
    unit = np.empty(np.shape(th) + (3,))
    unit[..., perm[0]] = np.cos(th)
    unit[..., perm[1]] = np.sin(th) * np.cos(ph)
    unit[..., perm[2]] = np.sin(th) * np.sin(ph)
    return unit


def _ellipsoid(part: Part, tile: int, n_lat: int, n_lon: int):
    th = np.linspace(0, np.pi, n_lat + 1)  # polar angle from +y
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    unit = _unit_sphere(part, TH, PH)
    r = np.asarray(part.radii)
    p = unit * r
    n = unit / r  # gradient of the implicit ellipsoid
    c, s = np.cos(part.tilt), np.sin(part.tilt)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    p = p @ rot.T + np.asarray(part.center)
    n = n @ rot.T
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    tx, ty = tile % ATLAS[0], tile // ATLAS[0]
    # a 1/16-tile margin keeps bilinear lookups inside the tile
    u = (tx + 1 / 16 + (PH / (2 * np.pi)) * (14 / 16)) / ATLAS[0]
    v = 1 - (ty + 1 / 16 + (TH / np.pi) * (14 / 16)) / ATLAS[1]
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    a, b, cc, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate(
        [np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, d], -1).reshape(-1, 3)]
    )
    comb = np.broadcast_to(np.asarray(part.comb) @ rot.T, p.shape)
    return (
        p.reshape(-1, 3),
        n.reshape(-1, 3),
        np.stack([u, v], -1).reshape(-1, 2),
        comb.reshape(-1, 3),
        faces,
    )


def dachshund(n_lat: int = 24, n_lon: int = 48) -> Mesh:
    """The procedural dog: ~15k vertices, UVs in a 4x3 atlas (one tile per part), a combing
    direction per vertex."""
    pos, nrm, uv, comb, faces = [], [], [], [], []
    offset = 0
    for tile, part in enumerate(PARTS):
        p, n, t, c, f = _ellipsoid(part, tile, n_lat, n_lon)
        pos.append(p), nrm.append(n), uv.append(t), comb.append(c), faces.append(f + offset)
        offset += len(p)
    cat = lambda xs, dt=np.float32: np.concatenate(xs).astype(dt)  # noqa: E731
    return Mesh(cat(pos), cat(nrm), cat(uv), cat(faces, np.uint32), cat(comb))


def builtin_mesh(name: str) -> Mesh:
    """The built-in mesh ``name`` (``"dachshund"``); ``MeshError`` for any other name."""
    if name != "dachshund":
        raise MeshError(f"unknown built-in mesh {name!r}; built-in meshes: dachshund")
    return dachshund()


def atlas_points(size: int) -> tuple[np.ndarray, np.ndarray]:
    """For each texel of a ``size x size`` atlas: the surface point it maps to ``(size,
    size, 3)`` and a validity mask, so procedural textures can be solid (3D) textures."""
    tiles_x, tiles_y = ATLAS
    js, is_ = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    u, v = js / size, 1 - is_ / size  # texel centre, v up (row 0 is the top of the image)
    pts = np.zeros((size, size, 3))
    valid = np.zeros((size, size), bool)
    for tile, part in enumerate(PARTS):
        tx, ty = tile % tiles_x, tile // tiles_x
        fu = (u * tiles_x - tx - 1 / 16) / (14 / 16)
        fv = ((1 - v) * tiles_y - ty - 1 / 16) / (14 / 16)
        inside = (fu >= -0.05) & (fu <= 1.05) & (fv >= -0.05) & (fv <= 1.05)
        ph, th = np.clip(fu, 0, 1) * 2 * np.pi, np.clip(fv, 0, 1) * np.pi
        unit = _unit_sphere(part, th, ph)
        c, s = np.cos(part.tilt), np.sin(part.tilt)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        p = (unit * np.asarray(part.radii)) @ rot.T + np.asarray(part.center)
        pts[inside] = p[inside]
        valid |= inside
    return pts, valid
