"""Explicit hair strands on a triangle mesh: roots, tangents, clumps and B-spline curves.

Pure NumPy (and SciPy's k-d tree for clumps). The strands follow what jaxfur shades: each
root's normal and combing direction are the barycentric interpolation of the vertex values
(as the G-buffer pass interpolates them), and each strand leaves the skin along jaxfur's
combed tangent ``T = normalize(c - (c.N) N + lift N)`` (docs/model.md R20).
"""

from __future__ import annotations

import numpy as np

CONTROL_POINTS = 5  # per strand: a phantom point, root, middle, tip, a phantom point
CLUMP_SIZE = 8  # strands per wet clump, on average


def triangle_areas(positions, faces) -> np.ndarray:
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    return 0.5 * np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1)


def sample_roots(positions, faces, density: float, rng: np.random.Generator):
    """A Poisson process of ``density`` roots per unit area on the mesh (Goldman's
    assumption, thesis 3.1.2): the count is Poisson(area x density), each root picks a
    triangle with probability proportional to its area and a uniform point in it.

    Returns
    -------
    tri : (n,) int64
        Triangle of each root.
    bary : (n, 3) float64
        Barycentric coordinates of each root in its triangle.
    """
    area = triangle_areas(positions, faces)
    n = int(rng.poisson(area.sum() * density))
    tri = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    return tri, bary


def interpolate(values, faces, tri, bary) -> np.ndarray:
    """Per-vertex ``values`` (m, k) at the points (tri, bary): (n, k)."""
    v = np.asarray(values, np.float64)
    f = np.asarray(faces, np.int64)[tri]
    return np.einsum("nj,njk->nk", bary, v[f])


def _normalize(v, fallback, min_length):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > min_length, v / np.maximum(n, 1e-300), fallback)


def comb_tangent(N, comb, lift: float) -> np.ndarray:
    """NumPy twin of ``comb_tangent`` in shaders/gbuffer.frag: project the combing
    direction on the tangent plane (where it is shorter than 1e-3, ``T = N``), then lift
    it by ``lift N`` and normalise. ``N`` (n, 3), ``comb`` (n, 3) or (3,)."""
    N = _normalize(np.asarray(N, np.float64), np.array([0.0, 0.0, 1.0]), 1e-12)
    c = np.broadcast_to(np.asarray(comb, np.float64), N.shape)
    t = c - np.sum(c * N, axis=-1, keepdims=True) * N
    t = _normalize(t, N, 1e-3)
    return _normalize(t + lift * N, N, 1e-12)


def grow(
    roots,
    T,
    length: float,
    rb: float,
    rt: float,
    clump: float = 0.0,
    rng: np.random.Generator | None = None,
):
    """Cubic B-spline strands: from each root along ``T``, ``length`` long (the control
    polygon), radius ``rb`` at the root tapering linearly to ``rt`` at the tip.

    With ``clump`` > 0 (wet), the strands are grouped around random clump centres
    (``CLUMP_SIZE`` strands each on average, nearest centre) and each strand's second half
    turns toward its centre strand's tip, ``clump`` of the way: the tips gather, the roots
    stay. The phantom end points make the uniform B-spline start exactly at the root and
    end exactly at the tip, with radii ``rb`` and ``rt`` there.

    Returns
    -------
    points : (n, 5, 3) float64
    radii : (n, 5) float64
    """
    roots = np.asarray(roots, np.float64)
    T = np.asarray(T, np.float64)
    half = 0.5 * length
    mid = roots + half * T
    tip = mid + half * T
    if clump > 0 and len(roots) > 1:
        from scipy.spatial import cKDTree

        rng = rng or np.random.default_rng(0)
        k = max(1, len(roots) // CLUMP_SIZE)
        centres = rng.choice(len(roots), size=k, replace=False)
        dist, idx = cKDTree(roots[centres]).query(roots)
        target = tip + clump * (tip[centres][idx] - tip)
        near = (dist < 2 * length)[:, None]  # never across a gap of the body
        d = _normalize(target - mid, T, 1e-12)
        tip = np.where(near, mid + half * d, tip)
    points = np.stack([2 * roots - mid, roots, mid, tip, 2 * tip - mid], axis=1)
    rm = 0.5 * (rb + rt)
    radii = np.broadcast_to(np.array([2 * rb - rm, rb, rm, rt, 2 * rt - rm]), (len(roots), 5))
    if radii[0, -1] <= 0:
        raise ValueError(f"rt = {rt} is too small against rb = {rb} (need 3 rt > rb)")
    return points, radii.copy()


def bspline(points, u):
    """Uniform cubic B-spline of the 5-point strands at global parameter ``u`` in [0, 1]
    (0 = root, 1 = tip); ``points`` (n, 5, k). Returns (n, k)."""
    s = np.clip(np.asarray(u, np.float64), 0, 1) * 2  # two segments
    seg = np.minimum(s.astype(int), 1)
    t = s - seg
    b = np.array([(1 - t) ** 3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3])
    b = b / 6
    p = np.asarray(points, np.float64)
    return sum(b[j] * p[:, seg + j] for j in range(4))


def write_curves(path: str, points, radii) -> None:
    """The text format of Mitsuba's ``bsplinecurve``: ``x y z radius`` per control point,
    a blank line between strands."""
    a = np.concatenate([points, radii[..., None]], axis=-1).reshape(len(points), -1)
    row = "%.8g %.8g %.8g %.8g\n" * CONTROL_POINTS + "\n"
    with open(path, "w") as fh:
        for i in range(0, len(a), 4096):
            fh.write("".join(row % tuple(r) for r in a[i : i + 4096]))


__all__ = [
    "CLUMP_SIZE",
    "CONTROL_POINTS",
    "bspline",
    "comb_tangent",
    "grow",
    "interpolate",
    "sample_roots",
    "triangle_areas",
    "write_curves",
]
