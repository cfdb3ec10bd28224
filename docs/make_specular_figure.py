"""Where each specular form puts the highlight (SPEC 1 revision 2): docs/specular_forms.png.

    python docs/make_specular_figure.py        # writes docs/specular_forms.png

A unit sphere combed top to bottom (the analytic scene, hair lifted 0.15 off the skin),
the SPEC dry column with a raised specular (``Ks`` 0.6, ``p`` 30) so the lobe is easy to
see, on a black background; linear radiance, sRGB-encoded. Columns: ``specular="goldman"``
((3.2) as printed) | ``specular="mirror"`` (the revision-2 default). Rows: the light at the
eye, then a light from the upper left. With the light at the eye the printed form peaks
(``T.E = T.L``) on every hair facing the camera: a grey veil over the whole sphere; the
mirror cone (``T.E = -T.L``) keeps a highlight band where the hair is perpendicular to
the light. Each panel is also printed as the share of its covered pixels whose specular
term exceeds half its maximum.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from PIL import Image, ImageDraw  # noqa: E402

import jaxfur  # noqa: E402

SIZE = 200
LIGHTS = {
    "light at the eye": (0.0, 0.0, 1.0),
    "light from the upper left": (-0.6, 0.7, 0.5),
}


def panel(gb, form: str, light) -> tuple[np.ndarray, float]:
    p = jaxfur.FurParams(Ks=0.6, p=30.0, specular=form)
    img = np.asarray(jaxfur.shade(gb, p, [jaxfur.Light(light)]))
    spec = img - np.asarray(jaxfur.shade(gb, p.replace(Ks=0.0), [jaxfur.Light(light)]))
    m = np.asarray(gb.mask)
    s = spec[0][m]
    return img, float((s > 0.5 * s.max()).mean()) if s.max() > 0 else 0.0


def main() -> None:
    gb, _ = jaxfur.analytic_scene("sphere", SIZE)
    pad, label = 8, 18
    W = 2 * SIZE + 3 * pad
    H = len(LIGHTS) * (SIZE + label) + label + (len(LIGHTS) + 1) * pad
    sheet = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for c, form in enumerate(("goldman", "mirror")):
        x = pad + c * (SIZE + pad)
        title = f'specular="{form}"' + (" (default)" if form == "mirror" else " (printed 3.2)")
        draw.text((x + 4, pad), title, fill=(0, 0, 0))
        for r, (name, light) in enumerate(LIGHTS.items()):
            y = pad + label + r * (SIZE + label + pad)
            img, share = panel(gb, form, light)
            sheet.paste(Image.fromarray(jaxfur.to_uint8(img)), (x, y + label))
            draw.text((x + 4, y + 3), name, fill=(0, 0, 0))
            print(f"{form:8s} {name:27s} highlight covers {100 * share:5.1f} % of the sphere")
    out = ROOT / "docs" / "specular_forms.png"
    sheet.save(out)
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
