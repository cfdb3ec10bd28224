"""Fit quality against a strand reference: CIE ΔE*ab per pixel and after a blur, per region.

    python benchmarks/references/score_fit.py --reference DIR/NAME.npy --scene DIR/NAME.toml
        (--fitted FIT.npy | --params FITDIR/params.json) [--fu F] [--twin TWIN.npy]
        [--json OUT]

The fitted image is ``--fitted`` (linear (3, h, w)), or jaxfur's render of the scene with
the fit's ``params.json`` (read by ``jaxfur.load_fit_params``, as ``jaxfur render
--params`` reads it: the fur parameters and the colour factors, which multiply the scene's
albedo, skin colour and light colours) at the scene's ``fu``. Regions: those of
``report.json`` (``jaxfur.fitting._regions``, one definition for both), over jaxfur's
object mask:

- ``silhouette``: the mask's outer band, 3 px wide;
- ``lit``: the key light (the brightest) at ``N.L > 0.2``, outside the band;
- ``shadowed``: the key light at ``N.L <= 0`` (lit by the fill only), outside the band;
- ``highlights``: the brightest 5 % of the blurred reference (luminance) in the mask.

``blurred`` is ΔE between both images after a Gaussian blur (σ = 3 px, taps to 3σ) normalised
within the mask (the black background never bleeds in). Floors: ``noise`` is ΔE between the
reference and the reference plus its Monte Carlo error estimate (``NAME.noise.npy``, half
the difference of the even and odd render passes); ``texture`` is ΔE between the reference
and its own blur: what a perfectly smooth image would score per pixel at best.

``twin`` (with ``--twin``): ΔE, per pixel and blurred, between the reference and its twin,
the same coat made again with other strands and samples (``make_references.py --seed 2``),
in the reference's own regions: what an image exactly as right as the reference scores.
The blur averages the strands out only at scales under its σ; what the twin keeps after it
is the coat's larger-scale structure (wet clumps, glints) that no two realisations share,
and, in the highlights (chosen as the reference's brightest pixels), the bias of choosing
them. If the two differ by independent, equal errors, the coat's expected image would score
about ``1/√2`` of the twin (for Gaussian errors, E|t₁| = E|t₁ − t₂|/√2).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np


def score(reference, fitted, mask, normal, lights, noise=None, twin=None) -> dict:
    """Mean ΔE per region, per pixel and blurred, plus the reference's floors (and the
    twin's ΔE, given ``twin``: another realisation of the reference, module doc)."""
    from jaxfur.fitting._regions import blur_within, delta_e, regions

    reference = np.asarray(reference, np.float64)
    fitted = np.asarray(fitted, np.float64)
    mask = np.asarray(mask, bool)
    reg = regions(normal, mask, lights, reference)
    de = delta_e(reference, fitted)
    blur_ref = blur_within(reference, mask)
    de_blur = np.where(mask, delta_e(blur_ref, blur_within(fitted, mask)), 0.0)
    texture = delta_e(reference, blur_ref)
    noise_de = None if noise is None else delta_e(reference, reference + np.asarray(noise))
    noise_blur = (
        None
        if noise is None
        else delta_e(blur_ref, blur_within(reference + np.asarray(noise), mask))
    )
    if twin is not None:
        twin = np.asarray(twin, np.float64)
        if twin.shape != reference.shape:
            raise ValueError(
                f"twin: shape {twin.shape}, expected the reference's {reference.shape}"
            )
        twin_de = delta_e(reference, twin)
        twin_blur = np.where(mask, delta_e(blur_ref, blur_within(twin, mask)), 0.0)
    out = {}
    for name, r in reg.items():
        row = {
            "pixels": int(r.sum()),
            "dE": float(de[r].mean()) if r.any() else None,
            "dE_blurred": float(de_blur[r].mean()) if r.any() else None,
            "texture_floor": float(texture[r].mean()) if r.any() else None,
        }
        if noise_de is not None and r.any():
            row["noise_floor"] = float(noise_de[r].mean())
            row["noise_floor_blurred"] = float(noise_blur[r].mean())
        if twin is not None and r.any():
            row["twin"] = float(twin_de[r].mean())
            row["twin_blurred"] = float(twin_blur[r].mean())
        out[name] = row
    lum = np.einsum("chw,c->hw", reference, [0.2126, 0.7152, 0.0722])
    out["light_outside_mask"] = float(lum[~mask].sum() / max(lum.sum(), 1e-30))
    return out


def fitted_render(scene_path: str, params_path: str, fu: float | None) -> np.ndarray:
    """The scene rendered with a fit's ``params.json`` (its fur and colour factors replace
    the scene's own ``[fur]``, as ``jaxfur render --scene S --params P`` does)."""
    import jaxfur

    fur = jaxfur.load_fit_params(params_path, "--params")
    scene = jaxfur.load_scene(scene_path, fur=fur)
    return np.asarray(jaxfur.render_scene(scene, fu=fu))


def add_fit_arguments(p: argparse.ArgumentParser) -> None:
    """``--reference``, ``--scene``, ``--params`` and ``--json``: what the "what a term
    would buy" scripts read (``shadow_potential.py``, ``lobe_potential.py``)."""
    p.add_argument("--reference", required=True, help="reference NAME.npy (linear)")
    p.add_argument("--scene", required=True, help="its jaxfur scene NAME.toml")
    p.add_argument("--params", required=True, help="params.json of a fit")
    p.add_argument("--json", help="write the scores here")


def load_fit(reference: str, scene_path: str, params_path: str) -> dict:
    """A fit against a reference: the ``scene``, its G-buffer's ``mask`` and ``normal``, the
    reference ``ref``, the fit's ``params`` (the parsed ``params.json``) and its render
    ``fit`` (float64)."""
    import jaxfur

    scene = jaxfur.load_scene(scene_path)
    gb = jaxfur.scene_gbuffer(scene)
    with open(params_path) as fh:
        params = json.load(fh)
    return {
        "scene": scene,
        "mask": np.asarray(gb.mask, bool),
        "normal": np.asarray(gb.normal, np.float64),
        "ref": np.load(reference).astype(np.float64),
        "params": params,
        "fit": fitted_render(scene_path, params_path, None).astype(np.float64),
    }


def brief(fit: dict, img, regions) -> dict:
    """``score`` of ``img`` against ``load_fit``'s reference, blurred and per-pixel ΔE of
    each of ``regions``."""
    s = score(fit["ref"], img, fit["mask"], fit["normal"], fit["scene"].lights)
    return {k: {"dE_blurred": s[k]["dE_blurred"], "dE": s[k]["dE"]} for k in regions}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reference", required=True, help="reference NAME.npy (linear)")
    p.add_argument("--scene", required=True, help="its jaxfur scene NAME.toml")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--fitted", help="fitted linear image (3, h, w) .npy")
    g.add_argument("--params", help="params.json of a fit")
    p.add_argument("--fu", type=float, help="wetness to render the fit at (default: scene's)")
    p.add_argument("--twin", help="the reference made again with another seed (NAME.npy)")
    p.add_argument("--json", help="write the scores here")
    p.add_argument("--save-fitted", help="write the fitted render here (.npy)")
    a = p.parse_args(argv)

    import jaxfur

    scene = jaxfur.load_scene(a.scene)
    gb = jaxfur.scene_gbuffer(scene)
    ref = np.load(a.reference).astype(np.float64)
    fitted = (np.load(a.fitted) if a.fitted else fitted_render(a.scene, a.params, a.fu)).astype(
        np.float64
    )
    if a.save_fitted:
        jaxfur.save_npy(a.save_fitted, fitted)
    noise_path = a.reference[: -len(".npy")] + ".noise.npy"
    noise = np.load(noise_path) if os.path.exists(noise_path) else None
    twin = None if a.twin is None else np.load(a.twin).astype(np.float64)
    res = score(ref, fitted, np.asarray(gb.mask), np.asarray(gb.normal), scene.lights, noise, twin)
    res["reference"], res["scene"] = a.reference, a.scene
    if a.twin:
        res["twin"] = a.twin
    res["fitted"] = a.fitted or a.params
    report(res, a.json)
    return 0


def report(res: dict, path: str | None) -> None:
    """Print the scores as JSON, and write them to ``path`` when one is given."""
    text = json.dumps(res, indent=2)
    if path:
        with open(path, "w") as fh:
            fh.write(text + "\n")
    print(text)


if __name__ == "__main__":
    sys.exit(main())
