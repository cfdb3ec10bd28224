"""The thesis' figures, reproduced on the built-in dachshund, and the numbers of issue 9.

    python docs/make_figures.py            # writes docs/figures/*.png, prints the numbers

Figures (``docs/figures/``; 320x240 panels, the default scene framed by ``fit_camera``,
JAX shading of the GL G-buffer at 2x2 SSAA):

- ``dry_wet_<breed>.png`` for every breed: dry | soaked | |soaked - dry| x 4 (Figs. 4.4,
  4.7), the default scene with the breed's preset (``--preset``: texture and parameters);
- ``black_wet_ks04.png``: the black dachshund dry | soaked with wet ``Ks = 0.4`` |
  difference x 4 (Fig. 4.5, preset ``black_wet_dachshund``);
- ``rain_sheet.png``: a wetting sequence under rain (the default rain wetness map), frames
  ``fu = 0 ... 1`` on top, |frame - dry| x 4 below (Fig. 4.7's contact sheets);
- ``sun_sheet.png``: a drying sequence in the sun (``drying_map = "sun"``), ``fu = 1 ... 0``,
  |frame - soaked| x 4 below.

Numbers (the default scene as it is, 512x384, JAX, no SSAA, ``fu`` 0 vs 1, over the fur:
the covered pixels): per breed the median linear luminance ``Y`` dry and soaked and its
drop, the highlight contrast ``p99(Y) / median(Y)`` dry and soaked, the median CIE L*, and
the share of the total ``|Y_wet - Y_dry|`` that falls on the highlights (pixels above the
dry image's 90th percentile); then the wetting and drying order at the top of the back and
the belly (the map values at the body landmarks and the global wetness at which each
region starts to get wet, or is dry again).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax.numpy as jnp  # noqa: E402
from PIL import Image, ImageDraw  # noqa: E402

from jaxfur.model import linear_to_lab, to_uint8, wetness_level  # noqa: E402
from jaxfur.render import scene_gbuffer  # noqa: E402
from jaxfur.render._render import downsample, shade_gbuffer  # noqa: E402
from jaxfur.scene import fit_camera, load_scene, vertex_map  # noqa: E402
from jaxfur.scene._builtin import builtin_mesh, dachshund  # noqa: E402

BREEDS = ("brown_dachshund", "black_dachshund", "dalmatian", "basset", "tiger")
PANEL = (320, 240)
SSAA = 2
SEQUENCE = np.linspace(0.0, 1.0, 6)
LUMA = np.array([0.2126, 0.7152, 0.0722])  # linear RGB -> Y (D65)


def _scene(preset: str, size=PANEL, toml: str = ""):
    path = None
    if toml:
        path = ROOT / "docs" / "figures" / "_scene.toml"
        path.write_text(toml)
    sc = load_scene(path, preset=preset)
    if path is not None:
        path.unlink()
    sc.camera = fit_camera(sc.mesh.positions, width=size[0], height=size[1])  # tighter
    return sc


def _frames(sc, levels, drying=False, ssaa=SSAA, backend="jax"):
    gb = scene_gbuffer(sc, ssaa)
    out = [
        np.asarray(downsample(shade_gbuffer(gb, sc, backend, float(f), drying), ssaa))
        for f in levels
    ]
    mask = np.asarray(gb.mask).reshape(sc.camera.height, ssaa, sc.camera.width, ssaa)
    return out, mask.any(axis=(1, 3)), gb


def _label(rgb8: np.ndarray, text: str) -> np.ndarray:
    img = Image.fromarray(rgb8)
    ImageDraw.Draw(img).text((6, 4), text, fill=(235, 235, 235))
    return np.asarray(img)


def _diff(a, b):
    return to_uint8(np.clip(4 * np.abs(a - b), 0, 1))


def _save(path: pathlib.Path, rgb8: np.ndarray) -> None:
    Image.fromarray(rgb8).save(path, optimize=True)
    print(
        f"wrote {path.relative_to(ROOT)} ({rgb8.shape[1]}x{rgb8.shape[0]}, "
        f"{path.stat().st_size / 1024:.0f} KB)"
    )


def dry_wet_figure(preset: str, path: pathlib.Path, title: str) -> None:
    (dry, wet), _, _ = _frames(_scene(preset), (0.0, 1.0))
    panels = [
        _label(to_uint8(dry), f"{title}: dry"),
        _label(to_uint8(wet), "soaked (fu = 1)"),
        _label(_diff(wet, dry), "|soaked - dry| x 4"),
    ]
    _save(path, np.concatenate(panels, axis=1))


def sequence_sheet(path: pathlib.Path, drying: bool) -> None:
    toml = '[mesh]\ndrying_map = "sun"\n' if drying else ""
    levels = SEQUENCE[::-1] if drying else SEQUENCE
    frames, _, _ = _frames(_scene("brown_dachshund", toml=toml), levels, drying=drying)
    top = [_label(to_uint8(f), f"fu = {v:.1f}") for f, v in zip(frames, levels)]
    bottom = [_diff(f, frames[0]) for f in frames]
    first = "soaked" if drying else "dry"
    bottom[0] = _label(bottom[0], f"|frame - {first}| x 4")
    _save(path, np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0))


def _measures(y_dry, y_wet, lab_dry, lab_wet) -> dict:
    med = np.median(y_dry), np.median(y_wet)
    p99 = np.percentile(y_dry, 99), np.percentile(y_wet, 99)
    high = np.maximum(y_dry, y_wet) > np.percentile(y_dry, 90)
    change = np.abs(y_wet - y_dry)
    rel = (y_wet - y_dry) / np.maximum(y_dry, 1e-12)
    return {
        "median_Y": med,
        "drop": 1 - med[1] / med[0],
        "contrast": (p99[0] / med[0], p99[1] / med[1]),
        "median_L": (np.median(lab_dry), np.median(lab_wet)),
        "highlight_share": change[high].sum() / change.sum(),
        "rel_body": np.median(rel[~high]),
        "rel_high": np.median(rel[high]),
        "pixels": int(len(y_dry)),
    }


def fur_numbers(preset: str) -> dict:
    """The issue's measures on the default scene (512x384, JAX, no SSAA), over the fur and,
    for the black presets, over the black coat alone (albedo luminance below 0.05: the tan
    points darken like any brown fur)."""
    sc = load_scene(None, preset=preset)
    (dry, wet), mask, gb = _frames(sc, (0.0, 1.0), ssaa=1)
    y_dry, y_wet = (np.tensordot(LUMA, im, 1) for im in (dry, wet))
    l_dry, l_wet = (np.asarray(linear_to_lab(jnp.asarray(im)))[0] for im in (dry, wet))
    out = {"fur": _measures(y_dry[mask], y_wet[mask], l_dry[mask], l_wet[mask])}
    if preset.startswith("black"):
        coat = mask & (np.tensordot(LUMA, np.asarray(gb.albedo), 1) < 0.05)
        out["black coat"] = _measures(y_dry[coat], y_wet[coat], l_dry[coat], l_wet[coat])
    return out


def order_numbers() -> dict:
    """Map values and onsets at the top of the back (withers, rump) and the belly."""
    d = dachshund()
    mesh = builtin_mesh("dachshund")
    p, n = d.positions, d.normals
    back = [int(np.argmin(np.linalg.norm(p - d.landmarks[k], axis=1))) for k in ("withers", "rump")]
    trunk = d.regions["torso"] + d.regions["chest"]
    under = np.flatnonzero((trunk > 0.5) & (n[:, 1] < -0.8) & (np.abs(p[:, 2]) < 0.05))
    mid = (d.landmarks["withers"][0] + d.landmarks["rump"][0]) / 2
    belly = [int(under[np.argmin(np.abs(p[under, 0] - x) + p[under, 1])]) for x in (mid,)]
    maps = {
        "rain (wetting)": vertex_map("rain", mesh),
        "inverted rain (default drying)": 1 - vertex_map("rain", mesh),
        "sun (drying)": vertex_map("sun", mesh),
    }
    out = {}
    for name, m in maps.items():
        onset = 1 - np.asarray(wetness_level(jnp.asarray(m)))
        out[name] = (m[back].mean(), m[belly].mean(), onset[back].mean(), onset[belly].mean())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="output folder")
    ap.add_argument("--numbers-only", action="store_true", help="print the numbers only")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.numbers_only:
        for b in BREEDS:
            dry_wet_figure(b, out / f"dry_wet_{b}.png", b.replace("_", " "))
        dry_wet_figure("black_wet_dachshund", out / "black_wet_ks04.png", "black, wet Ks 0.4")
        sequence_sheet(out / "rain_sheet.png", drying=False)
        sequence_sheet(out / "sun_sheet.png", drying=True)
    print()
    print(
        "| preset | over | median Y dry | soaked | drop | p99/median dry | soaked "
        "| median L* dry | soaked | median change off / on highlights "
        "| share of the change on highlights |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for b in (*BREEDS, "black_wet_dachshund"):
        for where, r in fur_numbers(b).items():
            print(
                f"| {b} | {where} | {r['median_Y'][0]:.4f} | {r['median_Y'][1]:.4f} | "
                f"{100 * r['drop']:.1f} % | {r['contrast'][0]:.2f} | {r['contrast'][1]:.2f} | "
                f"{r['median_L'][0]:.1f} | {r['median_L'][1]:.1f} | "
                f"{100 * r['rel_body']:+.0f} % / {100 * r['rel_high']:+.0f} % | "
                f"{100 * r['highlight_share']:.0f} % |"
            )
    print()
    print("| map | value at the back | at the belly | onset at the back | at the belly |")
    print("|---|---:|---:|---:|---:|")
    for name, (mb, mu, ob, ou) in order_numbers().items():
        print(f"| {name} | {mb:.3f} | {mu:.3f} | {ob:.3f} | {ou:.3f} |")
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
