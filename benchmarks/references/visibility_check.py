"""The cast shadows' visibility (GL shadow maps) against Mitsuba's ray tests on one mesh.

    python benchmarks/references/visibility_check.py --scene DIR/NAME.toml [--json OUT]

An independent check of ``GBuffer.visibility`` (docs/model.md R31): jaxfur's shadow maps
(``gl/_shadow.py``, a 3 x 3 bilinear percentage-closer filter) against Mitsuba 3's exact
ray tests from the same surface points (``shadow_potential.visibility``: a shadow ray per
pixel centre, 0 or 1). Compared where the surface faces the light in full
(``N.L >= SHADOW_FACING``, where jaxfur's facing ramp is 1), per light: the share of the
object's pixels each calls shadowed, the share where they disagree (one below 1/2, the
other not) and the mean absolute difference. Disagreement is expected along shadow edges
only (the filter's ~2 texel footprint against a hard test at the pixel centre).

Needs the ``references`` extra (Mitsuba 3, ``DRJIT_LIBLLVM_PATH``: README.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import score_fit  # noqa: E402
import shadow_potential  # noqa: E402


def compare(scene) -> dict:
    """Per light: shadowed shares, disagreement and mean |difference| (facing pixels)."""
    import jaxfur
    from jaxfur.model._cast_shadow import SHADOW_FACING

    scene = dataclasses.replace(scene, cast_shadows=True)
    gb = jaxfur.scene_gbuffer(scene)
    v_gl = np.asarray(gb.visibility, np.float64)
    v_mi = shadow_potential.visibility(scene)
    mask = np.asarray(gb.mask, bool)
    n = np.asarray(gb.normal, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=0, keepdims=True), 1e-12)
    out = []
    for i, li in enumerate(scene.lights):
        L = np.asarray(li.direction, np.float64)
        facing = mask & (np.einsum("c,chw->hw", L / np.linalg.norm(L), n) >= SHADOW_FACING)
        a, b = v_gl[i][facing], v_mi[i][facing]
        out.append(
            {
                "facing_pixels": int(facing.sum()),
                "shadowed_gl": float((a < 0.5).mean()),
                "shadowed_mitsuba": float((b < 0.5).mean()),
                "disagree": float(((a < 0.5) != (b < 0.5)).mean()),
                "mean_abs_difference": float(np.abs(a - b).mean()),
            }
        )
    return {"lights": out}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", required=True, help="a jaxfur scene NAME.toml")
    p.add_argument("--json", help="write the comparison here")
    a = p.parse_args(argv)
    import jaxfur

    score_fit.report(compare(jaxfur.load_scene(a.scene)), a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
