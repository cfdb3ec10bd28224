"""Fit quality against the strand references: the README's table (issue 11's done-when).

    python benchmarks/references/fit_table.py --refs REFS_DIR --out FITS_DIR \
        [--only sphere_dense,dog_dense] [--twins TWINS_DIR] [--rescore] [--json table.json]
        [-- EXTRA jaxfur fit ARGS]

For every ``[[fit]]`` of ``REFS_DIR/manifest.toml`` (``make_references.py``): the default
``jaxfur fit`` command (no hand-picked free set, every target with its own scene file, so
the wet strands' flatter lie is the wet view's), timed as a whole command; then
``score_fit`` of its ``params.json`` against each reference (ΔE*ab per region, per pixel
and after a σ = 3 px blur, beside the reference's own texture and noise floors), and the
physical direction of the fitted dry → wet change: ``Kd`` lower, hair area ``l (rb + rt)
/ 2`` higher, the wet skin darker (``Kdskin`` wet < dry). Prints a Markdown table.

``--twins``: the same references made again with another ``--seed`` (other strands and
samples); each target is then scored beside its twin too (``score_fit --twin``: what an
image exactly as right as the reference scores, per region). ``--rescore``: score the fit
folders already in ``FITS_DIR`` again, without fitting (no wall times).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
REGIONS = ("all", "lit", "shadowed", "silhouette", "highlights")


def _target_args(refs: str, fit: dict) -> tuple[str, list[str]]:
    """``--scene`` (the first target's) and ``--target`` arguments, each target with its
    own scene file (``NAME.toml`` beside ``NAME.npy``)."""
    args, first = [], None
    for t in fit["targets"]:
        image, _, fu = t.partition(":")
        scene = os.path.join(refs, image[: -len(".npy")] + ".toml")
        first = first or scene
        args += ["--target", f"{os.path.join(refs, image)}:{fu}:scene={scene}"]
    return first, args


def run_fit(refs: str, fit: dict, out: str, extra: list[str]) -> dict:
    scene, targets = _target_args(refs, fit)
    cmd = ["jaxfur", "fit", "--scene", scene, *targets, "--out", out, *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    with open(os.path.join(out, "report.json")) as fh:
        report = json.load(fh)
    return {"command": " ".join(cmd), "wall_seconds": wall, "report": report}


def existing_fit(out: str) -> dict:
    """A fit folder's ``report.json``, as ``run_fit`` returns it (no wall time)."""
    with open(os.path.join(out, "report.json")) as fh:
        return {"command": None, "wall_seconds": None, "report": json.load(fh)}


def score_targets(refs: str, fit: dict, out: str, twins: str | None = None) -> list[dict]:
    sys.path.insert(0, HERE)
    import score_fit

    rows = []
    for t in fit["targets"]:
        image, _, fu = t.partition(":")
        name = image[: -len(".npy")]
        path = os.path.join(out, f"score_{name}.json")
        args = ["--reference", os.path.join(refs, image)]
        args += ["--scene", os.path.join(refs, name + ".toml")]
        args += ["--params", os.path.join(out, "params.json"), "--json", path]
        if twins is not None:
            twin = os.path.join(twins, image)
            if not os.path.exists(twin):
                raise SystemExit(f"--twins {twins}: no {image} (make it with make_references.py)")
            args += ["--twin", twin]
        with contextlib.redirect_stdout(io.StringIO()):  # score_fit prints its JSON
            score_fit.main(args)
        with open(path) as fh:
            rows.append({**json.load(fh), "reference": name})
    return rows


def physical_direction(params: dict) -> dict:
    """The fitted dry → wet changes and whether each goes the physical way."""
    d, w = params["dry"], params["wet"]

    def area(p):
        return p["l"] * (p["rb"] + p["rt"]) / 2

    return {
        "Kd_lower": w["Kd"] < d["Kd"],
        "area_higher": area(w) > area(d),
        "skin_darker": w["Kdskin"] < d["Kdskin"],
        "Kd": [d["Kd"], w["Kd"]],
        "area": [area(d), area(w)],
        "Kdskin": [d["Kdskin"], w["Kdskin"]],
    }


def _num(v) -> str:
    return "" if v is None else f"{v:.2f}"


def markdown(results: list[dict]) -> str:
    twins = any("twin" in row[reg] for res in results for row in res["scores"] for reg in REGIONS)
    head = (
        "| reference | region | ΔE blurred | ΔE per pixel | texture floor | noise floor, blurred |"
    )
    rule = "|---|---|---:|---:|---:|---:|"
    if twins:
        head += " twin, blurred | twin, per pixel |"
        rule += "---:|---:|"
    lines = [head, rule]
    for res in results:
        for row in res["scores"]:
            for reg in REGIONS:
                r = row[reg]
                line = (
                    f"| {row['reference']} | {reg} | {r['dE_blurred']:.2f} | {r['dE']:.2f} | "
                    f"{r['texture_floor']:.2f} | {_num(r.get('noise_floor_blurred'))} |"
                )
                if twins:
                    line += f" {_num(r.get('twin_blurred'))} | {_num(r.get('twin'))} |"
                lines.append(line)
    lines += ["", "| fit | wall (s) | steps | converged | on a bound | Kd ↓ | area ↑ | skin ↓ |"]
    lines.append("|---|---:|---:|---|---|---|---|---|")
    for res in results:
        rep, ph = res["fit"]["report"], res["physical"]
        bounds = ", ".join(f"{k} ({v})" for k, v in rep.get("on_bounds", {}).items()) or "none"
        yes = {True: "yes", False: "**no**"}
        wall = res["fit"]["wall_seconds"]
        lines.append(
            f"| {res['name']} | {'—' if wall is None else f'{wall:.1f}'} | {rep['steps']} | "
            f"{rep['converged']} | {bounds} | {yes[ph['Kd_lower']]} | "
            f"{yes[ph['area_higher']]} | {yes[ph['skin_darker']]} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--refs", required=True, help="a make_references.py folder (manifest.toml)")
    p.add_argument("--out", required=True, help="folder for one fit folder per [[fit]]")
    p.add_argument("--only", help="comma-separated fit names (default: every [[fit]])")
    p.add_argument("--twins", help="the references made again with another --seed")
    p.add_argument("--rescore", action="store_true", help="score the fits in --out again")
    p.add_argument("--json", help="write every number here")
    a = p.parse_args(argv)
    if a.rescore and extra:
        p.error("--rescore fits nothing: no jaxfur fit arguments after --")
    with open(os.path.join(a.refs, "manifest.toml"), "rb") as fh:
        fits = tomllib.load(fh)["fit"]
    if a.only:
        fits = [f for f in fits if f["name"] in a.only.split(",")]
    results = []
    for fit in fits:
        out = os.path.join(a.out, fit["name"])
        res = existing_fit(out) if a.rescore else run_fit(a.refs, fit, out, extra)
        scores = score_targets(a.refs, fit, out, a.twins)
        results.append(
            {
                "name": fit["name"],
                "fit": res,
                "scores": scores,
                "physical": physical_direction(res["report"]["params"]),
            }
        )
    text = markdown(results)
    print(text)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
