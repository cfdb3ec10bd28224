"""Strand-level references for fits: explicit hair, path-traced by Mitsuba 3.

    python benchmarks/references/make_references.py --out DIR [--size 320x240] [--spp 1024]
        [--shapes sphere,dog] [--coats dense,sparse,dark,light] [--wetness dry,half,wet]
        [--check-alignment]

For each shape, coat and wetness: B-spline strands (Poisson roots at the coat's density,
grown along jaxfur's combed tangent, tapering rb -> rt; wet: longer, thicker, clumped,
flatter, smoother) with Mitsuba's ``hair`` BSDF (Chiang et al. 2016) over a diffuse skin,
lit by the scene's two directional lights. Written per reference ``NAME``: ``NAME.npy``
(linear float32 (3, h, w)), ``NAME.png`` (sRGB) and ``NAME.toml`` (the jaxfur scene: same
camera, lights, mesh, wetness), plus ``manifest.toml`` (a ``jaxfur fit-batch`` manifest,
one fit per shape and coat) and ``references.json`` (what was made, timings).
``--check-alignment`` first renders each shape without strands, diffuse only, against
jaxfur's skin-only render (``alignment.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import ref_scenes as sc  # noqa: E402
import ref_strands as st  # noqa: E402

ALIGN_GREY = (0.5, 0.5, 0.5)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--size", default="320x240", help="WIDTHxHEIGHT (default 320x240)")
    p.add_argument("--spp", type=int, default=1024, help="samples per pixel (default 1024)")
    p.add_argument("--shapes", default="sphere,dog", help="comma list of: sphere, dog")
    p.add_argument("--coats", default="dense", help="comma list of: " + ", ".join(sc.COATS))
    p.add_argument("--wetness", default="dry,half,wet", help="comma list of: dry, half, wet")
    p.add_argument("--max-depth", type=int, default=10, help="path length (default 10)")
    p.add_argument("--seed", type=int, default=1, help="strand placement and sampler seed")
    p.add_argument(
        "--check-alignment",
        action="store_true",
        help="first check camera, lights and mesh against jaxfur (no strands)",
    )
    p.add_argument("--alignment-only", action="store_true", help="only the alignment check")
    p.add_argument("--keep-curves", action="store_true", help="keep the strand files")
    a = p.parse_args(argv)
    try:
        w, h = (int(x) for x in a.size.lower().split("x"))
    except ValueError:
        p.error(f"--size {a.size!r}: expected WIDTHxHEIGHT, e.g. 320x240")
    if not (1 <= w <= 4096 and 1 <= h <= 4096):
        p.error(f"--size {a.size}: expected 1..4096 pixels a side")
    a.width, a.height = w, h
    for name, allowed in (("shapes", sc.SHAPES), ("coats", sc.COATS), ("wetness", sc.WETNESS)):
        items = [x.strip() for x in getattr(a, name).split(",") if x.strip()]
        bad = [x for x in items if x not in allowed]
        if bad or not items:
            p.error(f"--{name} {getattr(a, name)!r}: unknown {bad}; allowed: {', '.join(allowed)}")
        setattr(a, name, items)
    if a.spp < 1:
        p.error("--spp must be >= 1")
    return a


def camera_of(shape: str, w: int, h: int) -> dict:
    return dict(sc.CAMERAS[shape], width=w, height=h)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def check_alignment(sm: sc.ShapeMesh, out: str, w: int, h: int) -> dict:
    """No strands: Mitsuba's diffuse skin against jaxfur's skin-only render times the
    cosine. jaxfur's skin (3.16-3.17) has no cosine, so each light is rendered alone (``D =
    0``, ``Kd = Ks = 0``, ``Kdskin = 1``: ``I_i * albedo`` where ``N.L_i > 0``) and weighted
    by ``max(N.L_i, 0)`` from jaxfur's own G-buffer normal. Pixels within 2 px of the
    silhouette or of an inner one (a depth jump), and pixels in a cast shadow (Mitsuba
    more than 1e-3 below the unshadowed Lambert of its own normals: jaxfur casts no
    shadows), are left out and counted."""
    import ref_mitsuba as mr
    from scipy.ndimage import binary_dilation, binary_erosion

    import jaxfur

    cam = camera_of(sm.name, w, h)
    sc.write_uniform_png(os.path.join(out, "albedo_grey.png"), ALIGN_GREY)
    sc.write_black_png(os.path.join(out, "uniform_wetness.png"))
    toml = os.path.join(out, f"{sm.name}_alignment.toml")
    with open(toml, "w") as fh:
        fh.write(
            sc.scene_toml(
                sm.mesh_table,
                cam,
                w,
                h,
                "albedo_grey.png",
                0.0,
                sc.LIFT,
                "alignment check: skin only",
            )
        )
    scene = jaxfur.load_scene(toml)
    albedo = np.asarray(scene.albedo, np.float64).reshape(-1, 3)[0]  # as jaxfur decoded it
    skin_only = jaxfur.FurParams(D=0.0, Kd=0.0, Ks=0.0, Kdskin=1.0)
    fur = jaxfur.WetDry(skin_only, skin_only)
    gb = jaxfur.scene_gbuffer(scene)
    N = np.asarray(gb.normal, np.float64)
    mask = np.asarray(gb.mask)
    expect = np.zeros((3, h, w))
    for light in scene.lights:
        # (cast shadows off: the shadowed pixels are left out below, as jaxfur casts none then)
        one = dataclasses.replace(scene, fur=fur, lights=(light,), cast_shadows=False)
        S = np.asarray(jaxfur.render_scene(one, fu=0.0), np.float64)
        L = np.array(light.direction, np.float64)  # a copy: the Light's may be read-only
        L /= np.linalg.norm(L)
        expect += S * np.maximum(np.einsum("chw,c->hw", N, L), 0)
    t0 = time.perf_counter()
    # one light per render: with one sample per pixel and no jitter, Mitsuba's choice of
    # the emitter to sample would be the same fixed sample in every pixel
    M = np.zeros((3, h, w))
    for light in sc.LIGHTS:
        d = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": mr.sensor(cam, w, h, 1, pixel_centres=True),
            "skin": mr.mesh_shape(sm.mesh, mr.diffuse(albedo)),
            **mr.emitters([light]),
        }
        M += mr.render_centres(d)
    Nm, cover, depth = mr.shading_normals(sm.mesh, cam, w, h)
    t_mi = time.perf_counter() - t0
    unshadowed = np.zeros((3, h, w))
    for dd, c in sc.LIGHTS:
        L = np.asarray(dd, np.float64) / np.linalg.norm(dd)
        unshadowed += (albedo * np.asarray(c))[:, None, None] * np.maximum(
            np.einsum("chw,c->hw", Nm, L), 0
        )
    interior = binary_erosion(mask, iterations=2) & binary_erosion(cover, iterations=2)
    # inner silhouettes (an ear before the head, a leg before the body): depth jumps
    jump = np.zeros((h, w), bool)
    for ax in (0, 1):
        dz = np.abs(np.diff(depth, axis=ax)) > 0.02 * np.maximum(depth.max(), 1e-9)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[ax], hi[ax] = slice(0, -1), slice(1, None)
        jump[tuple(lo)] |= dz
        jump[tuple(hi)] |= dz
    edges = interior & binary_dilation(jump, iterations=2)
    interior &= ~edges
    shadow = interior & ((unshadowed - M).max(axis=0) > 1e-3)
    keep = interior & ~shadow
    np.savez_compressed(
        os.path.join(out, f"{sm.name}_alignment.npz"),
        mitsuba=M,
        jaxfur=expect,
        interior=interior,
        shadow=shadow,
    )
    diff = np.abs(M - expect)[:, keep]
    nerr = np.abs(Nm - N)[:, keep]
    res = {
        "shape": sm.name,
        "size": [w, h],
        "pixels_compared": int(keep.sum()),
        "pixels_in_cast_shadow": int(shadow.sum()),
        "pixels_at_inner_silhouettes": int(edges.sum()),
        "coverage_mismatch_pixels": int((mask != cover).sum()),
        "radiance_max_abs_error": float(diff.max()),
        "radiance_mean_abs_error": float(diff.mean()),
        "radiance_p99_abs_error": float(np.quantile(diff.max(axis=0), 0.99)),
        "pixels_over_1e-3": int((diff.max(axis=0) > 1e-3).sum()),
        "all_interior_max_abs_error": float(np.abs(M - expect)[:, interior].max()),
        "all_interior_pixels_over_1e-3": int(
            (np.abs(M - expect).max(axis=0)[interior] > 1e-3).sum()
        ),
        "normal_max_abs_error": float(nerr.max()),
        "radiance_scale": float(expect[:, keep].max()),
        "mitsuba_seconds": round(t_mi, 2),
    }
    _say(f"alignment {sm.name}: {json.dumps(res)}")
    return res


def make_strands(sm: sc.ShapeMesh, coat: sc.Coat, seed: int):
    """Roots of one coat on one shape (shared by its wetness levels: the same animal)."""
    rng = np.random.default_rng(seed)
    mesh = sm.mesh
    D = coat.D * sm.mm_per_unit**2  # strands per unit^2
    tri, bary = st.sample_roots(mesh.positions, mesh.faces, D, rng)
    roots = st.interpolate(mesh.positions, mesh.faces, tri, bary)
    N = st.interpolate(mesh.normals, mesh.faces, tri, bary)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    comb = st.interpolate(mesh.combs, mesh.faces, tri, bary)
    return roots, N, comb


def render_reference(sm, coat, fu_name, roots, N, comb, args, out, keep_mask):
    import ref_mitsuba as mr

    import jaxfur

    fu = sc.WETNESS[fu_name]
    wc = sc.WetCoat(coat, fu)
    name = f"{sm.name}_{coat.name}_{fu_name}"
    mm = sm.mm_per_unit
    T = st.comb_tangent(N, comb, wc.lift)
    pts, radii = st.grow(
        roots[keep_mask],
        T[keep_mask],
        wc.l / mm,
        wc.rb / mm,
        wc.rt / mm,
        wc.clump,
        np.random.default_rng(args.seed + 7),
    )
    curves_dir = os.path.join(out, "_curves")
    os.makedirs(curves_dir, exist_ok=True)
    curves = os.path.join(curves_dir, f"{name}.txt")
    t0 = time.perf_counter()
    st.write_curves(curves, pts, radii)
    t_write = time.perf_counter() - t0
    cam = camera_of(sm.name, args.width, args.height)
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": args.max_depth},
        "sensor": mr.sensor(cam, args.width, args.height, args.spp, pixel_centres=False),
        "skin": mr.mesh_shape(sm.mesh, mr.diffuse(wc.skin)),
        "hair": {"type": "bsplinecurve", "filename": curves, "bsdf": mr.hair_bsdf(wc)},
        **mr.emitters(sc.LIGHTS),
    }
    t0 = time.perf_counter()

    def progress(k, n):
        el = time.perf_counter() - t0
        print(f"\r  {name}: pass {k}/{n}, {el:.0f} s", end="", file=sys.stderr, flush=True)

    img, noise = mr.render(d, args.spp, seed=args.seed, progress=progress)
    t_render = time.perf_counter() - t0
    print(file=sys.stderr)
    if not args.keep_curves:
        os.remove(curves)
    jaxfur.save_npy(os.path.join(out, f"{name}.npy"), img)
    jaxfur.save_png(os.path.join(out, f"{name}.png"), img)
    jaxfur.save_npy(os.path.join(out, f"{name}.noise.npy"), noise)
    comment = (
        f"strand reference {name}: {coat.description}; fu = {fu}\n"
        f"{len(pts)} strands, l = {wc.l:.4g} mm, rb = {wc.rb:.4g} mm, rt = {wc.rt:.4g} mm, "
        f"D = {coat.D} /mm^2, 1 unit = {mm} mm\n"
        f"made by benchmarks/references/make_references.py ({args.spp} spp)"
    )
    with open(os.path.join(out, f"{name}.toml"), "w") as fh:
        fh.write(
            sc.scene_toml(
                sm.mesh_table,
                cam,
                args.width,
                args.height,
                f"albedo_{coat.name}.png",
                fu,
                wc.lift,
                comment,
            )
        )
    return {
        "name": name,
        "shape": sm.name,
        "coat": coat.name,
        "wetness": fu_name,
        "fu": fu,
        "strands": int(len(pts)),
        "l_mm": wc.l,
        "rb_mm": wc.rb,
        "rt_mm": wc.rt,
        "lift": wc.lift,
        "clump": wc.clump,
        "skin": list(wc.skin),
        "hair_bsdf": mr.hair_bsdf(wc),
        "spp": args.spp,
        "write_seconds": round(t_write, 2),
        "render_seconds": round(t_render, 1),
    }


def manifest_toml(made: list[dict]) -> str:
    """One ``[[fit]]`` per shape and coat, its targets the wetness levels, its scene the
    driest level's (fit-batch shares one scene per fit: the wetter levels' flatter lift is
    then not known to the fit)."""
    out = ["# jaxfur fit-batch manifest of the strand references (make_references.py)"]
    groups: dict = {}
    for m in made:
        groups.setdefault((m["shape"], m["coat"]), []).append(m)
    for (shape, coat), ms in groups.items():
        ms = sorted(ms, key=lambda m: m["fu"])
        targets = ", ".join(f'"{m["name"]}.npy:fu={m["fu"]:g}"' for m in ms)
        out.append(
            f'\n[[fit]]\nname = "{shape}_{coat}"\nscene = "{ms[0]["name"]}.toml"\n'
            f"targets = [{targets}]"
        )
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    out = args.out
    os.makedirs(out, exist_ok=True)
    t_all = time.perf_counter()
    info = {"args": {k: v for k, v in vars(args).items()}, "alignment": [], "references": []}
    for shape in args.shapes:
        sm = sc.prepare_shape(shape, out)
        info.setdefault("mesh_fingerprints", {})[shape] = sc.mesh_fingerprint(sm.mesh)
        sc.write_black_png(os.path.join(out, "uniform_wetness.png"))
        if args.check_alignment or args.alignment_only:
            info["alignment"].append(check_alignment(sm, out, args.width, args.height))
        if args.alignment_only:
            continue
        import ref_mitsuba as mr

        for coat_name in args.coats:
            coat = sc.COATS[coat_name]
            sc.write_uniform_png(os.path.join(out, f"albedo_{coat.name}.png"), coat.colour())
            roots, N, comb = make_strands(sm, coat, args.seed)
            keep = mr.outside_roots(sm.mesh, roots, N, offset=1e-4)
            _say(
                f"{shape}/{coat_name}: {len(roots)} roots, {int((~keep).sum())} inside "
                "another part (dropped)"
            )
            for fu_name in args.wetness:
                m = render_reference(sm, coat, fu_name, roots, N, comb, args, out, keep)
                info["references"].append(m)
                _say(f"  {m['name']}: {m['strands']} strands, render {m['render_seconds']} s")
    if info["references"]:
        with open(os.path.join(out, "manifest.toml"), "w") as fh:
            fh.write(manifest_toml(info["references"]))
    shutil.rmtree(
        os.path.join(out, "_curves"), ignore_errors=True
    ) if not args.keep_curves else None
    info["total_seconds"] = round(time.perf_counter() - t_all, 1)
    path = os.path.join(out, "references.json")
    if os.path.exists(path):  # several runs into one folder: keep what earlier runs made
        with open(path) as fh:
            old = json.load(fh)
        names = {m["name"] for m in info["references"]}
        info["references"] = [
            m for m in old.get("references", []) if m["name"] not in names
        ] + info["references"]
        info["mesh_fingerprints"] = {
            **old.get("mesh_fingerprints", {}),
            **info.get("mesh_fingerprints", {}),
        }
        shapes = {a["shape"] for a in info["alignment"]}
        info["alignment"] = [
            a for a in old.get("alignment", []) if a["shape"] not in shapes
        ] + info["alignment"]
        if info["references"]:
            with open(os.path.join(out, "manifest.toml"), "w") as fh:
                fh.write(manifest_toml(info["references"]))
    with open(path, "w") as fh:
        json.dump(info, fh, indent=2)
    _say(f"wrote {out} in {info['total_seconds']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
