"""What a second, sharp, white specular lobe would buy: a fit's render plus ``k`` times a
lobe of exponent ``p2`` that ``f_dir`` leaves alone, scored against a strand reference
(issue 11: which physical term pays; not a model term).

    python benchmarks/references/lobe_potential.py --reference DIR/NAME.npy \\
        --scene DIR/NAME.toml --params FITDIR/params.json [--p2 20,40,80,160] \\
        [--k 0.05,0.1,0.2,0.3,0.5] [--json OUT]

The model's one lobe comes out broad and tinted in the fits (``p`` 5-6, ``tint`` ~0.9: it
stands in for the coloured, broad TRT lobe of real hair), and the references' brightest
band is sharper and whiter (the strands' primary reflection, R, of the ``hair`` BSDF).
Here the lobe image is jaxfur's own render of the fit's ``params.json`` with every term but
a white specular lobe switched off (``Kd = Kdskin = 0``, ``Ks = 1``, ``p = p2``, ``tint =
shift = 0``, ``rho_reflect = rho_transmit = 1``: ``w_hair f_surface max(0, base)^p2`` a
light, with the fitted opacity, lights and cast shadows), added to the fitted render at
each ``k`` of a grid; the best ``(p2, k)`` by blurred ΔE is reported beside the render as
it is. Nothing is fitted again: a lower bound on what a fit with such a lobe would reach.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import score_fit  # noqa: E402

REGIONS = ("all", "lit", "shadowed", "silhouette", "highlights")
LOBE_ONLY = dict(Kd=0.0, Kdskin=0.0, Ks=1.0, tint=0.0, shift=0.0, rho_reflect=1.0)


def lobe_render(scene_path: str, params: dict, p2: float) -> np.ndarray:
    """The fit's white lobe alone at exponent ``p2`` (see the module doc)."""
    q = json.loads(json.dumps(params))
    for side in ("dry", "wet"):
        q[side].update(LOBE_ONLY, p=float(p2), rho_transmit=1.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "lobe.json")
        with open(path, "w") as fh:
            json.dump(q, fh)
        return score_fit.fitted_render(scene_path, path, None).astype(np.float64)


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    score_fit.add_fit_arguments(p)
    p.add_argument("--p2", default="20,40,80,160", help="lobe exponents to try")
    p.add_argument("--k", default="0.05,0.1,0.2,0.3,0.5", help="lobe strengths to try")
    a = p.parse_args(argv)

    fit = score_fit.load_fit(a.reference, a.scene, a.params)
    res = {"fit": score_fit.brief(fit, fit["fit"], REGIONS), "best": None}
    best = res["fit"]["all"]["dE_blurred"]
    for p2 in _floats(a.p2):
        lobe = lobe_render(a.scene, fit["params"], p2)
        for k in _floats(a.k):
            s = score_fit.brief(fit, fit["fit"] + k * lobe, REGIONS)
            if s["all"]["dE_blurred"] < best:
                best, res["best"] = s["all"]["dE_blurred"], {"p2": p2, "k": k, **s}
    score_fit.report(res, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
