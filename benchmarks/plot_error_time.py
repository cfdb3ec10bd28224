"""Error against run time, from the benchmark results, as one picture (docs/error_vs_time.png).

    python benchmarks/bench_shade.py --json        # precision (and the one-pass kernel)
    python benchmarks/bench_render.py --json       # SSAA level x backend, GL frame rates
    python benchmarks/bench_fit.py --parts solvers --json   # loss against wall time
    python benchmarks/plot_error_time.py [--out docs/error_vs_time.png]

Panels (log-log; a panel whose JSON is missing says so):

1. precision: forward 1024^2 run time against the max abs error on covered pixels vs the
   float64 run (float64 itself is at the floor: it is the reference), bench_shade.json;
2. SSAA level: frame time against the mean abs error vs an 8x SSAA JAX reference (256^2),
   one line per backend (JAX, GL G-buffer path, GL forward path), bench_render.json;
3. backend: frame time at 512^2 and 1024^2 (pixels on the y axis) of the two GL paths
   (preview --offscreen) and the JAX path (rasterise + read back + shade); the backends
   agree to <= 2e-6 (tests/gl), so this panel is time only, bench_render.json;
4. solver: loss against wall time from the first step, per solver, at the largest image
   of bench_fit.json (the same problem and start for every solver).

PIL only (the project has no plotting dependency).
"""

from __future__ import annotations

import argparse
import json
import math
import os

from PIL import Image, ImageDraw

HERE = os.path.dirname(os.path.abspath(__file__))
COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14),
           (140, 86, 75), (227, 119, 194), (23, 190, 207)]  # fmt: skip
W, H = 560, 400  # one panel
PAD_L, PAD_R, PAD_T, PAD_B = 62, 14, 30, 42


def _load(name: str):
    path = os.path.join(HERE, "results", f"{name}.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _decades(lo: float, hi: float):
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    return a, max(b, a + 1)


def panel(title, xlabel, ylabel, series, floor=None, logy=True) -> Image.Image:
    """One log-log (or log-x, linear-y) panel: ``series`` = [(label, [(x, y, note)], line)]."""
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    d.text((PAD_L, 8), title, fill="black")
    pts = [(x, y) for _, s, _ in series for x, y, _ in s if x > 0 and (y > 0 or not logy)]
    if not pts:
        d.text((PAD_L, H // 2), "no results: run the benchmark with --json", fill="black")
        return img
    x0, x1 = _decades(min(p[0] for p in pts), max(p[0] for p in pts))
    if logy:
        y0, y1 = _decades(min(p[1] for p in pts), max(p[1] for p in pts))
    else:
        y0, y1 = 0.0, max(p[1] for p in pts) * 1.1
    pw, ph = W - PAD_L - PAD_R, H - PAD_T - PAD_B

    def X(x):
        return PAD_L + pw * (math.log10(x) - x0) / (x1 - x0)

    def Y(y):
        v = math.log10(max(y, 10.0**y0)) if logy else y
        return PAD_T + ph * (1 - (v - y0) / (y1 - y0))

    d.rectangle([PAD_L, PAD_T, W - PAD_R, H - PAD_B], outline="black")
    for e in range(x0, x1 + 1):
        d.line([(X(10.0**e), H - PAD_B), (X(10.0**e), H - PAD_B + 4)], fill="black")
        d.text((X(10.0**e) - 12, H - PAD_B + 6), f"1e{e}", fill="black")
    if logy:
        for e in range(int(y0), int(y1) + 1):
            d.line([(PAD_L - 4, Y(10.0**e)), (PAD_L, Y(10.0**e))], fill="black")
            d.text((4, Y(10.0**e) - 6), f"1e{e}", fill="black")
    else:
        for k in range(5):
            v = y0 + (y1 - y0) * k / 4
            d.text((4, Y(v) - 6), f"{v:.3g}", fill="black")
    d.text((PAD_L + pw // 2 - 40, H - 16), xlabel, fill="black")
    d.text((PAD_L + 4, PAD_T + 4), ylabel, fill="black")  # inside the frame, top left
    for i, (label, s, line) in enumerate(series):
        c = COLOURS[i % len(COLOURS)]
        xy = [(X(x), Y(y)) for x, y, _ in s if x > 0]
        if line and len(xy) > 1:
            d.line(xy, fill=c, width=2)
        for (px, py), (_, _, note) in zip(xy, [p for p in s if p[0] > 0]):
            if not line or note:
                d.ellipse([px - 4, py - 4, px + 4, py + 4], fill=c)
            if note:
                d.text((px + 5, py - 12), note, fill=c)
        d.text((W - PAD_R - 190, PAD_T + 6 + 13 * i), label, fill=c)
    if floor:
        d.text((PAD_L + 4, H - PAD_B - 14), floor, fill=(90, 90, 90))
    return img


def precision_panel():
    res = _load("bench_shade")
    rows = [] if res is None else [r for r in res["rows"] if r["parameters"].startswith("default")]
    series = []
    for r in rows:
        err = r["max_abs_err"] if r["max_abs_err"] > 0 else 1e-17  # float64: the reference
        series.append((r["variant"], [(r["run_s"], err, "")], False))
    size = res["size"] if res else "?"
    return panel(
        f"precision: forward {size}^2, 2 lights (bench_shade)",
        "run time, s", "max abs error vs float64", series,
        floor="float64 drawn at 1e-17 (it is the reference)",
    )  # fmt: skip


def ssaa_panel():
    res = _load("bench_render")
    series = []
    for backend in ("jax", "gl", "gl-forward"):
        s = [
            (r["time_s"], r["mean_abs_err"], f"{r['ssaa']}x")
            for r in (res or {}).get("ssaa", [])
            if r["backend"] == backend
        ]
        if s:
            series.append((backend, s, True))
    return panel(
        "SSAA level x backend, 256^2 (bench_render)",
        "frame time, s", "mean abs error vs 8x SSAA", series,
    )  # fmt: skip


def backend_panel():
    res = _load("bench_render") or {}
    series = []
    for label, part, key, inverse in (
        ("GL G-buffer path", "preview", "gbuffer_fps", True),
        ("GL forward path", "preview", "forward_fps", True),
        ("JAX (raster+read+shade)", "jax_path", "jax_s", False),
    ):
        pts = [
            ((1 / r[key]) if inverse else r[key], r["size"] ** 2, f"{r['size']}^2")
            for r in res.get(part, [])
        ]
        if pts:
            series.append((label, pts, True))
    return panel(
        "backend: frame time (bench_render; they agree to 2e-6)",
        "frame time, s", "pixels", series,
    )  # fmt: skip


def solver_panel():
    res = _load("bench_fit")
    rows = (res or {}).get("solvers", [])
    n = max((r["size"] for r in rows), default=None)
    series = []
    for r in rows:
        if r["size"] == n:
            h = [(t, v, "") for t, v in r["history"] if t > 0 and v > 0]
            if h:
                series.append((r["solver"], h, True))
    return panel(
        f"solver: loss against wall time, {n}^2 (bench_fit)",
        "wall time from the first step, s", "loss", series,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs", "error_vs_time.png"))
    args = ap.parse_args()
    panels = [precision_panel(), ssaa_panel(), backend_panel(), solver_panel()]
    out = Image.new("RGB", (2 * W, 2 * H), "white")
    for i, p in enumerate(panels):
        out.paste(p, ((i % 2) * W, (i // 2) * H))
    tmp = args.out + ".tmp.png"
    out.save(tmp)
    os.replace(tmp, args.out)
    print(f"wrote {os.path.normpath(args.out)}")


if __name__ == "__main__":
    main()
