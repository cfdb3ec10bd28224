"""What cast shadows would buy: a fit's render with each light's contribution shadowed by
the body, scored against a strand reference (issue 11: which physical term pays).

    python benchmarks/references/shadow_potential.py --reference DIR/NAME.npy \
        --scene DIR/NAME.toml --params FITDIR/params.json [--json OUT]

The model has no cast shadows: a crease under the head or between the legs is lit as if
the body were not there, where the path-traced strands are shadowed by it. Here the
visibility of each light from the skin under every pixel comes from Mitsuba's ray tests on
the reference's own mesh (a shadow ray from the shading point, moved off the surface by
1e-3 of the mesh's size along the normal and the light), kept only where the skin faces
the light (``N.L > 0.05``: the side turned away is the surface shadow ``f_surface``'s, which
the fit already has). The fit's render is split by light (``params.json`` with every other
light's factor at 0; the parts add up to the render to float32 rounding), each part
multiplied by its visibility, and the sum scored by ``score_fit.score`` beside the render
as it is. Nothing is fitted again: the gain shown is what the fitted parameters get from
the shadows alone, a lower bound on what a fit with them would reach.

Needs the ``references`` extra (Mitsuba 3, ``DRJIT_LIBLLVM_PATH``: README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import ref_mitsuba as mr  # noqa: E402
import score_fit  # noqa: E402

FACING = 0.05  # N.L above which a shadow is a cast one (below: the surface shadow's)
REGIONS = ("all", "lit", "shadowed", "silhouette", "highlights")


def visibility(scene) -> np.ndarray:
    """``(n_lights, h, w)``: 1 where the skin under the pixel sees the light, else 0
    (pixels off the mesh: 1)."""
    mi = mr.mitsuba()
    c = scene.camera
    cam = {"eye": c.eye, "target": c.target, "up": c.up, "fov_y": c.fov_y}
    d = {
        "type": "scene",
        "integrator": {"type": "aov", "aovs": "pp:position,nn:sh_normal"},
        "sensor": mr.sensor(cam, c.width, c.height, 1, pixel_centres=True),
        "skin": mr.mesh_shape(scene.mesh, mr.diffuse((0.5, 0.5, 0.5))),
    }
    ms = mi.load_dict(d)
    img = np.asarray(mi.render(ms, spp=1))  # the RGB(A) block first, then the AOVs
    P, N = img[..., -6:-3].reshape(-1, 3), img[..., -3:].reshape(-1, 3)
    off = 1e-3 * float(np.ptp(np.asarray(scene.mesh.positions), axis=0).max())
    out = []
    for li in scene.lights:
        L = np.asarray(li.direction, np.float64)
        L = L / np.linalg.norm(L)
        o = (P + off * (N + L)).astype(np.float32)
        n = len(o)
        origin = mi.Point3f(*(mi.Float(o[:, k]) for k in range(3)))
        direction = mi.Vector3f(*(mi.Float(np.full(n, L[k], np.float32)) for k in range(3)))
        hit = np.asarray(ms.ray_test(mi.Ray3f(origin, direction)))
        out.append((~hit).astype(np.float64).reshape(c.height, c.width))
    return np.stack(out)


def per_light(scene_path: str, params: dict, n_lights: int) -> list[np.ndarray]:
    """The fit's render split by light (every other light's factor 0)."""
    base = params.get("factors", {}).get("lights") or [1.0] * n_lights
    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n_lights):
            q = json.loads(json.dumps(params))
            q.setdefault("factors", {})["lights"] = [
                f if j == i else 0.0 for j, f in enumerate(base)
            ]
            path = os.path.join(tmp, f"light{i}.json")
            with open(path, "w") as fh:
                json.dump(q, fh)
            parts.append(score_fit.fitted_render(scene_path, path, None).astype(np.float64))
    return parts


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    score_fit.add_fit_arguments(p)
    a = p.parse_args(argv)

    fit = score_fit.load_fit(a.reference, a.scene, a.params)
    scene, mask, normal, full = fit["scene"], fit["mask"], fit["normal"], fit["fit"]
    parts = per_light(a.scene, fit["params"], len(scene.lights))
    n = normal / np.maximum(np.linalg.norm(normal, axis=0, keepdims=True), 1e-12)
    vis = visibility(scene)
    shadowed = np.zeros_like(full)
    cast = []
    for v, part, li in zip(vis, parts, scene.lights):
        L = np.asarray(li.direction, np.float64)
        facing = np.einsum("c,chw->hw", L / np.linalg.norm(L), n) > FACING
        v = np.where(facing, v, 1.0)
        cast.append(float(((v < 0.5) & mask).sum() / mask.sum()))
        shadowed += v[None] * part
    res = {
        "split_error": float(np.abs(sum(parts) - full).max()),
        "cast_shadow_fraction": cast,  # of the object's pixels, per light
    }
    for name, img in (("fit", full), ("fit_with_cast_shadows", shadowed)):
        res[name] = score_fit.brief(fit, img, REGIONS)
    score_fit.report(res, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
