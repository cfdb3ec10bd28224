"""Solid (point -> value) maps for fur: breed albedos, the rain wetness map and the sun
drying map (thesis Figs. 4.4-4.10, SPEC 5.2 revision 2: dark wets first in a wetness map,
white dries first in a drying map).

Every function takes surface points and unit normals of any leading shape (per vertex
``(n, 3)`` or per atlas texel ``(h, w, 3)``, e.g. from ``_dachshund.atlas_points``) and
returns one value per point, so the same map can be baked into a UV atlas or given per
vertex to a mesh without UVs. The frame is the built-in animal's: y up, the head toward
+x.

``body`` (optional) holds body coordinates, as ``_dachshund.Dachshund.body`` gives them
(per vertex; interpolate them per texel with ``_dachshund.bake``):

- ``regions``: dict of soft memberships in [0, 1]: ``torso, chest, neck, head, muzzle,
  ear, leg, paw, tail``;
- ``along``: position along the region's chain (0 root, 1 tip: down the legs, to the tail
  tip, from the nose back for the muzzle);
- ``landmarks``: dict of named points (``brow_l``, ``brow_r``, ``chest``, ...).

Without ``body`` the regions are guessed from the geometry (documented in
``geometric_regions``): legs and paws are the lowest part, the head the upper front end
along the longest horizontal axis, the tail the other end.

Colours are linear RGB albedos of fur (brown ~0.15-0.3, black ~0.02, white ~0.75).
"""

from __future__ import annotations

import numpy as np

BREEDS = ("brown_dachshund", "black_dachshund", "dalmatian", "basset", "tiger")
REGIONS = ("torso", "chest", "neck", "head", "muzzle", "ear", "leg", "paw", "tail")
UP = np.array([0.0, 1.0, 0.0])

# linear RGB fur albedos
RED_BROWN = np.array([0.30, 0.125, 0.045])
BLACK = np.array([0.022, 0.019, 0.017])
TAN = np.array([0.27, 0.13, 0.045])
WHITE = np.array([0.76, 0.74, 0.69])
BASSET_TAN = np.array([0.36, 0.17, 0.055])
TIGER_ORANGE = np.array([0.52, 0.17, 0.028])


def _dot(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``a @ v`` for ``(..., 3)`` points and one 3-vector, in float64, as three products and
    two sums: no BLAS call (whose threads spin on after a large product and take the core a
    compile needs, and whose kernels round differently from one build to the next)."""
    a = np.asarray(a, np.float64)
    v = np.asarray(v, np.float64)
    return a[..., 0] * v[0] + a[..., 1] * v[1] + a[..., 2] * v[2]


# ----------------------------------------------------------------------------------------
# Noise


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A pseudo-random value in [0, 1) per integer lattice point (an integer hash)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint32) * np.uint32(0x8DA6B343)) ^ (
            iy.astype(np.uint32) * np.uint32(0xD8163841)
        )
        h ^= iz.astype(np.uint32) * np.uint32(0xCB1AB31F)
        h ^= np.uint32((seed * 0x9E3779B1) & 0xFFFFFFFF)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x2C1B3C6D)
        h ^= h >> np.uint32(12)
        h *= np.uint32(0x297A2D39)
        h ^= h >> np.uint32(15)
    return h.astype(np.float64) / 2.0**32


def value_noise(points: np.ndarray, scale: float, seed: int = 0) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] with features of size ``scale``.

    Arguments
    ---------
    points : (..., 3) array
        Where to evaluate it.
    scale : float
        Lattice spacing (the size of a blob).
    seed : int
        Picks an independent noise.

    Returns
    -------
    (...) float64 array
    """
    q = np.asarray(points, np.float64) / scale + 0.5 * seed
    base = np.floor(q)
    t = q - base
    t = t * t * (3 - 2 * t)  # smoothstep: C1 between cells
    i = base.astype(np.int64)
    out = np.zeros(q.shape[:-1])
    for dx in (0, 1):
        wx = t[..., 0] if dx else 1 - t[..., 0]
        for dy in (0, 1):
            wy = t[..., 1] if dy else 1 - t[..., 1]
            for dz in (0, 1):
                wz = t[..., 2] if dz else 1 - t[..., 2]
                h = _hash01(i[..., 0] + dx, i[..., 1] + dy, i[..., 2] + dz, seed)
                out += wx * wy * wz * h
    return out


def fbm(points: np.ndarray, scale: float, seed: int = 0, octaves: int = 3) -> np.ndarray:
    """Fractal value noise, centred: about [-1, 1], features from ``scale`` down."""
    total, amp, norm = 0.0, 1.0, 0.0
    for o in range(octaves):
        total = total + amp * (2 * value_noise(points, scale / 2**o, seed + 101 * o) - 1)
        norm += amp
        amp *= 0.5
    return total / norm


def clump_variation(points: np.ndarray, seed: int = 0, amount: float = 0.04) -> np.ndarray:
    """Per-clump brightness factor ``1 +- amount``: value noise at the scale of a hair
    clump (~0.015, a few texels of a 512 atlas on the built-in dog) plus a finer octave."""
    n = 0.7 * (2 * value_noise(points, 0.016, seed + 7) - 1)
    n = n + 0.3 * (2 * value_noise(points, 0.006, seed + 8) - 1)
    return 1 + amount * n


def check_breed(breed: str) -> None:
    """A ``ValueError`` naming ``breed`` and the known ones, unless it is one of ``BREEDS``."""
    if breed not in BREEDS:
        raise ValueError(f"unknown breed texture {breed!r}; known: {', '.join(BREEDS)}")


def _smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


# ----------------------------------------------------------------------------------------
# Body coordinates


def geometric_regions(points: np.ndarray, normals: np.ndarray) -> dict:
    """Body coordinates guessed from geometry, for meshes without body knowledge.

    The rule (y up): ``leg`` is the lowest 30 % of the height, ``paw`` the lowest 6 %;
    along the longest horizontal axis, ``head`` is the upper part of the last 18 % toward
    its positive end (the built-in frame has the head toward +x), ``muzzle`` its last 6 %,
    ``tail`` the first 10 % at the other end; ``torso`` is what remains. ``along`` runs
    down the legs (0 at the top of the leg band, 1 on the ground); no landmarks.

    Arguments
    ---------
    points, normals : (n, 3) arrays

    Returns
    -------
    dict
        ``{"regions": {name: (n,)}, "along": (n,), "landmarks": {}}``
    """
    p = np.asarray(points, np.float64)
    lo, hi = p.min(0), p.max(0)
    ext = np.maximum(hi - lo, 1e-12)
    h = (p[:, 1] - lo[1]) / ext[1]
    ax = 0 if ext[0] >= ext[2] else 2
    s = (p[:, ax] - lo[ax]) / ext[ax]
    leg = _smoothstep(0.32, 0.26, h)
    paw = _smoothstep(0.07, 0.04, h)
    upper = _smoothstep(0.45, 0.6, h)
    head = _smoothstep(0.8, 0.84, s) * upper
    muzzle = _smoothstep(0.93, 0.95, s) * upper
    tail = _smoothstep(0.1, 0.07, s) * (1 - leg)
    regions = dict.fromkeys(REGIONS, np.zeros(len(p)))
    regions.update(
        leg=leg * (1 - paw),
        paw=paw,
        head=head * (1 - muzzle),
        muzzle=muzzle,
        tail=tail * (1 - head),
    )
    rest = np.clip(1 - sum(regions.values()), 0, 1)
    regions["torso"] = rest
    along = np.clip((0.3 - h) / 0.3, 0, 1)
    return {"regions": regions, "along": along, "landmarks": {}}


def _flat(points, normals, body):
    """Flatten (..., 3) inputs and the body coordinates to (n, ...)."""
    p = np.asarray(points, np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    if body is None:
        body = geometric_regions(p, n)
    else:
        regions = {k: np.asarray(v, np.float64).reshape(-1) for k, v in body["regions"].items()}
        zero = np.zeros(len(p))
        body = {
            "regions": {k: regions.get(k, zero) for k in REGIONS},
            "along": np.asarray(body.get("along", zero), np.float64).reshape(-1),
            "landmarks": {
                k: np.asarray(v, np.float64) for k, v in body.get("landmarks", {}).items()
            },
        }
    return p, n, body, shape


def _near(p: np.ndarray, centre: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """Soft ball mask: 1 inside ``radius`` of ``centre``, fading over the next 30 %."""
    d = np.linalg.norm(p - np.asarray(centre), axis=-1)
    return _smoothstep(1.3 * radius, radius, d)


# ----------------------------------------------------------------------------------------
# Breed albedos


def _spots(p: np.ndarray, cell: float, r_lo: float, r_hi: float, seed: int) -> np.ndarray:
    """Soft round spots (0..1) at jittered centres of a 3D lattice, radii in cell units.

    Centres lie in [0.15, 0.85] of their cell and radii stay below 0.65, so only the 2 x 2 x 2
    cells on the point's side of its own cell can reach it.
    """
    q = p / cell
    base = np.floor(q).astype(np.int64)
    side = np.where(q - base < 0.5, -1, 1)
    out = np.zeros(len(p))
    for d in np.ndindex(2, 2, 2):
        c = base + side * np.array(d)
        jitter = np.stack([_hash01(c[:, 0], c[:, 1], c[:, 2], seed + k) for k in range(4)], -1)
        centre = c + 0.15 + 0.7 * jitter[:, :3]
        radius = r_lo + (r_hi - r_lo) * jitter[:, 3]
        dist = np.linalg.norm(q - centre, axis=-1)
        out = np.maximum(out, _smoothstep(radius, radius - 0.06, dist))
    return out


def _brown(p, n, body, seed):
    r = body["regions"]
    up = _dot(n, UP)
    top = _smoothstep(0.2, 0.9, up) * _smoothstep(0.55, 0.75, p[:, 1])  # the back
    dark = 1 - 0.28 * top * (1 - r["muzzle"]) - 0.2 * r["ear"] - 0.1 * r["muzzle"]
    col = RED_BROWN * dark[:, None]
    return col * (1 + 0.07 * fbm(p, 0.25, seed + 1))[:, None]


def _black_and_tan(p, n, body, seed):
    r, a, lm = body["regions"], body["along"], body["landmarks"]
    up = _dot(n, UP)
    wobble = 0.12 * fbm(p, 0.05, seed + 2)
    limbs = r["leg"] + r["paw"]
    tan = r["muzzle"] * (1 - 0.8 * _smoothstep(0.6, 0.9, up))  # sides and chin, dark bridge
    tan = np.maximum(tan, limbs * _smoothstep(0.2, 0.14, p[:, 1] + 0.05 * wobble))
    tan = np.maximum(tan, r["tail"] * _smoothstep(-0.2, -0.5, up) * _smoothstep(0.5, 0.3, a))
    spots = [("brow_l", 0.0, 0.032), ("brow_r", 0.0, 0.032)]
    spots += [("chest", 0.045, 0.055), ("chest", -0.045, 0.055)]  # two tan patches
    for key, dz, radius in spots:
        if key in lm:
            centre = lm[key] + np.array([0.0, 0.0, dz])
            tan = np.maximum(tan, _near(p, centre, radius * (1 + wobble)))
    t = _smoothstep(0.35, 0.65, tan + wobble)[:, None]
    return BLACK * (1 - t) + TAN * t


def _dalmatian(p, n, body, seed):
    r = body["regions"]
    limbs = r["leg"] + r["paw"] + r["muzzle"]
    big = _spots(p, 0.095, 0.2, 0.38, seed + 3)
    small = _spots(p, 0.055, 0.18, 0.34, seed + 4)
    ear = r["ear"] * _smoothstep(0.3, 0.5, value_noise(p, 0.05, seed + 5))
    s = np.clip(big * (1 - limbs) + small * limbs + ear, 0, 1)[:, None]
    return WHITE * (1 - s) + BLACK * s


def _basset(p, n, body, seed):
    r, a, lm = body["regions"], body["along"], body["landmarks"]
    up = _dot(n, UP)
    wobble = 0.15 * fbm(p, 0.08, seed + 6)
    saddle = r["torso"] * _smoothstep(-0.25, 0.15, up + wobble)
    saddle *= _smoothstep(-0.62, -0.5, p[:, 0]) * _smoothstep(0.5, 0.38, p[:, 0] + wobble)
    saddle = np.maximum(saddle, r["tail"] * _smoothstep(0.55, 0.35, a) * _smoothstep(0.0, 0.4, up))
    white = (r["leg"] + r["paw"]) * _smoothstep(0.36, 0.28, p[:, 1] + 0.2 * wobble)
    white = np.maximum(white, r["muzzle"])
    white = np.maximum(white, _smoothstep(-0.15, -0.45, up + wobble) * (1 - r["head"]))
    white = np.maximum(white, r["tail"] * _smoothstep(0.7, 0.8, a))
    if "chest" in lm:
        white = np.maximum(white, _near(p, lm["chest"], 0.13 * (1 + wobble)))
    if "brow_l" in lm and "brow_r" in lm:  # the blaze between the eyes, up the forehead
        mid = 0.5 * (lm["brow_l"] + lm["brow_r"])
        blaze = _smoothstep(0.03, 0.015, np.abs(p[:, 2] - mid[2])) * (r["head"] + r["muzzle"])
        white = np.maximum(white, blaze * _smoothstep(mid[0] - 0.12, mid[0] - 0.02, p[:, 0]))
    s = _smoothstep(0.4, 0.6, saddle)[:, None]
    w = _smoothstep(0.4, 0.6, white)[:, None]
    col = BASSET_TAN * (1 - s) + BLACK * s
    return col * (1 - w) + WHITE * w


def _tiger(p, n, body, seed):
    r, a = body["regions"], body["along"]
    up = _dot(n, UP)
    warp = 0.05 * fbm(p, 0.12, seed + 9)
    # stripes wrap around the body (bands across the spine), rings round legs and tail
    body_phase = 8.0 * (p[:, 0] + warp) + 0.8 * np.sin(7 * p[:, 1] + 3 * p[:, 0])
    leg_phase = 11.0 * (p[:, 1] + warp)
    tail_phase = 7.0 * (a + warp)
    head_phase = 14.0 * (p[:, 1] + 0.8 * np.abs(p[:, 2]) + warp)
    limb, tail = r["leg"] + r["paw"], r["tail"]
    head = r["head"] + r["ear"]
    trunk = np.clip(1 - limb - tail - head - r["muzzle"], 0, 1)
    wave = (
        trunk * np.cos(2 * np.pi * body_phase)
        + limb * np.cos(2 * np.pi * leg_phase)
        + tail * np.cos(2 * np.pi * tail_phase)
        + head * np.cos(2 * np.pi * head_phase)
    )
    # broad on the back, thinner lower down, varying along each stripe; breaks and forks
    width = (0.45 + 0.4 * _smoothstep(-0.3, 0.8, up)) * (0.6 + 0.8 * value_noise(p, 0.15, seed))
    edge = 1 - 0.6 * width
    stripe = _smoothstep(edge, edge + 0.1, wave + 0.25 * fbm(p, 0.06, seed + 11))
    stripe *= 1 - r["muzzle"] - r["paw"]
    belly = _smoothstep(-0.1, -0.5, up) * (1 - head)
    white = np.maximum(belly, r["muzzle"] * _smoothstep(0.5, 0.1, up))
    inner = np.sign(p[:, 2]) * n[:, 2]  # legs: the side facing the other legs
    white = np.maximum(white, limb * _smoothstep(-0.1, -0.5, inner))
    w = _smoothstep(0.35, 0.65, white + 0.2 * fbm(p, 0.06, seed + 10))[:, None]
    col = TIGER_ORANGE * (1 - w) + WHITE * w
    s = np.clip(stripe * (1 - w[:, 0]), 0, 1)[:, None]
    return col * (1 - s) + BLACK * s


_BREED_FUNCS = {
    "brown_dachshund": _brown,
    "black_dachshund": _black_and_tan,
    "dalmatian": _dalmatian,
    "basset": _basset,
    "tiger": _tiger,
}


def breed_albedo(
    breed: str, points: np.ndarray, normals: np.ndarray, body: dict | None = None, seed: int = 0
) -> np.ndarray:
    """Linear RGB fur albedo of a breed at surface points.

    - ``brown_dachshund``: red-brown, darker along the back, on the ears and the muzzle;
    - ``black_dachshund``: black with tan points (muzzle sides and chin, eyebrows, chest,
      lower legs and paws, under the tail root);
    - ``dalmatian``: white with round black spots, smaller on legs and muzzle, dark ears;
    - ``basset``: tricolour: white legs, muzzle, belly, chest, blaze and tail tip, black
      saddle on the back, tan head, ears and the rest;
    - ``tiger``: orange with black stripes wrapping around body, legs and tail, white belly
      and muzzle.

    Each has large-scale shading variation and per-clump variation of a few percent.

    Arguments
    ---------
    breed : str
        One of ``BREEDS``.
    points, normals : (..., 3) arrays
        Surface points and unit normals.
    body : dict, optional
        Body coordinates (see the module docstring); guessed from geometry if absent.
    seed : int
        Picks the noise.

    Returns
    -------
    (..., 3) float32 array in [0, 1]
    """
    check_breed(breed)
    p, n, b, shape = _flat(points, normals, body)
    col = _BREED_FUNCS[breed](p, n, b, seed) * clump_variation(p, seed)[:, None]
    return np.clip(col, 0, 1).astype(np.float32).reshape(shape + (3,))


# ----------------------------------------------------------------------------------------
# Visibility, wetness and drying


def _basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 0, 1.0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def directional_visibility(
    points: np.ndarray,
    direction: np.ndarray,
    occluders: np.ndarray,
    normals: np.ndarray | None = None,
    cell: float = 0.03,
) -> np.ndarray:
    """1 where a point is not hidden toward ``direction`` by the occluder points, else 0.

    A shadow map from the points: occluders are binned on a grid of ``cell`` across the
    direction, keeping the highest along it; a point is lit if it is within a bias of its
    bin's highest, so it does not shadow itself: ``cell (1.5 + 1.5 tan theta)``, at most
    ``6 cell``, with ``theta`` the angle between its normal and the direction (``2 cell``
    without normals).

    Arguments
    ---------
    points : (n, 3) array
    direction : (3,) array
        Toward the light (any length).
    occluders : (k, 3) array
        Samples of the whole surface (e.g. the mesh vertices, spacing below ``cell``).
    normals : (n, 3) array, optional
        Unit normals of the points, for the slope-scaled bias.
    cell : float
        Bin size.

    Returns
    -------
    (n,) float64 array of 0 and 1
    """
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    e1, e2 = _basis(d)
    o = np.asarray(occluders, np.float64)
    uo, vo, ho = _dot(o, e1), _dot(o, e2), _dot(o, d)
    u0, v0 = uo.min() - cell, vo.min() - cell
    nu = int((uo.max() - u0) / cell) + 2
    nv = int((vo.max() - v0) / cell) + 2
    top = np.full(nu * nv, -np.inf)
    key = ((uo - u0) / cell).astype(np.int64) * nv + ((vo - v0) / cell).astype(np.int64)
    np.maximum.at(top, key, ho)
    p = np.asarray(points, np.float64)
    iu = np.clip(((_dot(p, e1) - u0) / cell).astype(np.int64), 0, nu - 1)
    iv = np.clip(((_dot(p, e2) - v0) / cell).astype(np.int64), 0, nv - 1)
    if normals is None:
        bias = 2 * cell
    else:
        cos = np.clip(_dot(normals, d), 1e-3, 1)
        bias = cell * np.minimum(1.5 + 1.5 * np.sqrt(1 - cos * cos) / cos, 6)
    return (_dot(p, d) >= top[iu * nv + iv] - bias).astype(np.float64)


def sky_visibility(
    points: np.ndarray,
    normals: np.ndarray,
    occluders: np.ndarray | None = None,
    n_dirs: int = 24,
    cell: float = 0.03,
) -> np.ndarray:
    """How much of the sky a point sees: a cheap ambient-occlusion estimate.

    ``sum_d V(d) max(N.d, 0) / sum_d max(d.y, 0)`` over ``n_dirs`` directions spread over
    the upper hemisphere: 1 for an open, upward-facing point, 0 for one facing the ground
    or hidden under the body.

    Arguments
    ---------
    points, normals : (..., 3) arrays
    occluders : (k, 3) array, optional
        Samples of the whole surface (default: the points themselves).
    n_dirs : int
        Sky directions.
    cell : float
        Shadow-map bin size (``directional_visibility``).

    Returns
    -------
    (...) float64 array in [0, 1]
    """
    p = np.asarray(points, np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    occ = p if occluders is None else np.asarray(occluders, np.float64).reshape(-1, 3)
    i = np.arange(n_dirs) + 0.5
    y = 1 - i / n_dirs  # uniform in solid angle over the upper hemisphere
    phi = i * np.pi * (3 - np.sqrt(5))
    rad = np.sqrt(1 - y * y)
    dirs = np.stack([rad * np.cos(phi), y, rad * np.sin(phi)], -1)
    total = np.zeros(len(p))
    for d in dirs:
        w = np.clip(_dot(n, d), 0, None)
        total += w * directional_visibility(p, d, occ, n, cell)
    return np.clip(total / dirs[:, 1].sum(), 0, 1).reshape(shape)


def _flat_samples(points, normals, occluders):
    """Points, normals and occluders as ``(k, 3)`` float64, and the points' leading shape."""
    p = np.asarray(points, np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    occ = p if occluders is None else np.asarray(occluders, np.float64).reshape(-1, 3)
    return p, n, occ, shape


def _height01(p: np.ndarray, occ: np.ndarray) -> np.ndarray:
    lo, hi = occ[:, 1].min(), occ[:, 1].max()
    return np.clip((p[:, 1] - lo) / max(hi - lo, 1e-12), 0, 1)


def rain_wetness(
    points: np.ndarray,
    normals: np.ndarray,
    body: dict | None = None,
    occluders: np.ndarray | None = None,
    seed: int = 0,
) -> np.ndarray:
    """The rain wetness map: dark (0) wets first, white (1) last (SPEC 5.2).

    Rain falls from above: what is high, faces up and sees the sky gets wet first (the
    back, the top of the head and the ears); the belly, the inside of the legs and what
    is under the body last. ``exposure = 0.4 height + 0.35 max(N.y, 0) + 0.25 sky``,
    map ``= 1 - exposure`` stretched over [0, 1], with a little smooth noise (the water
    runs in rivulets).

    Arguments
    ---------
    points, normals : (..., 3) arrays
    body : dict, optional
        Unused today (the rule needs no body knowledge); accepted for symmetry.
    occluders : (k, 3) array, optional
        Samples of the whole surface for the sky term (default: the points).
    seed : int

    Returns
    -------
    (...) float32 array in [0, 1]
    """
    del body
    p, n, occ, shape = _flat_samples(points, normals, occluders)
    sky = sky_visibility(p, n, occ)
    exposure = 0.4 * _height01(p, occ) + 0.35 * np.clip(_dot(n, UP), 0, None) + 0.25 * sky
    m = 1 - (exposure - 0.1) / 0.8 + 0.06 * fbm(p, 0.1, seed + 21)
    return np.clip(m, 0, 1).astype(np.float32).reshape(shape)


def sun_drying(
    points: np.ndarray,
    normals: np.ndarray,
    sun: tuple | list | np.ndarray = (0.35, 1.0, 0.25),
    body: dict | None = None,
    occluders: np.ndarray | None = None,
    seed: int = 0,
) -> np.ndarray:
    """The sun drying map: white (1) dries first, dark (0) last (SPEC 5.2, revision 2).

    While the animal dries, ``fu`` falls from 1 to 0 and the drying map is read exactly
    like a wetness map (``jaxfur.model.local_wetness(..., drying=True)``): a region of
    value ``m`` is fully wet until ``fu`` falls below ``1 - onset(m)``, so white (onset 1)
    is the first to be dry and black follows ``fu``. The sun dries first where its rays
    hit (the thesis, 3.2.2): large ``N.S``, not in the body's shadow, is white; the
    shadowed side and the belly stay wet longest (dark).
    ``map = 0.85 lit + 0.15 height`` with ``lit = max(N.S, 0) V_sun``, plus a little
    smooth noise.

    Arguments
    ---------
    points, normals : (..., 3) arrays
    sun : (3,) sequence
        Direction toward the sun (any length).
    body : dict, optional
        Unused today; accepted for symmetry.
    occluders : (k, 3) array, optional
        Samples of the whole surface for the shadow (default: the points).
    seed : int

    Returns
    -------
    (...) float32 array in [0, 1]
    """
    del body
    p, n, occ, shape = _flat_samples(points, normals, occluders)
    s = np.asarray(sun, np.float64)
    length = float(np.linalg.norm(s)) if s.shape == (3,) else 0.0
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"sun = {sun!r}: expected a non-zero, finite direction [x, y, z]")
    s = s / length
    lit = np.clip(_dot(n, s), 0, None) * directional_visibility(p, s, occ, n)
    m = 0.85 * lit + 0.15 * _height01(p, occ) + 0.05 * fbm(p, 0.1, seed + 31)
    return np.clip(m, 0, 1).astype(np.float32).reshape(shape)
