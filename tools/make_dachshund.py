"""Generate the built-in dachshund: ``jaxfur/scene/data/dachshund.npz``.

Run once, from the repository root::

    python tools/make_dachshund.py --preview docs/dachshund_mesh.png

Made with Python 3.11.7, numpy 2.4.6, manifold3d 3.5.5, xatlas 0.0.11, trimesh 5.2.4
(checks), Pillow 13.0.0 (preview); ``pip install manifold3d xatlas``. That run took
2.5 min wall on two busy cores (the level set 1 min, xatlas 1 min, the exact
self-intersection test a few seconds) and gave 23 897 vertices and 47 790 triangles
(26 347 vertices after the UV seam splits, 63 charts), a 1.37 MB npz.

The surface is one implicit function: a smooth union (polynomial smooth-min, each joint
with its own blend radius) of round cones (capsules with two radii), ellipsoids and two
rounded, cupped slabs (the ears) laid along a dog's skeleton: a long low body with a deep
chest and tucked belly, short legs with paws, a neck, a head with a stop and a long snout,
long hanging ears and a tail.

Why manifold3d: ``Manifold.level_set`` (marching tetrahedra on a body-centred cubic grid,
vertices snapped to the surface) returns a mesh that is guaranteed closed and manifold,
with well-shaped triangles and no decimation pass needed; scikit-image's marching cubes
gives slivers and needs a manifold check and a remesh. The level set samples a cached
grid of the field (trilinear, vectorised NumPy), then every vertex is projected onto the
exact surface by Newton steps and gets the field's gradient as its normal. xatlas charts
and packs the UVs (padding for bilinear filtering); the solid textures are baked through
``atlas_points``, which dilates past the chart borders, so seams do not show.

These tools (manifold3d, xatlas) are generator-only: the library loads the npz with NumPy.
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import sys
import time
import types
from dataclasses import dataclass, field

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENE = ROOT / "jaxfur" / "scene"
OUT = SCENE / "data" / "dachshund.npz"
REGIONS = ("torso", "chest", "neck", "head", "muzzle", "ear", "leg", "paw", "tail")


def _load(name: str):
    """One of the new scene modules (NumPy only), without importing jaxfur: they are
    loaded as submodules of a stand-in package pointing at ``jaxfur/scene``."""
    pkg = "_make_dachshund_scene"
    if pkg not in sys.modules:
        stub = types.ModuleType(pkg)
        stub.__path__ = [str(SCENE)]
        sys.modules[pkg] = stub
    return importlib.import_module(f"{pkg}.{name}")


# ----------------------------------------------------------------------------------------
# The implicit surface


@dataclass
class Cone:
    """A round cone: spheres of radius ``ra`` at ``a`` and ``rb`` at ``b`` and their hull.

    ``squash`` scales the cross-section along z (body wider or narrower than deep).
    ``comb`` is the hair direction on it (default: from ``a`` to ``b``).
    """

    a: tuple
    b: tuple
    ra: float
    rb: float
    region: str
    t: tuple = (0.0, 1.0)  # chain parameter at a and b
    squash: float = 1.0
    comb: tuple | None = None

    def sdf(self, p: np.ndarray) -> np.ndarray:
        a, b = np.asarray(self.a), np.asarray(self.b)
        q = p.copy()
        q[..., 2] = p[..., 2] / self.squash
        return _round_cone(q, a, b, self.ra, self.rb) * min(self.squash, 1.0)

    def param(self, p: np.ndarray) -> np.ndarray:
        a, b = np.asarray(self.a), np.asarray(self.b)
        s = np.clip(((p - a) @ (b - a)) / np.dot(b - a, b - a), 0, 1)
        return self.t[0] + s * (self.t[1] - self.t[0])

    def direction(self, p: np.ndarray) -> np.ndarray:
        d = np.asarray(self.comb if self.comb is not None else np.subtract(self.b, self.a), float)
        return np.broadcast_to(d / np.linalg.norm(d), p.shape)


@dataclass
class Ellipsoid:
    """An ellipsoid with semi-axes ``radii`` rotated by ``rot`` (Euler x, y, z radians)."""

    center: tuple
    radii: tuple
    region: str
    comb: tuple = (-1.0, 0.0, 0.0)
    rot: tuple = (0.0, 0.0, 0.0)
    t: float = 0.5  # chain parameter

    def _local(self, p):
        return (p - np.asarray(self.center)) @ _rotation(self.rot)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = self._local(p)
        r = np.asarray(self.radii)
        k0 = np.linalg.norm(q / r, axis=-1)
        k1 = np.maximum(np.linalg.norm(q / (r * r), axis=-1), 1e-12)
        return k0 * (k0 - 1) / k1

    def param(self, p: np.ndarray) -> np.ndarray:
        return np.full(p.shape[:-1], self.t)

    def direction(self, p: np.ndarray) -> np.ndarray:
        d = _rotation(self.rot) @ np.asarray(self.comb, float)
        return np.broadcast_to(d / np.linalg.norm(d), p.shape)


@dataclass
class Flap:
    """A hanging ear: a flat ellipse (semi-axes ``radii`` in its local x, y) inflated by a
    thickness that tapers from ``thickness[0]`` at the top (local +y) to ``thickness[1]``
    at the tip, cupped toward the head (local -z) by ``bend``, and rotated by ``rot``
    (Euler x, y, z radians)."""

    center: tuple
    radii: tuple
    thickness: tuple
    region: str
    comb: tuple = (0.0, -1.0, 0.0)
    rot: tuple = (0.0, 0.0, 0.0)
    bend: float = 0.0
    side: float = 1.0  # which way is outward (local +z times side)

    def _local(self, p):
        q = (p - np.asarray(self.center)) @ _rotation(self.rot)
        q[..., 2] += self.side * self.bend * q[..., 0] ** 2
        return q

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = self._local(p)
        r = np.asarray(self.radii)
        k0 = np.linalg.norm(q[..., :2] / r, axis=-1)
        k1 = np.maximum(np.linalg.norm(q[..., :2] / (r * r), axis=-1), 1e-12)
        e = np.maximum(k0 * (k0 - 1) / k1, 0)
        s = np.clip(0.5 - 0.5 * q[..., 1] / r[1], 0, 1)  # 0 at the top, 1 at the tip
        thick = self.thickness[0] + s * (self.thickness[1] - self.thickness[0])
        return np.sqrt(e * e + q[..., 2] ** 2) - thick

    def param(self, p: np.ndarray) -> np.ndarray:
        return np.clip(0.5 - 0.5 * self._local(p)[..., 1] / self.radii[1], 0, 1)

    def direction(self, p: np.ndarray) -> np.ndarray:
        d = _rotation(self.rot) @ np.asarray(self.comb, float)
        return np.broadcast_to(d / np.linalg.norm(d), p.shape)


@dataclass
class Blend:
    """Smooth union of children with blend radius ``k`` (0 = hard union)."""

    k: float
    children: list = field(default_factory=list)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        d = self.children[0].sdf(p)
        for c in self.children[1:]:
            d = _smin(d, c.sdf(p), self.k)
        return d

    def leaves(self):
        for c in self.children:
            yield from (c.leaves() if isinstance(c, Blend) else (c,))


def _rotation(euler) -> np.ndarray:
    """Rotation matrix R = Rz Ry Rx (columns: the local axes in world coordinates)."""
    ax, ay, az = euler
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (C1), exact min where |a - b| >= k."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.maximum(k - np.abs(a - b), 0) / k
    return np.minimum(a, b) - h * h * k / 4


def _round_cone(p, a, b, r1, r2):
    """Exact signed distance to a round cone (Inigo Quilez's sdRoundCone)."""
    ba = b - a
    l2 = ba @ ba
    rr = r1 - r2
    a2 = l2 - rr * rr
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[..., None] * ba) ** 2, -1)
    y2, z2 = y * y * l2, z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_b = np.sqrt(x2 + z2) / l2 - r2
    d_a = np.sqrt(x2 + y2) / l2 - r1
    d_side = (np.sqrt(np.maximum(x2 * a2 / l2, 0)) + y * rr) / l2 - r1
    return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_side))


def dachshund_field() -> Blend:
    """The dog as a tree of smooth unions (x to the head, y up, paws on y = 0)."""
    back = (-1.0, 0.0, 0.0)
    torso = Blend(
        0.12,
        [
            Cone(
                (0.5, 0.56, 0),
                (-0.6, 0.57, 0),
                0.215,
                0.19,
                "torso",
                squash=0.85,
                comb=(-1.0, -0.3, 0.0),
            ),
            Ellipsoid((0.38, 0.43, 0), (0.34, 0.2, 0.16), "chest", comb=(-0.3, -1.0, 0.0), t=0.2),
            Ellipsoid((-0.58, 0.57, 0), (0.2, 0.19, 0.165), "torso", comb=(-1.0, -0.4, 0.0), t=1.0),
        ],
    )
    neck = Cone(
        (0.88, 0.83, 0),
        (0.58, 0.62, 0),
        0.105,
        0.16,
        "neck",
        squash=0.88,
        comb=(-1.0, -0.6, 0.0),
    )
    skull = Ellipsoid((0.99, 0.935, 0), (0.18, 0.125, 0.108), "head", comb=back)
    ears = [
        Flap(
            (0.965, 0.84, s * 0.152),
            (0.062, 0.145),
            (0.034, 0.022),
            "ear",
            rot=(-s * 0.16, 0.0, -0.14),
            bend=2.5,
            side=s,
        )
        for s in (1.0, -1.0)
    ]
    muzzle = Blend(
        0.04,
        [
            Cone((1.4, 0.865, 0), (1.07, 0.915, 0), 0.045, 0.088, "muzzle"),
            Cone((1.33, 0.82, 0), (1.02, 0.85, 0), 0.038, 0.07, "muzzle"),
            Ellipsoid((1.425, 0.875, 0), (0.035, 0.032, 0.038), "muzzle", comb=back, t=0.0),
        ],
    )
    legs = []
    for s in (1.0, -1.0):
        front = Blend(
            0.04,
            [
                Cone((0.57, 0.5, s * 0.1), (0.47, 0.3, s * 0.125), 0.085, 0.066, "leg", t=(0, 0.5)),
                Cone(
                    (0.47, 0.3, s * 0.125),
                    (0.53, 0.075, s * 0.118),
                    0.064,
                    0.046,
                    "leg",
                    t=(0.5, 1.0),
                ),
                Ellipsoid(
                    (0.57, 0.04, s * 0.122),
                    (0.078, 0.042, 0.058),
                    "paw",
                    comb=(1.0, -0.4, 0.0),
                    t=1.0,
                ),
            ],
        )
        rear = Blend(
            0.04,
            [
                Cone(
                    (-0.56, 0.55, s * 0.115),
                    (-0.47, 0.3, s * 0.13),
                    0.125,
                    0.078,
                    "leg",
                    t=(0.0, 0.4),
                ),
                Cone(
                    (-0.47, 0.3, s * 0.13),
                    (-0.64, 0.15, s * 0.122),
                    0.072,
                    0.05,
                    "leg",
                    t=(0.4, 0.75),
                ),
                Cone(
                    (-0.64, 0.15, s * 0.122),
                    (-0.61, 0.06, s * 0.12),
                    0.05,
                    0.045,
                    "leg",
                    t=(0.75, 1.0),
                ),
                Ellipsoid(
                    (-0.57, 0.038, s * 0.12),
                    (0.072, 0.04, 0.055),
                    "paw",
                    comb=(1.0, -0.4, 0.0),
                    t=1.0,
                ),
            ],
        )
        legs += [Blend(0.08, [torso, front]), Blend(0.06, [torso, rear])]
    tail = Blend(
        0.03,
        [
            Cone((-0.7, 0.62, 0), (-0.95, 0.585, 0), 0.065, 0.048, "tail", t=(0.0, 0.35)),
            Cone((-0.95, 0.585, 0), (-1.18, 0.6, 0), 0.048, 0.036, "tail", t=(0.35, 0.7)),
            Cone((-1.18, 0.6, 0), (-1.36, 0.67, 0), 0.036, 0.025, "tail", t=(0.7, 1.0)),
        ],
    )
    head = Blend(0.05, [skull, muzzle])
    front_half = Blend(0.07, [Blend(0.1, [torso, neck]), head])
    return Blend(
        0.02,
        [
            front_half,
            *[Blend(0.07, [skull, ear]) for ear in ears],
            *legs,
            Blend(0.06, [torso, tail]),
        ],
    )


LANDMARKS = {
    "nose": (1.46, 0.88, 0.0),
    "eye_r": (1.1, 0.99, 0.085),
    "eye_l": (1.1, 0.99, -0.085),
    "brow_r": (1.08, 1.03, 0.075),
    "brow_l": (1.08, 1.03, -0.075),
    "withers": (0.5, 0.8, 0.0),
    "chest": (0.7, 0.42, 0.0),
    "chest_whorl": (0.62, 0.33, 0.0),
    "flank_whorl_r": (0.3, 0.5, 0.17),
    "flank_whorl_l": (0.3, 0.5, -0.17),
    "rump": (-0.62, 0.75, 0.0),
    "tail_tip": (-1.38, 0.68, 0.0),
}


def evaluate(node, p: np.ndarray, cache: dict | None = None) -> np.ndarray:
    """The field of a node at points ``p`` (..., 3), sharing sub-results between unions."""
    cache = {} if cache is None else cache
    key = id(node)
    if key not in cache:
        if isinstance(node, Blend):
            d = evaluate(node.children[0], p, cache)
            for c in node.children[1:]:
                d = _smin(d, evaluate(c, p, cache), node.k)
            cache[key] = d
        else:
            cache[key] = node.sdf(p)
    return cache[key]


def field_gradient(node, p: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """Central-difference gradient of the signed distance (outward)."""
    g = np.empty_like(p)
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = eps
        g[:, i] = (evaluate(node, p + dp) - evaluate(node, p - dp)) / (2 * eps)
    return g


# ----------------------------------------------------------------------------------------
# Meshing

BOUNDS = ((-1.5, -0.05, -0.32), (1.56, 1.16, 0.32))


def sample_grid(node, h: float):
    """The signed distance on a regular grid (chunked over x to bound the memory)."""
    lo, hi = np.asarray(BOUNDS[0]), np.asarray(BOUNDS[1])
    n = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(n[i]) for i in range(3)]
    yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), -1).reshape(-1, 2)
    grid = np.empty(tuple(n), np.float64)
    for i, x in enumerate(axes[0]):
        p = np.concatenate([np.full((len(yz), 1), x), yz], 1)
        grid[i] = evaluate(node, p).reshape(n[1], n[2])
    return grid, lo


def level_set_mesh(node, edge: float, h: float):
    """Mesh the zero level with manifold3d (a closed manifold by construction)."""
    import manifold3d

    grid, lo = sample_grid(node, h)
    nx, ny, nz = grid.shape
    flat = (-grid).ravel().tolist()  # manifold3d: positive inside
    x0, y0, z0 = (float(v) for v in lo)
    inv = 1.0 / h
    sy, sx = nz, ny * nz

    def f(x, y, z):
        fx, fy, fz = (x - x0) * inv, (y - y0) * inv, (z - z0) * inv
        i, j, k = int(fx), int(fy), int(fz)
        if i < 0 or j < 0 or k < 0 or i >= nx - 1 or j >= ny - 1 or k >= nz - 1:
            return -1.0
        u, v, w = fx - i, fy - j, fz - k
        b = i * sx + j * sy + k
        c00 = flat[b] * (1 - w) + flat[b + 1] * w
        c01 = flat[b + sy] * (1 - w) + flat[b + sy + 1] * w
        c10 = flat[b + sx] * (1 - w) + flat[b + sx + 1] * w
        c11 = flat[b + sx + sy] * (1 - w) + flat[b + sx + sy + 1] * w
        return (c00 * (1 - v) + c01 * v) * (1 - u) + (c10 * (1 - v) + c11 * v) * u

    lo_b, hi_b = BOUNDS
    m = manifold3d.Manifold.level_set(f, [*lo_b, *hi_b], edge)
    mesh = m.to_mesh()
    verts = np.asarray(mesh.vert_properties, np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, np.int64)
    return verts, faces


def project_to_surface(node, p: np.ndarray, steps: int = 3) -> np.ndarray:
    """Newton steps onto the exact zero level: p <- p - f grad f / |grad f|^2."""
    for _ in range(steps):
        g = field_gradient(node, p)
        p = p - (evaluate(node, p) / np.maximum((g * g).sum(1), 1e-12))[:, None] * g
    return p


# ----------------------------------------------------------------------------------------
# A quick look: a NumPy z-buffer with Lambert shading


def render_view(
    positions, normals, faces, colors, eye, target, size=(320, 240), fov=30.0, lit=True
):
    """Lambert-shaded perspective image ``(h, w, 3)`` in [0, 1] (linear).

    ``colors`` is per-vertex ``(n, 3)``, or ``(uvs, atlas)`` to look the albedo up in an
    atlas (nearest texel).
    """
    raster = _load("_dachshund").rasterize_triangles
    w, h = size
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, (0, 1, 0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = positions - eye
    depth = rel @ fwd
    f = 0.5 * h / np.tan(np.radians(fov) / 2)
    px = np.stack([w / 2 + f * (rel @ right) / depth, h / 2 - f * (rel @ up) / depth], -1)
    facing = ((normals[faces].mean(1)) @ fwd) < 0.2  # cull most back faces
    fi = np.nonzero(facing)[0]
    pixel, face, bary = raster(px[faces[fi]], (h, w))
    face = fi[face]
    z = (depth[faces[face]] * bary).sum(1)
    order = np.lexsort((z, pixel))
    pixel, face, bary = pixel[order], face[order], bary[order]
    first = np.r_[True, pixel[1:] != pixel[:-1]]
    pixel, face, bary = pixel[first], face[first], bary[first]
    n = (normals[faces[face]] * bary[..., None]).sum(1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if isinstance(colors, tuple):
        uvs, atlas = colors
        uv = (uvs[faces[face]] * bary[..., None]).sum(1)
        res = atlas.shape[0]
        j = np.clip((uv[:, 0] * res).astype(int), 0, res - 1)
        i = np.clip(((1 - uv[:, 1]) * res).astype(int), 0, res - 1)
        c = atlas[i, j]
    else:
        c = (colors[faces[face]] * bary[..., None]).sum(1)
    light = np.array([0.4, 0.8, 0.5])
    light /= np.linalg.norm(light)
    fill = -fwd * 0.3 + np.array([0, 0.2, 0])
    shade = 0.85 * np.clip(n @ light, 0, None) + 0.25 * np.clip(n @ fill, 0, None) + 0.08
    if not lit:
        shade = np.ones_like(shade)
    img = np.full((h * w, 3), 0.9)
    img[pixel] = c * shade[:, None]
    return img.reshape(h, w, 3)


def save_preview(path, data: dict, size: int = 512, ssaa: int = 2):
    """A look at the mesh: grey side and three-quarter views on top, the five breed
    textures (baked through ``atlas_points``) in three-quarter view below; sRGB PNG."""
    from PIL import Image

    dmod, maps = _load("_dachshund"), _load("_maps")
    pos, nrm, uvs, faces = data["positions"], data["normals"], data["uvs"], data["faces"]
    faces = faces.astype(np.int64)
    grey = np.full((len(pos), 3), 0.45)
    side = ((0.05, 0.55, 3.5), (0.05, 0.5, 0.0))
    three_quarter = ((2.8, 1.35, 3.1), (0.12, 0.45, 0.0))

    def view(colors, camera, w, h):
        eye, target = camera
        img = render_view(pos, nrm, faces, colors, eye, target, (w * ssaa, h * ssaa), 30)
        return img.reshape(h, ssaa, w, ssaa, 3).mean((1, 3))

    top = [view(grey, side, 420, 220), view(grey, three_quarter, 420, 220)]
    raster = dmod.atlas_raster(uvs, faces, size)
    pts = dmod.bake(pos, faces, raster)
    tn = dmod.bake(nrm, faces, raster)
    tn /= np.maximum(np.linalg.norm(tn, axis=-1, keepdims=True), 1e-12)
    body = dmod.bake_body(dmod.from_arrays(data).body, faces, raster)
    bottom = []
    for breed in maps.BREEDS:
        albedo = maps.breed_albedo(breed, pts, tn, body)
        bottom.append(view((uvs, albedo * 1.6), three_quarter, 168, 120))
    img = np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0)
    img = np.clip(img, 0, 1)
    srgb = np.where(img <= 0.0031308, 12.92 * img, 1.055 * img ** (1 / 2.4) - 0.055)
    Image.fromarray((srgb * 255 + 0.5).astype(np.uint8)).save(path, optimize=True)


# ----------------------------------------------------------------------------------------
# Checks


def _segments_hit_triangles(p0, p1, tri, eps=1e-12):
    """Whether segments p0-p1 cross triangles ``(k, 3, 3)`` strictly inside (Moller-Trumbore)."""
    d = p1 - p0
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    a = (e1 * h).sum(1)
    ok = np.abs(a) > eps
    a = np.where(ok, a, 1.0)
    s = p0 - tri[:, 0]
    u = (s * h).sum(1) / a
    q = np.cross(s, e1)
    v = (d * q).sum(1) / a
    t = (e2 * q).sum(1) / a
    return ok & (u > 0) & (v > 0) & (u + v < 1) & (t > 0) & (t < 1)


def self_intersections(v: np.ndarray, f: np.ndarray) -> int:
    """Pairs of triangles that share no vertex and cross each other (exact test).

    Candidate pairs come from a uniform grid hash of the triangles' bounding boxes; each
    pair is tested edge against triangle both ways.
    """
    tri = v[f]
    lo, hi = tri.min(1), tri.max(1)
    cell = float((hi - lo).max()) * 1.0001
    ilo = np.floor(lo / cell).astype(np.int64)
    ihi = np.floor(hi / cell).astype(np.int64)
    keys, ids = [], []
    for d in np.ndindex(2, 2, 2):
        c = ilo + np.array(d)
        use = (c <= ihi).all(1)
        c = c[use] - ilo.min(0)
        keys.append((c[:, 0] * 100003 + c[:, 1]) * 100019 + c[:, 2])
        ids.append(np.nonzero(use)[0])
    keys, ids = np.concatenate(keys), np.concatenate(ids)
    order = np.argsort(keys, kind="stable")
    keys, ids = keys[order], ids[order]
    pairs = []
    k = 1
    while True:
        same = keys[:-k] == keys[k:]
        if not same.any():
            break
        pairs.append(np.stack([ids[:-k][same], ids[k:][same]], 1))
        k += 1
    pairs = np.unique(np.sort(np.concatenate(pairs), 1), axis=0)
    a, b = pairs[:, 0], pairs[:, 1]
    overlap = ((lo[a] <= hi[b]) & (lo[b] <= hi[a])).all(1)
    shared = (f[a][:, :, None] == f[b][:, None, :]).any((1, 2))
    a, b = a[overlap & ~shared], b[overlap & ~shared]
    hit = np.zeros(len(a), bool)
    for x, y in ((a, b), (b, a)):
        for i, j in ((0, 1), (1, 2), (2, 0)):
            hit |= _segments_hit_triangles(tri[x, i], tri[x, j], tri[y])
    return int(hit.sum())


def check_mesh(v: np.ndarray, f: np.ndarray) -> dict:
    """Topology and geometry checks of the welded mesh (raises on failure)."""
    import manifold3d
    import trimesh

    m = trimesh.Trimesh(v, f, process=False)
    stats = {
        "watertight": bool(m.is_watertight),
        "winding_consistent": bool(m.is_winding_consistent),
        "euler": int(m.euler_number),
        "components": len(m.split(only_watertight=False)),
        "volume": float(m.volume),
        "self_intersections": self_intersections(v, f),
    }
    mf = manifold3d.Manifold(manifold3d.Mesh(v.astype(np.float32), f.astype(np.uint32)))
    stats["manifold3d_status"] = str(mf.status())
    stats["manifold3d_genus"] = int(mf.genus())
    good = (
        stats["watertight"]
        and stats["winding_consistent"]
        and stats["euler"] == 2
        and stats["components"] == 1
        and stats["volume"] > 0
        and stats["self_intersections"] == 0
        and stats["manifold3d_genus"] == 0
        and stats["manifold3d_status"].endswith("NoError")
    )
    if not good:
        raise RuntimeError(f"the dachshund mesh fails its checks: {stats}")
    return stats


# ----------------------------------------------------------------------------------------
# Body coordinates, UVs, flow


def _unique_leaves(node):
    seen, out = set(), []
    for leaf in node.leaves():
        if id(leaf) not in seen:
            seen.add(id(leaf))
            out.append(leaf)
    return out


def body_coordinates(node, p: np.ndarray):
    """Soft region memberships, chain parameter and skeleton combing direction."""
    leaves = _unique_leaves(node)
    d = np.stack([leaf.sdf(p) for leaf in leaves], 1)
    d = np.abs(d)  # distance to each part's surface
    w_region = np.exp(-(d - d.min(1, keepdims=True)) / 0.012)
    w_comb = np.exp(-(d - d.min(1, keepdims=True)) / 0.03)
    regions = np.zeros((len(p), len(REGIONS)))
    along = np.zeros(len(p))
    comb = np.zeros((len(p), 3))
    for i, leaf in enumerate(leaves):
        regions[:, REGIONS.index(leaf.region)] += w_region[:, i]
        along += w_region[:, i] * leaf.param(p)
        comb += w_comb[:, i, None] * leaf.direction(p)
    along /= w_region.sum(1)
    regions /= regions.sum(1, keepdims=True)
    comb /= np.linalg.norm(comb, axis=1, keepdims=True)
    return regions, along, comb


def make_uvs(v: np.ndarray, f: np.ndarray, resolution: int = 512, padding: int = 4):
    """xatlas charts and packing; returns (vmapping, faces, uvs) of the split mesh."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(v.astype(np.float32), f.astype(np.uint32))
    chart = xatlas.ChartOptions()
    pack = xatlas.PackOptions()
    pack.resolution = resolution
    pack.padding = padding
    pack.bilinear = True
    pack.blockAlign = False
    atlas.generate(chart, pack)
    vmapping, faces, uvs = atlas[0]
    return vmapping.astype(np.int64), faces.astype(np.int64), uvs.astype(np.float64), atlas


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--edge", type=float, default=0.02, help="level-set edge length")
    ap.add_argument("--grid", type=float, default=0.008, help="field sampling step")
    ap.add_argument("--preview", default=None, help="write a PNG look at the mesh")
    args = ap.parse_args(argv)
    t0 = time.time()
    clock = lambda: f"{time.time() - t0:.0f} s"
    node = dachshund_field()
    v, f = level_set_mesh(node, args.edge, args.grid)
    v = project_to_surface(node, v)
    print(f"level set: {len(v)} vertices, {len(f)} triangles ({clock()})")
    stats = check_mesh(v, f)
    print(f"checks: {stats} ({clock()})")
    vmap, faces, uvs, atlas = make_uvs(v, f)
    print(f"xatlas: {atlas.chart_count} charts, {len(vmap)} vertices after seam splits ({clock()})")
    pos = v[vmap]
    g = field_gradient(node, pos)
    nrm = g / np.linalg.norm(g, axis=1, keepdims=True)
    regions, along, comb = body_coordinates(node, pos)
    marks = {k: project_to_surface(node, np.asarray([c], float))[0] for k, c in LANDMARKS.items()}
    comb = comb.astype(np.float16)  # as stored; the flow is computed from what is shipped
    body = {"comb": comb.astype(np.float32), "landmarks": marks}
    flow = _load("_flow").hair_flow(pos.astype(np.float32), nrm.astype(np.float32), body)
    data = {
        "positions": pos.astype(np.float32),
        "normals": nrm.astype(np.float32),
        "uvs": uvs.astype(np.float32),
        "faces": faces.astype(np.uint32),
        "flow": flow.astype(np.float32),
        "weld": vmap.astype(np.int32),
        "comb": comb,
        "regions": np.round(regions * 255).astype(np.uint8),
        "region_names": np.array(REGIONS),
        "along": along.astype(np.float16),
        "landmark_names": np.array(list(marks)),
        "landmarks": np.array(list(marks.values()), np.float32),
    }
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **data)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) ({clock()})")
    if args.preview:
        save_preview(args.preview, data)
        print(f"wrote {args.preview} ({clock()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
