"""The G-buffer pass: rasterise a mesh with moderngl into packed float render targets.

Targets: 0 = normal + coverage, 1 = tangent, 2 = view, 3 = albedo + wetness map,
4 = tangent map + drying map. ``rasterize`` reads them back into the planar ``GBuffer``;
the realtime renderer shades them where they are.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..model._gbuffer import GBuffer
from ..model._tangents import DEFAULT_LIFT
from ..scene._camera import Camera
from ..scene._mesh import Mesh
from ._context import gl_context
from ._program import gbuffer_sources

# Render-target format of the G-buffer: float32, as the JAX side reads it back. (float16
# targets were measured too: 57.7 vs 58.7 ms a 1024^2 frame, not worth the precision.)
GBUFFER_DTYPE = "f4"


def _texture(ctx, img: np.ndarray, unit: int):
    img = np.asarray(img, np.float32)
    if img.ndim == 3 and img.shape[2] == 3:  # RGBA texels: llvmpipe filters them faster
        img = np.concatenate([img, np.ones_like(img[..., :1])], axis=2)  # (shaders read .rgb)
    comps = 1 if img.ndim == 2 else img.shape[2]
    h, w = img.shape[:2]
    # image row 0 is the top; GL's texture row 0 is v = 0 (bottom)
    tex = ctx.texture((w, h), comps, np.ascontiguousarray(img[::-1]).tobytes(), dtype="f4")
    tex.filter = (ctx.LINEAR, ctx.LINEAR)
    tex.repeat_x = tex.repeat_y = True
    tex.use(unit)
    return tex


def _per_vertex(values, mesh: Mesh, what: str) -> bool:
    """Whether a wetness or drying map is given per vertex (``(n,)``) rather than as an
    image; a 1-D array of another length is an error."""
    if values is None or np.ndim(values) != 1:
        return False
    if len(values) != len(mesh.positions):
        raise ValueError(
            f"per-vertex {what} map of {len(values)} values for a mesh of "
            f"{len(mesh.positions)} vertices"
        )
    return True


def surface_flags(mesh: Mesh, wetness, tangent_map, drying, two_sided: bool, skin=None) -> dict:
    """The surface stage's shader flags (gbuffer.frag's; forward.frag shares its code)."""
    return {
        "HAS_SKIN": skin is not None,
        "HAS_WETNESS": wetness is not None,
        "HAS_TANGENT_MAP": tangent_map is not None,
        "HAS_DRYING": drying is not None,
        "TWO_SIDED": bool(two_sided),
        "VERTEX_WETNESS": _per_vertex(wetness, mesh, "wetness"),
        "VERTEX_DRYING": _per_vertex(drying, mesh, "drying"),
    }


def upload_surface(ctx, own, prog, mesh: Mesh, flags: dict, maps: tuple, lift: float, names):
    """The surface stage's inputs on the GPU, for ``prog``: the ``maps`` (albedo, wetness,
    tangent map, drying, skin; ``None`` where absent; a per-vertex wetness or drying map
    goes into the vertex buffer instead of a texture; a ``(3,)`` albedo or skin is a
    uniform colour) bound to the sampler uniforms ``names`` (in the same order), ``lift``,
    and the mesh's vertex and index buffers. ``own`` registers every GL object made.

    Returns ``(textures, vbo, ibo)``: the ``(unit, texture)`` pairs to bind before drawing
    and the buffers (for ``mesh_vertex_array``).
    """
    albedo, wetness, tangent_map, drying, skin = maps
    uniform = lambda c: np.broadcast_to(np.asarray(c, np.float32), (2, 2, 3))  # noqa: E731
    images = (
        uniform(albedo) if np.ndim(albedo) == 1 else albedo,
        None if flags["VERTEX_WETNESS"] else wetness,  # else an attribute
        tangent_map,
        None if flags["VERTEX_DRYING"] else drying,
        uniform(skin) if skin is not None and np.ndim(skin) == 1 else skin,
    )
    textures = []
    for unit, (name, img) in enumerate((k, v) for k, v in zip(names, images) if v is not None):
        textures.append((unit, own(_texture(ctx, img, unit))))
        if name in prog:
            prog[name].value = unit
    if "lift" in prog:
        prog["lift"].value = float(lift)
    n = len(mesh.positions)
    combs = mesh.combs if mesh.combs is not None else np.zeros_like(mesh.positions)
    uvs = mesh.uvs if mesh.uvs is not None else np.zeros((n, 2), np.float32)
    vmaps = np.zeros((n, 2), np.float32)
    for i, key in enumerate(("VERTEX_WETNESS", "VERTEX_DRYING")):
        if flags[key]:
            vmaps[:, i] = (wetness, drying)[i]
    vertices = np.hstack([mesh.positions, mesh.normals, uvs, combs, vmaps]).astype("f4")
    vbo = own(ctx.buffer(vertices.tobytes()))
    ibo = own(ctx.buffer(np.ascontiguousarray(mesh.faces, np.uint32).tobytes()))
    return textures, vbo, ibo


def mesh_vertex_array(ctx, prog, vbo, ibo):
    """``prog``'s vertex array over ``upload_surface``'s buffers (unused inputs skipped)."""
    layout = (vbo, "3f 3f 2f 3f 2f", "in_position", "in_normal", "in_uv", "in_comb", "in_maps")
    return ctx.vertex_array(prog, [layout], ibo, skip_errors=True)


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


def beyond_near_plane(mesh: Mesh, camera: Camera) -> bool:
    """Whether every vertex of ``mesh`` lies beyond ``camera``'s near plane: then no
    triangle is clipped by it, and the eye is outside any closed surface the mesh forms
    (a surface around the eye has points behind it)."""
    p = np.column_stack([np.asarray(mesh.positions, np.float64), np.ones(len(mesh.positions))])
    clip = p @ camera.view_proj().T
    return bool(np.all(clip[:, 2] > -clip[:, 3]))


# Triangles per run that NearestFirst keeps in the mesh's order: whole runs are sorted, so
# neighbouring triangles stay together (their shared vertices are shaded once) and a sort
# is over n / RUN keys.
NEAREST_FIRST_RUN = 32


class BackFaceCulling:
    """Whether a pass may cull back faces, camera by camera: only a one-sided scene whose
    mesh is ``closed_outward``, seen from a camera with the whole mesh
    ``beyond_near_plane``. From outside a closed surface every back face is behind a front
    face, so culling can only change samples where a back face won a depth tie with the
    front face at a silhouette. (llvmpipe shades whole 4 x 4 blocks of every triangle it
    rasterises, hidden or not: a mesh of small triangles costs per triangle drawn.)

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
    p = np.column_stack([np.asarray(mesh.positions, np.float64), np.ones(len(mesh.positions))])
    clip = p @ camera.view_proj().T
    if not np.all(clip[:, 2] > -clip[:, 3]):
        return None
    w, h = size
    xy = ((clip[:, :2] / clip[:, 3:]) * 0.5 + 0.5) * (w, h)
    tri = xy[np.asarray(mesh.faces)]  # (n, 3, 2) samples, origin bottom left
    lo, hi = np.floor(tri.min(axis=1)) - 1, np.ceil(tri.max(axis=1)) + 1
    n_bands = -(-h // band)
    first = np.clip(lo[:, 1] // band, 0, n_bands - 1).astype(np.int64)
    last = np.clip(hi[:, 1] // band, 0, n_bands - 1).astype(np.int64)
    x0, x1 = np.full(n_bands, float(w)), np.zeros(n_bands)
    for k in range(int((last - first).max(initial=0)) + 1):  # triangles span a band or two
        m = first + k <= last
        np.minimum.at(x0, first[m] + k, lo[m, 0])
        np.maximum.at(x1, first[m] + k, hi[m, 0])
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


class GBufferPass:
    """Program, mesh buffers, texture maps and render targets of the G-buffer pass.

    Arguments
    ---------
    mesh, camera
        What to draw and from where.
    albedo
        ``(h, w, 3)`` linear texture (row 0 at the top) or ``(3,)`` uniform colour.
    skin
        The skin colour, as ``albedo`` (SPEC 3, 3.16), or ``None``: the skin is the albedo.
    wetness, tangent_map, drying
        Optional ``(h, w)`` / ``(h, w, 3)`` maps, linear values in [0, 1]; ``wetness`` and
        ``drying`` may also be ``(n,)`` per-vertex values (one per mesh vertex),
        interpolated across each triangle (meshes without UVs too).
    lift
        SPEC 4's lift of the combed tangent along ``N``.
    two_sided
        Flip ``N`` toward the eye where it faces away (an open mesh). Closed meshes are
        shaded one-sided (the default, SPEC 4): there ``E.N <= 0`` gives ``alpha_f = 1``.
    scale
        Render targets at ``scale`` x the camera's resolution (SSAA).
    order
        Draw the triangles nearest first (``NearestFirst``; the realtime renderer's
        choice); by default in the mesh's order.
    cull
        Leave out back faces where that cannot uncover anything (``BackFaceCulling``;
        ``preview``'s choice); by default every triangle is drawn.
    ctx
        The moderngl context to use (default: ``gl_context()``).

    Owns every GL object it makes: ``release()`` (or leaving a ``with`` block) frees them.
    """

    def __init__(
        self,
        mesh: Mesh,
        camera: Camera,
        albedo,
        *,
        wetness=None,
        tangent_map=None,
        drying=None,
        skin=None,
        lift: float = DEFAULT_LIFT,
        two_sided: bool = False,
        scale: int = 1,
        order: bool = False,
        cull: bool = False,
        ctx=None,
    ):
        self.ctx = ctx or gl_context()
        self.two_sided, self.order = bool(two_sided), bool(order)
        self.culling = BackFaceCulling(mesh, self.two_sided, cull)
        self.camera, self.scale = camera, scale
        self.has = {
            "skin": skin is not None,
            "wetness": wetness is not None,
            "tangent_map": tangent_map is not None,
            "drying": drying is not None,
        }
        self._owned = []  # every GL object made here, released in reverse order
        try:
            self._build(mesh, albedo, wetness, tangent_map, drying, skin, lift)
        except BaseException:
            self.release()  # nothing half-made is left behind
            raise

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def _build(self, mesh, albedo, wetness, tangent_map, drying, skin, lift) -> None:
        ctx = self.ctx
        flags = surface_flags(mesh, wetness, tangent_map, drying, self.two_sided, skin)
        vert, frag = gbuffer_sources(tuple(k for k, on in flags.items() if on))
        self.prog = self._own(ctx.program(vertex_shader=vert, fragment_shader=frag))
        self.maps, self.vbo, self.ibo = upload_surface(
            ctx,
            self._own,
            self.prog,
            mesh,
            flags,
            (albedo, wetness, tangent_map, drying, skin),
            lift,
            ("albedo_map", "wetness_map", "tangent_map", "drying_map", "skin_map"),
        )
        self.vao = self._own(mesh_vertex_array(ctx, self.prog, self.vbo, self.ibo))
        self.nearest_first = NearestFirst(mesh, self.ibo) if self.order else None
        w, h = self.size
        # the tangent map + drying map target only when the scene has one of them, then the
        # skin target when it has a skin colour (gbuffer.frag's locations 4 and 5)
        self.has_td = tangent_map is not None or drying is not None
        self.n_targets = 4 + self.has_td + (skin is not None)
        self.targets = [
            self._own(ctx.texture((w, h), 4, dtype=GBUFFER_DTYPE)) for _ in range(self.n_targets)
        ]
        for t in self.targets:
            t.filter = (ctx.NEAREST, ctx.NEAREST)
        self.depth = self._own(ctx.depth_renderbuffer((w, h)))
        self.fbo = self._own(
            ctx.framebuffer(color_attachments=self.targets, depth_attachment=self.depth)
        )
        self.clearing = ClearRegion(mesh, (w, h))

    def __enter__(self) -> GBufferPass:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width * self.scale, self.camera.height * self.scale

    def draw(self, camera: Camera | None = None) -> None:
        """Rasterise into the render targets (with ``camera``: from there, same image size)."""
        if camera is not None:
            if (camera.width, camera.height) != (self.camera.width, self.camera.height):
                raise ValueError("GBufferPass.draw: the camera's image size cannot change")
            self.camera = camera
        ctx = self.ctx
        for unit, tex in self.maps:
            tex.use(unit)
        self.prog["view_proj"].write(self.camera.view_proj().T.astype("f4").tobytes())
        self.prog["eye"].value = tuple(float(x) for x in self.camera.eye)
        self.fbo.use()
        clear_targets(self.fbo, self.clearing.update(self.camera))
        ctx.enable(ctx.DEPTH_TEST)
        draw_mesh(ctx, self.vao, self.nearest_first, self.culling, self.camera)
        ctx.disable(ctx.DEPTH_TEST)

    def read(self) -> GBuffer:
        """The render targets as a planar ``GBuffer`` (row 0 at the top)."""
        w, h = self.size
        planes = [
            np.frombuffer(
                self.fbo.read(components=4, attachment=i, dtype="f4"), np.float32
            ).reshape(h, w, 4)[::-1]
            for i in range(self.n_targets)
        ]
        planar = lambda a: jnp.asarray(np.ascontiguousarray(a.transpose(2, 0, 1)))  # noqa: E731
        n, t, e, aw = planes[:4]
        td = planes[4] if self.has_td else None
        sk = planes[-1] if self.has["skin"] else None
        return GBuffer(
            normal=planar(n[..., :3]),
            tangent=planar(t[..., :3]),
            view=planar(e[..., :3]),
            albedo=planar(aw[..., :3]),
            mask=jnp.asarray(n[..., 3] > 0.5),
            wetness=jnp.asarray(np.clip(aw[..., 3], 0, 1)) if self.has["wetness"] else None,
            tangent_map=planar(td[..., :3]) if self.has["tangent_map"] else None,
            drying=jnp.asarray(np.clip(td[..., 3], 0, 1)) if self.has["drying"] else None,
            skin=planar(sk[..., :3]) if self.has["skin"] else None,
        )

    def release(self) -> None:
        """Free every GL object this pass made (safe to call twice)."""
        while self._owned:
            self._owned.pop().release()


def rasterize(
    mesh: Mesh,
    camera: Camera,
    albedo,
    *,
    wetness=None,
    tangent_map=None,
    drying=None,
    skin=None,
    lift: float = DEFAULT_LIFT,
    two_sided: bool = False,
    scale: int = 1,
    ctx=None,
) -> GBuffer:
    """The G-buffer of ``mesh`` seen by ``camera``, at ``scale`` x the camera's resolution.

    Arguments
    ---------
    mesh, camera, albedo, wetness, tangent_map, drying, skin, lift, two_sided, scale, ctx
        As for ``GBufferPass``: texture images are ``(h, w[, c])`` float arrays, row 0 at
        the top, linear values; ``albedo`` and ``skin`` may be ``(3,)`` uniform colours.

    Returns
    -------
    The planar ``GBuffer``; the pass's GL objects are released before returning.
    """
    with GBufferPass(
        mesh,
        camera,
        albedo,
        wetness=wetness,
        tangent_map=tangent_map,
        drying=drying,
        skin=skin,
        lift=lift,
        two_sided=two_sided,
        scale=scale,
        ctx=ctx,
    ) as gp:
        gp.draw()
        return gp.read()


__all__ = [
    "BackFaceCulling",
    "ClearRegion",
    "GBufferPass",
    "NearestFirst",
    "beyond_near_plane",
    "closed_outward",
    "draw_mesh",
    "clear_targets",
    "rasterize",
    "screen_bands",
]
