"""Shapes, coats, wetness and lights of the strand references, and their jaxfur scene files.

Pure Python (NumPy, trimesh, jaxfur's public API); no Mitsuba. Scene units are the mesh's
own (the sphere has radius 1, the built-in dog is ~3 long); ``MM_PER_UNIT`` says how many
millimetres one unit is, so the strands get the thesis' sizes in mm (docs/model.md R13).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass

import numpy as np

# One scene unit in mm. Sphere: radius 50 mm, 4 pi 50^2 = 31 400 mm^2, at 5 /mm^2 about
# 157 000 strands (issue 11's sphere). Dog: 100 mm, a ~30 cm miniature dachshund.
MM_PER_UNIT = {"sphere": 50.0, "dog": 100.0}
SHAPES = tuple(MM_PER_UNIT)

# The default scene's two lights (direction toward the light, linear RGB colour): a warm
# key from the upper front right and a cool fill from behind on the left (a back-lit rim).
LIGHTS = (
    ((0.4, 0.8, 0.6), (1.0, 0.96, 0.9)),
    ((-0.8, 0.3, -0.5), (0.35, 0.38, 0.45)),
)
# Each camera sees the key light's terminator: a lit side, a side lit by the fill only, and
# (sphere) a rim back-lit by the fill.
CAMERAS = {
    "sphere": {
        "eye": (-2.4, 0.6, 2.4),
        "target": (0.0, 0.0, 0.0),
        "up": (0.0, 1.0, 0.0),
        "fov_y": 40.0,
    },
    # the dog's right flank (away from the key light) and its lit back
    "dog": {
        "eye": (1.2, 1.6, -4.2),
        "target": (0.04, 0.53, 0.0),  # the mesh's bounding-box centre
        "up": (0.0, 1.0, 0.0),
        "fov_y": 32.0,
    },
}
COMB = (0.0, -1.0, 0.0)  # combing direction of path meshes (jaxfur's default for them)
LIFT = 0.15  # the scenes' lift (docs/model.md section 6)
WETNESS = {"dry": 0.0, "half": 0.5, "wet": 1.0}

# Chiang et al. 2016 / pbrt-v3: absorption per unit of eumelanin and pheomelanin (RGB)
EUMELANIN_SIGMA_A = (0.419, 0.697, 1.37)
PHEOMELANIN_SIGMA_A = (0.187, 0.4, 1.05)


@dataclass(frozen=True)
class Coat:
    """One strand coat, dry. Lengths in mm, density in strands per mm^2.

    ``rb`` and ``rt`` are the radii of the truncated cone the thesis describes (3.1.2);
    the projected area of such a strand is ``l (rb + rt)``, twice the model's ``A_h``
    (3.9): docs/model.md's ``D A_h`` = 2.7 is, for these strands, a true coverage of 5.4.
    """

    name: str
    description: str
    D: float = 5.0
    l: float = 2.4
    rb: float = 0.30
    rt: float = 0.15
    eumelanin: float = 0.15
    pheomelanin: float = 0.25
    longitudinal_roughness: float = 0.30
    azimuthal_roughness: float = 0.30
    scale_tilt: float = 2.0  # degrees
    int_ior: float = 1.55
    skin: tuple[float, float, float] = (0.50, 0.36, 0.30)  # linear diffuse reflectance

    def colour(self) -> tuple[float, float, float]:
        """The coat's colour by Chiang et al. 2016 (sec. 4.2): their map from a colour
        to the absorption ``sigma_a = (ln C / f(beta_n))^2``, inverted. Used as the jaxfur
        scene's albedo: a principled guess from the strands' pigments, fitted to nothing."""
        b = self.azimuthal_roughness
        f = 5.969 - 0.215 * b + 2.532 * b**2 - 10.73 * b**3 + 5.574 * b**4 + 0.245 * b**5
        sa = [
            self.eumelanin * e + self.pheomelanin * p
            for e, p in zip(EUMELANIN_SIGMA_A, PHEOMELANIN_SIGMA_A)
        ]
        return tuple(math.exp(-f * math.sqrt(s)) for s in sa)


COATS = {
    "dense": Coat("dense", "short dense brown coat: the thesis' l, rb, rt and D (Table 4.2)"),
    "sparse": Coat("sparse", "the same brown strands at a quarter of the density", D=1.25),
    "dark": Coat("dark", "dense, dark melanin (near black)", eumelanin=1.3, pheomelanin=0.2),
    "light": Coat("light", "dense, light melanin (cream)", eumelanin=0.02, pheomelanin=0.08),
}


@dataclass(frozen=True)
class WetCoat:
    """A coat at wetness ``fu``: what water does to the strands (thesis 3.2.1 and Table 4.2
    where it says, otherwise our choice): +2 % length, +20 % radius, tips pulled into
    clumps, strands lying flatter, a smoother cuticle and darker skin."""

    coat: Coat
    fu: float

    @property
    def l(self) -> float:  # noqa: E743 (the paper's hair length)
        return self.coat.l * (1 + 0.02 * self.fu)

    @property
    def rb(self) -> float:
        return self.coat.rb * (1 + 0.20 * self.fu)

    @property
    def rt(self) -> float:
        return self.coat.rt * (1 + 0.20 * self.fu)

    @property
    def clump(self) -> float:
        """Fraction of the way each tip moves toward its clump's tip."""
        return 0.8 * self.fu

    @property
    def lift(self) -> float:
        return LIFT * (1 - 0.5 * self.fu)

    @property
    def longitudinal_roughness(self) -> float:
        return self.coat.longitudinal_roughness * (1 - 0.4 * self.fu)

    @property
    def azimuthal_roughness(self) -> float:
        return self.coat.azimuthal_roughness * (1 - 0.3 * self.fu)

    @property
    def scale_tilt(self) -> float:
        return self.coat.scale_tilt * (1 - 0.5 * self.fu)

    @property
    def skin(self) -> tuple[float, float, float]:
        return tuple(c * (1 - 0.4 * self.fu) for c in self.coat.skin)


def icosphere_mesh(subdivisions: int = 5):
    """The unit sphere as an icosphere (no seams, no poles): positions, unit normals,
    spherical UVs, faces (counter-clockwise seen from outside)."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    p = np.asarray(s.vertices, np.float64)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    uv = np.stack(
        [0.5 + np.arctan2(p[:, 0], p[:, 2]) / (2 * np.pi), 0.5 + np.arcsin(p[:, 1]) / np.pi], 1
    )
    return p, p.copy(), uv, np.asarray(s.faces, np.int64)


def write_obj(path: str, positions, normals, uvs, faces) -> None:
    """A Wavefront OBJ with one index per vertex for position, UV and normal."""
    lines = ["# strand-reference mesh (benchmarks/references)"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in positions]
    lines += [f"vt {u:.9g} {v:.9g}" for u, v in uvs]
    lines += [f"vn {x:.9g} {y:.9g} {z:.9g}" for x, y, z in normals]
    f1 = np.asarray(faces) + 1
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in f1]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def mesh_fingerprint(mesh) -> str:
    """SHA-256 (16 hex digits) of a jaxfur Mesh's positions, normals, faces and combs: a
    reference is valid only for the mesh it was grown on."""
    h = hashlib.sha256()
    for a in (mesh.positions, mesh.normals, mesh.faces, mesh.combs):
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class ShapeMesh:
    """A shape as jaxfur sees it: the Mesh (with per-vertex combs) and the [mesh] table of
    its scene file."""

    name: str
    mesh: object  # jaxfur.Mesh
    mesh_table: dict
    mm_per_unit: float


def prepare_shape(shape: str, out_dir: str) -> ShapeMesh:
    """Write the shape's mesh file (if any) into ``out_dir`` and return it as jaxfur loads it.

    The sphere is written as ``sphere.obj`` and read back with ``jaxfur.load_mesh``, so the
    strands grow on exactly the vertices and normals jaxfur rasterises. The dog is jaxfur's
    built-in mesh (its per-vertex combs exist only there); ``dog.obj`` is written beside it
    for inspection, and the manifest records the mesh fingerprint.
    """
    import jaxfur

    if shape == "sphere":
        path = os.path.join(out_dir, "sphere.obj")
        write_obj(path, *icosphere_mesh())
        mesh = jaxfur.load_mesh(path, need_uvs=True).with_comb(COMB)
        table = {"path": "sphere.obj"}
    elif shape == "dog":
        mesh = jaxfur.builtin_mesh("dachshund")
        uvs = mesh.uvs if mesh.uvs is not None else np.zeros((len(mesh.positions), 2))
        write_obj(os.path.join(out_dir, "dog.obj"), mesh.positions, mesh.normals, uvs, mesh.faces)
        table = {"builtin": "dachshund"}
    else:
        raise ValueError(f"unknown shape {shape!r}; shapes: {', '.join(SHAPES)}")
    return ShapeMesh(shape, mesh, table, MM_PER_UNIT[shape])


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, np.floating, np.integer)):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else str(int(v))
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def scene_toml(
    mesh_table: dict,
    camera: dict,
    width: int,
    height: int,
    albedo_png: str,
    fu: float,
    lift: float,
    comment: str = "",
) -> str:
    """The jaxfur scene file of one reference (README "Scenes"). The wetness map is black:
    every texel follows ``fu`` from the start (Table 3.1: m = 0 is wetness level 1). The
    built-in dog is shaded with its combed tangents (``tangent_map = "combs"``: the
    per-vertex hair flow lifted by ``lift``), the tangents its strands are grown along;
    the default flow map lies flat on the skin, where the strands lean out by the lift.
    The mesh casts shadows on itself (``cast_shadows``), as the path-traced body does on
    its strands."""
    out = [f"# {line}" for line in comment.splitlines()]
    out.append("[mesh]")
    out.append("cast_shadows = true")
    for k, v in mesh_table.items():
        out.append(f"{k} = {_toml_value(v)}")
    out.append(f"albedo = {_toml_value(albedo_png)}")
    out.append('wetness_map = "uniform_wetness.png"')
    if "builtin" in mesh_table:  # shade along what the strands grow along: the per-vertex
        out.append('tangent_map = "combs"')  # combs and the lift, not the flat flow map
    out.append("\n[camera]")
    for k in ("eye", "target", "up", "fov_y"):
        out.append(f"{k} = {_toml_value(camera[k])}")
    out.append(f"width = {int(width)}\nheight = {int(height)}")
    for d, c in LIGHTS:
        out.append(f"\n[[lights]]\ndirection = {_toml_value(d)}\ncolor = {_toml_value(c)}")
    out.append("\n[fur]")
    if "path" in mesh_table:
        out.append(f"comb = {_toml_value(COMB)}")
    out.append(f"fu = {float(fu)!r}\nlift = {float(lift)!r}")
    return "\n".join(out) + "\n"


def write_uniform_png(path: str, linear_rgb) -> None:
    """A 4x4 image of one linear colour, sRGB-encoded (jaxfur decodes colour images)."""
    from PIL import Image

    import jaxfur

    img = np.broadcast_to(np.asarray(linear_rgb, np.float64)[:, None, None], (3, 4, 4))
    Image.fromarray(np.asarray(jaxfur.to_uint8(img)), "RGB").save(path)


def write_black_png(path: str) -> None:
    from PIL import Image

    Image.fromarray(np.zeros((4, 4, 3), np.uint8), "RGB").save(path)


__all__ = [
    "CAMERAS",
    "COATS",
    "COMB",
    "Coat",
    "LIFT",
    "LIGHTS",
    "MM_PER_UNIT",
    "SHAPES",
    "ShapeMesh",
    "WETNESS",
    "WetCoat",
    "icosphere_mesh",
    "mesh_fingerprint",
    "prepare_shape",
    "scene_toml",
    "write_black_png",
    "write_obj",
    "write_uniform_png",
]
