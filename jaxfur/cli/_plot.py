"""The loss-against-time plot of a fit report (PIL only: no plotting dependency)."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ..io._output import write_image


def loss_plot(history, path, title="loss against time") -> None:
    """A small PNG of log10(loss) against wall time at ``path`` (a path or ``io.OutputFile``)."""
    W, H, pad = 480, 300, 40
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    history = [h for h in history if np.isfinite(h[1])]
    if history:
        t = np.array([h[0] for h in history])
        L = np.log10(np.maximum(np.array([h[1] for h in history]), 1e-30))
        t1, l0, l1 = max(t.max(), 1e-9), L.min(), max(L.max(), L.min() + 1e-9)
        pts = [
            (pad + (W - 2 * pad) * ti / t1, H - pad - (H - 2 * pad) * (li - l0) / (l1 - l0))
            for ti, li in zip(t, L)
        ]
        d.line(pts, fill=(200, 60, 20), width=2)
        d.text((pad, 8), f"{title}: log10 loss {l1:.2f} .. {l0:.2f} over {t1:.2f} s", fill="black")
    d.rectangle([pad, pad, W - pad, H - pad], outline="black")
    write_image(path, img)
