"""Mitsuba 3 side of the references: scene dictionaries, rendering, root culling, AOVs.

Needs the ``references`` extra (``pip install '.[references]'``) and, for the LLVM
variant, an LLVM 19 library in ``DRJIT_LIBLLVM_PATH`` (see README.md here). Matching a
jaxfur scene (shared/MITSUBA.md): a perspective sensor with ``fov_axis = 'y'``; a
directional emitter's ``direction`` is where light travels (``-L``) and its ``irradiance``
is pi x the jaxfur colour (a white Lambertian facing the light then reflects the jaxfur
colour); for pixel-centre rays, one sample per pixel of a stratified sampler without
jitter and a box filter.
"""

from __future__ import annotations

import math
import os

import numpy as np

VARIANT = "llvm_ad_rgb"
MAX_DEPTH = 10
PASS_SPP = 16  # samples per pixel of one render call (bounds the wavefront's memory)

_mi = None


def mitsuba():
    """Import Mitsuba and select the LLVM variant; a clear error when it cannot run."""
    global _mi
    if _mi is not None:
        return _mi
    lib = os.environ.get("DRJIT_LIBLLVM_PATH")
    if lib is not None and not os.path.isfile(lib):
        raise SystemExit(f"DRJIT_LIBLLVM_PATH = {lib}: no such file (see README.md)")
    os.environ.setdefault(
        "DRJIT_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "drjit")
    )
    os.makedirs(os.environ["DRJIT_CACHE_DIR"], exist_ok=True)
    try:
        import mitsuba as mi
    except ImportError:
        raise SystemExit(
            "mitsuba is not installed: pip install '.[references]' (see README.md)"
        ) from None
    mi.set_variant(VARIANT)
    _mi = mi
    return mi


def sensor(camera: dict, width: int, height: int, spp: int, pixel_centres: bool) -> dict:
    mi = mitsuba()
    sampler = (
        {"type": "stratified", "sample_count": 1, "jitter": False}
        if pixel_centres
        else {"type": "independent", "sample_count": spp}
    )
    return {
        "type": "perspective",
        "fov_axis": "y",
        "fov": float(camera["fov_y"]),
        "near_clip": 0.01,
        "far_clip": 1000.0,
        "to_world": mi.ScalarTransform4f().look_at(
            origin=list(camera["eye"]), target=list(camera["target"]), up=list(camera["up"])
        ),
        "sampler": sampler,
        "film": {
            "type": "hdrfilm",
            "width": int(width),
            "height": int(height),
            "pixel_format": "rgb",
            "rfilter": {"type": "box"},
        },
    }


def emitters(lights) -> dict:
    out = {}
    for i, (d, c) in enumerate(lights):
        d = np.asarray(d, np.float64)
        d = d / np.linalg.norm(d)
        out[f"light{i}"] = {
            "type": "directional",
            "direction": [float(-x) for x in d],
            "irradiance": {"type": "rgb", "value": [math.pi * float(x) for x in c]},
        }
    return out


def mesh_shape(mesh, bsdf: dict):
    """A Mitsuba mesh with exactly jaxfur's positions, vertex normals and faces."""
    mi = mitsuba()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh("skin", len(mesh.positions), len(mesh.faces), props=props, has_vertex_normals=True)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(np.asarray(mesh.positions, np.float32).ravel())
    p["vertex_normals"] = mi.Float(np.asarray(mesh.normals, np.float32).ravel())
    p["faces"] = mi.UInt32(np.asarray(mesh.faces, np.uint32).ravel())
    p.update()
    return m


def hair_bsdf(wc) -> dict:
    """Chiang et al.'s hair BSDF for a coat at a wetness (``ref_scenes.WetCoat``)."""
    return {
        "type": "hair",
        "eumelanin": float(wc.coat.eumelanin),
        "pheomelanin": float(wc.coat.pheomelanin),
        "longitudinal_roughness": float(wc.longitudinal_roughness),
        "azimuthal_roughness": float(wc.azimuthal_roughness),
        "scale_tilt": float(wc.scale_tilt),
        "int_ior": float(wc.coat.int_ior),
    }


def diffuse(rgb) -> dict:
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(x) for x in rgb]}}


def outside_roots(mesh, roots, normals, offset: float) -> np.ndarray:
    """True where a root lies on the outer surface: a ray from just above it along its
    normal escapes, or first meets a surface from outside. Roots of a part that sits
    inside another part (the ellipsoids of an assembled mesh) meet a surface from inside
    and are dropped."""
    mi = mitsuba()
    scene = mi.load_dict({"type": "scene", "skin": mesh_shape(mesh, diffuse((0.5, 0.5, 0.5)))})
    o = np.asarray(roots, np.float64) + offset * np.asarray(normals, np.float64)
    d = np.asarray(normals, np.float64)
    keep = np.ones(len(o), bool)
    for i in range(0, len(o), 1 << 20):
        sl = slice(i, i + (1 << 20))
        ray = mi.Ray3f(
            mi.Point3f(*[mi.Float(o[sl, k]) for k in range(3)]),
            mi.Vector3f(*[mi.Float(d[sl, k]) for k in range(3)]),
        )
        si = scene.ray_intersect(ray)
        hit = np.asarray(si.is_valid())
        n = np.stack([np.asarray(si.sh_frame.n[k]) for k in range(3)], 1)
        inside = hit & (np.sum(n * d[sl], axis=1) > 0)
        keep[sl] = ~inside
    return keep


def render(scene_dict: dict, spp: int, seed: int = 0, progress=None):
    """Path-trace ``spp`` samples per pixel in passes of ``PASS_SPP``.

    Returns the mean of the passes and half the difference of the even and odd passes'
    means (an independent estimate of the mean's Monte Carlo error), both linear float32
    ``(3, h, w)``.
    """
    mi = mitsuba()
    scene = mi.load_dict(scene_dict)
    n_pass = max(2, math.ceil(spp / PASS_SPP))
    acc = [0.0, 0.0]
    for k in range(n_pass):
        img = np.asarray(mi.render(scene, spp=max(1, spp // n_pass), seed=seed * 100_003 + k))
        acc[k % 2] = acc[k % 2] + img.astype(np.float64)
        if progress:
            progress(k + 1, n_pass)
    a, b = acc[0] / ((n_pass + 1) // 2), acc[1] / (n_pass // 2)
    mean = (acc[0] + acc[1]) / n_pass
    as_planar = lambda x: x.transpose(2, 0, 1).astype(np.float32)  # noqa: E731
    return as_planar(mean), as_planar(0.5 * (a - b))


def render_centres(scene_dict: dict) -> np.ndarray:
    """One pixel-centre ray per pixel: linear float32 ``(3, h, w)``."""
    mi = mitsuba()
    return (
        np.asarray(mi.render(mi.load_dict(scene_dict), spp=1)).transpose(2, 0, 1).astype(np.float32)
    )


def shading_normals(mesh, camera: dict, width: int, height: int) -> tuple[np.ndarray, ...]:
    """Mitsuba's interpolated shading normal ``(3, h, w)``, coverage and depth ``(h, w)`` at
    the pixel-centre rays (the ``aov`` integrator)."""
    mi = mitsuba()
    d = {
        "type": "scene",
        "integrator": {"type": "aov", "aovs": "nn:sh_normal,dd:depth"},
        "sensor": sensor(camera, width, height, 1, pixel_centres=True),
        "skin": mesh_shape(mesh, diffuse((0.5, 0.5, 0.5))),
    }
    img = np.asarray(mi.render(mi.load_dict(d), spp=1))
    # channels: the default RGB(A) block comes first in the aov integrator's output
    n = img[..., -4:-1].transpose(2, 0, 1)
    depth = img[..., -1]
    return n, depth > 0, depth


__all__ = [
    "MAX_DEPTH",
    "PASS_SPP",
    "VARIANT",
    "diffuse",
    "emitters",
    "hair_bsdf",
    "mesh_shape",
    "mitsuba",
    "outside_roots",
    "render",
    "render_centres",
    "sensor",
    "shading_normals",
]
