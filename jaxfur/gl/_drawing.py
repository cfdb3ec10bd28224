"""How a pass draws a mesh on llvmpipe: triangle order, back-face culling, what to clear.

On llvmpipe a triangle costs its setup and binning at any size (the dog's 22.5k front
faces take ~4.5 ms a frame at 64^2, 0.5 ms with nothing drawn), its fragments are shaded
in whole 4 x 4 blocks, and a triangle hidden by the depth test still costs much of its
shading. So a mesh of small triangles (the dog: ~8 samples a triangle at 1024^2) costs per
triangle drawn: drawing nearest first (``NearestFirst``) lets the depth test reject what
is behind, culling (``BackFaceCulling``) leaves out the half that faces away, and
``ClearRegion`` clears only the part of the targets the mesh can reach.
"""

from __future__ import annotations

import numpy as np

from ..scene._camera import Camera
from ..scene._mesh import Mesh


def closed_outward(mesh: Mesh) -> bool:
    """Whether ``mesh`` is a closed surface wound outward: its vertices merged by position
    (seams repeat them), every directed edge once and its reverse once (closed, consistent
    winding, no edge shared by more than two triangles), a positive signed volume
    (counter-clockwise seen from outside: OpenGL's front faces)."""
    _, ids = np.unique(np.asarray(mesh.positions), axis=0, return_inverse=True)
    f = ids.reshape(-1)[np.asarray(mesh.faces)].astype(np.int64)
    if len(f) == 0 or np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return False
    n = int(f.max()) + 1
    a, b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
    edges = np.sort(a * n + b)
    if np.any(edges[1:] == edges[:-1]):  # a directed edge twice: not consistently wound
        return False
    if not np.array_equal(edges, np.sort(b * n + a)):  # an edge without its reverse: open
        return False
    v = np.asarray(mesh.positions, np.float64)[np.asarray(mesh.faces)]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) > 0


def _clip_coordinates(mesh: Mesh, camera: Camera) -> np.ndarray:
    """``(n, 4)`` float64 clip coordinates of the vertices: ``view_proj @ (p, 1)``, summed
    column by column (no BLAS product, whose threads spin on after it returns and take the
    core a compile running alongside needs)."""
    p = np.asarray(mesh.positions, np.float64)
    m = camera.view_proj()
    return p[:, :1] * m[:, 0] + p[:, 1:2] * m[:, 1] + p[:, 2:3] * m[:, 2] + m[:, 3]


def beyond_near_plane(mesh: Mesh, camera: Camera) -> bool:
    """Whether every vertex of ``mesh`` lies beyond ``camera``'s near plane: then no
    triangle is clipped by it, and the eye is outside any closed surface the mesh forms
    (a surface around the eye has points behind it)."""
    clip = _clip_coordinates(mesh, camera)
    return bool(np.all(clip[:, 2] > -clip[:, 3]))


class BackFaceCulling:
    """Whether a pass may cull back faces, camera by camera: only a one-sided scene whose
    mesh is ``closed_outward``, seen from a camera with the whole mesh
    ``beyond_near_plane``. From outside a closed surface every back face is behind a front
    face, so culling can only change samples where a back face won a depth tie with the
    front face at a silhouette (the module's docstring says why it pays).

    Arguments
    ---------
    mesh
        The mesh drawn.
    two_sided
        The scene's ``two_sided`` (an open surface: its back faces are seen).
    wanted
        ``False``: never cull.
    """

    def __init__(self, mesh: Mesh, two_sided: bool, wanted: bool):
        self.mesh = mesh
        self.possible = bool(wanted) and not two_sided and closed_outward(mesh)
        self.on, self._camera = False, None  # the last camera's answer, and that camera

    def update(self, camera: Camera) -> bool:
        """Whether to cull for ``camera`` (also kept in ``on``)."""
        if self.possible and camera != self._camera:
            self.on, self._camera = beyond_near_plane(self.mesh, camera), camera
        return self.on


# Rows of samples per band of ClearRegion (each band is cleared as its own rectangle).
CLEAR_BAND = 32


def screen_bands(mesh: Mesh, camera: Camera, size: tuple[int, int], band: int = CLEAR_BAND):
    """The samples of the grid ``size`` that ``mesh`` can cover seen by ``camera``, band
    by band of ``band`` rows (from the bottom), conservatively: in each band, from the
    leftmost to the rightmost projected bounding box (a sample of margin around it) of the
    triangles that reach the band. Returns ``(x0, x1)``, two ``(n_bands,)`` integer arrays
    (``x0 >= x1`` where no triangle reaches the band), or ``None`` (any sample) where a
    vertex is not beyond the near plane (a clipped triangle can reach anywhere)."""
    clip = _clip_coordinates(mesh, camera)
    if not np.all(clip[:, 2] > -clip[:, 3]):
        return None
    w, h = size
    xy = ((clip[:, :2] / clip[:, 3:]) * 0.5 + 0.5) * (w, h)
    f = np.asarray(mesh.faces, np.int64)
    # the corners in samples, origin bottom left (np.take: a tenth of xy[f[:, 0]]'s time)
    a, b, c = (np.take(xy, f[:, k], axis=0) for k in range(3))
    lo = np.floor(np.minimum(np.minimum(a, b), c)) - 1  # (n, 2), (an axis-1 min of (n, 3, 2)
    hi = np.ceil(np.maximum(np.maximum(a, b), c)) + 1  # was 15 ms of 22 for the dog)
    n_bands = -(-h // band)
    first = np.clip(lo[:, 1] // band, 0, n_bands - 1).astype(np.int64)
    last = np.clip(hi[:, 1] // band, 0, n_bands - 1).astype(np.int64)
    keys, los, his = [], [], []
    for k in range(int((last - first).max(initial=0)) + 1):  # triangles span a band or two
        m = first + k <= last
        keys.append(first[m] + k)
        los.append(lo[m, 0])
        his.append(hi[m, 0])
    key = np.concatenate(keys)
    order = np.argsort(key, kind="stable")  # (a sort and reduceat: ufunc.at is slow)
    key = key[order]
    starts = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
    x0, x1 = np.full(n_bands, float(w)), np.zeros(n_bands)
    x0[key[starts]] = np.minimum.reduceat(np.concatenate(los)[order], starts)
    x1[key[starts]] = np.maximum.reduceat(np.concatenate(his)[order], starts)
    return np.clip(x0, 0, w).astype(np.int64), np.clip(x1, 0, w).astype(np.int64)


class ClearRegion:
    """The parts of a pass's render targets to clear each frame: what the mesh can cover
    from this frame's camera and what it covered from the last frame's (``screen_bands``,
    band by band); the rest is still clear from an earlier frame (the first frame clears
    everything). Nothing but the mesh may be drawn into the targets. (Clearing a 1024^2
    float32 target is a visible share of a frame on llvmpipe; the dog covers a fifth.)

    Arguments
    ---------
    mesh
        The mesh the pass draws.
    size
        The targets' size ``(w, h)``.
    """

    def __init__(self, mesh: Mesh, size: tuple[int, int]):
        self.mesh, self.size = mesh, size
        self._camera, self._bands = None, None
        self._last = None  # the last frame's bands; None: everything to clear

    def update(self, camera: Camera) -> list[tuple[int, int, int, int]] | None:
        """The viewports ``(x, y, w, h)`` to clear for a frame from ``camera`` (``None``:
        all of the targets)."""
        if camera != self._camera:
            self._camera, self._bands = camera, screen_bands(self.mesh, camera, self.size)
        now, last = self._bands, self._last
        self._last = now
        if now is None or last is None:
            return None
        x0, x1 = np.minimum(now[0], last[0]), np.maximum(now[1], last[1])
        w, h = self.size
        out = []
        for b in np.nonzero(x1 > x0)[0].tolist():
            y = b * CLEAR_BAND
            out.append((int(x0[b]), y, int(x1[b] - x0[b]), min(CLEAR_BAND, h - y)))
        return out


def clear_targets(fbo, region: list | None) -> None:
    """Clear ``fbo`` (colour 0, depth 1) where ``region`` says (``ClearRegion.update``)."""
    if region is None:
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        return
    for viewport in region:
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0, viewport=viewport)


def draw_mesh(ctx, vao, nearest_first, culling: BackFaceCulling, camera: Camera) -> None:
    """Draw a mesh's vertex array for ``camera``: nearest first (``nearest_first``, or the
    mesh's order where ``None``), without the back faces where ``culling`` allows (left
    out of the index buffer, and culled in GL: counter-clockwise is front)."""
    culls = culling.update(camera)
    n = None
    if nearest_first is not None:
        nearest_first.update(camera, cull=culls)
        n = 3 * nearest_first.count
    if culls:
        ctx.enable(ctx.CULL_FACE)
    vao.render(vertices=-1 if n is None else n)
    ctx.disable(ctx.CULL_FACE)


# Triangles per run that NearestFirst keeps in the mesh's order: whole runs are sorted, so
# neighbouring triangles stay together (their shared vertices are shaded once) and a sort
# is over n / RUN keys.
NEAREST_FIRST_RUN = 32


# NearestFirst's culling leaves out a triangle only where the eye is at least this far
# (the sine of the angle between the triangle's plane and the ray to its first vertex)
# behind its plane; nearer edge-on ones stay for the rasteriser's own culling to decide.
BACK_FACE_MARGIN = 1e-4


class NearestFirst:
    """A mesh's index buffer kept nearest first for the current camera.

    Drawn in that order, the depth test rejects most hidden fragments before they are
    shaded (or written). The triangles go in runs of ``NEAREST_FIRST_RUN`` consecutive ones
    (the mesh's own order inside a run), the runs sorted by their nearest centroid's depth
    along the view direction (a stable sort); ``update`` re-sorts only when the camera has
    moved. The depth test still decides every sample: only exact depth ties could resolve
    to another triangle.

    With ``update(camera, cull=True)`` the triangles seen from behind (by more than
    ``BACK_FACE_MARGIN``) are left out of the buffer, so the rasteriser does not even
    assemble them; the caller culls back faces in GL too (the same decision, so the same
    image) and draws ``count`` triangles.

    Arguments
    ---------
    mesh
        The mesh whose ``faces`` are in ``ibo``.
    ibo
        Its index buffer (``upload_surface``'s), rewritten in place.
    """

    def __init__(self, mesh: Mesh, ibo):
        self.ibo = ibo
        self.faces = np.ascontiguousarray(mesh.faces, np.uint32)
        n, k = len(self.faces), NEAREST_FIRST_RUN
        runs = -(-n // k)
        self.runs = np.full(runs * k, -1, np.int64)  # (runs, k) face numbers, -1 padding
        self.runs[:n] = np.arange(n)
        self.runs = self.runs.reshape(runs, k)
        v = np.asarray(mesh.positions, np.float64)[self.faces]  # (n_faces, 3, 3)
        c = mesh.positions[self.faces].mean(axis=1)  # (n_faces, 3) centroids
        self.centroids = np.concatenate([c, np.repeat(c[-1:], runs * k - n, axis=0)])
        self.first = v[:, 0]  # each triangle's plane: a point and the winding's normal
        self.normal = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        self.count = n  # triangles in the buffer
        self.key = None  # the (eye, target, cull) the buffer is sorted for

    def update(self, camera: Camera, cull: bool = False) -> None:
        """Sort for ``camera`` (nothing to do if it has not moved since the last sort); with
        ``cull``, without the triangles it sees from behind."""
        key = (tuple(camera.eye), tuple(camera.target), bool(cull))
        if key == self.key:
            return
        eye = np.asarray(camera.eye, np.float32)
        forward = np.asarray(camera.target, np.float32) - eye
        depth = ((self.centroids - eye) @ forward).reshape(self.runs.shape).min(axis=1)
        order = self.runs[np.argsort(depth, kind="stable")].ravel()
        order = order[order >= 0]
        if cull:
            ray = np.asarray(camera.eye, np.float64) - self.first
            facing = np.einsum("ij,ij->i", ray, self.normal)
            scale = np.linalg.norm(ray, axis=1) * np.linalg.norm(self.normal, axis=1)
            order = order[(facing >= -BACK_FACE_MARGIN * scale)[order]]
        self.ibo.write(self.faces[order].tobytes())
        self.count = len(order)
        self.key = key


__all__ = [
    "BackFaceCulling",
    "ClearRegion",
    "NearestFirst",
    "beyond_near_plane",
    "clear_targets",
    "closed_outward",
    "draw_mesh",
    "screen_bands",
]
