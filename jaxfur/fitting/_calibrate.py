"""The thesis' calibration from photographs (chapter 4.1, SPEC 5.3).

From dry and wet photographs of the same animal, in rectangles chosen by the user:

- diffuse: the relative darkening of the *median* L* of the diffuse patches,
  ``delta_d = (L*_dry - L*_wet) / L*_dry``, lowers ``Kd``: ``Kd_wet = Kd_dry (1 - delta_d)``;
- specular: the relative change of the *mean* L* of the grey-converted specular patches
  (``Y = 0.299 R + 0.587 G + 0.114 B`` on the sRGB values, eq. 4.1, then L* of that grey),
  ``delta_s = (L*_wet - L*_dry) / L*_dry``, raises ``Ks``: ``Ks_wet = Ks_dry (1 + delta_s)``.

Reading of the thesis where it is terse: it says the diffuse difference "was used to
decrement the diffuse and increment the specular component" and that the specular means
"provided an estimate of the intensity of the specular reflection"; we take the first
for ``Kd`` and the second, as a relative change, for ``Ks`` (with the thesis' own numbers,
-30 % and +30 %). The other wet-varying fields keep the base preset's wet values.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..model._colour import srgb_to_lab
from ..model._params import WetDry

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 in pixels, x1/y1 exclusive


@dataclass(frozen=True)
class Calibration:
    """The outcome of ``calibrate``.

    Arguments
    ---------
    params
        The calibrated ``WetDry``: the base's, with ``Kd`` and ``Ks`` of the wet side set.
    L_dry_median, L_wet_median
        Median L* of the diffuse patches, dry and wet.
    delta_diffuse
        ``(L*_dry - L*_wet) / L*_dry``: the relative darkening that lowers ``Kd``.
    L_dry_grey_mean, L_wet_grey_mean
        Mean L* of the grey-converted specular patches (eq. 4.1), dry and wet.
    delta_specular
        ``(L*_wet - L*_dry) / L*_dry`` of those: the relative change that raises ``Ks``.
    n_pixels
        Pixels in the diffuse patches (per image).
    """

    params: WetDry
    L_dry_median: float
    L_wet_median: float
    delta_diffuse: float
    L_dry_grey_mean: float
    L_wet_grey_mean: float
    delta_specular: float
    n_pixels: int

    def report(self) -> dict:
        """The JSON-able report: every field, ``params`` as its ``to_dict()``.

        Returns
        -------
        A dict of plain values.
        """
        return {
            k: (v if not isinstance(v, WetDry) else v.to_dict()) for k, v in self.__dict__.items()
        }


def _patches(img: np.ndarray, boxes: list[Box], where: str) -> np.ndarray:
    """The pixels ``(n, 3)`` of ``img`` (``(h, w, 3)`` sRGB in [0, 1]) inside ``boxes``."""
    h, w = img.shape[:2]
    out = []
    for b in boxes:
        x0, y0, x1, y1 = b
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise ValueError(
                f"{where}: box {x0},{y0},{x1},{y1} is empty or outside the {w}x{h} image"
            )
        out.append(img[y0:y1, x0:x1].reshape(-1, 3))
    return np.concatenate(out)


def _L(pixels: np.ndarray) -> np.ndarray:
    return np.asarray(srgb_to_lab(jnp.asarray(pixels.T, jnp.float32)))[0]


def calibrate(
    dry: np.ndarray,
    wet: np.ndarray,
    boxes: list[Box],
    spec_boxes: list[Box] | None = None,
    base: WetDry | None = None,
) -> Calibration:
    """Dry/wet parameters from two sRGB photographs of one animal (the module doc).

    Arguments
    ---------
    dry, wet
        ``(h, w, 3)`` sRGB images in [0, 1], dry and wet, of the same view.
    boxes
        The diffuse patches: ``(x0, y0, x1, y1)`` pixel rectangles (``x1``/``y1``
        exclusive), the same in both images.
    spec_boxes
        The specular patches (default: ``boxes``).
    base
        The parameters to start from (default ``WetDry.default()``): the dry side and the
        wet fields other than ``Kd`` and ``Ks`` are kept.

    Returns
    -------
    A ``Calibration``. A box outside an image, black patches or a negative coefficient
    raise ``ValueError`` naming the image and the box.
    """
    base = base or WetDry.default()
    spec_boxes = spec_boxes or boxes
    pd, pw = _patches(dry, boxes, "dry image"), _patches(wet, boxes, "wet image")
    L_dry, L_wet = float(np.median(_L(pd))), float(np.median(_L(pw)))
    if L_dry <= 0:
        raise ValueError("dry image: the diffuse patches are black (median L* = 0); choose lit fur")
    delta_d = (L_dry - L_wet) / L_dry

    def grey(p):  # eq. 4.1 on the sRGB values, as three equal channels
        return np.repeat((p @ np.array([0.299, 0.587, 0.114]))[:, None], 3, axis=1)

    gd, gw = (
        grey(_patches(dry, spec_boxes, "dry image")),
        grey(_patches(wet, spec_boxes, "wet image")),
    )
    G_dry, G_wet = float(np.mean(_L(gd))), float(np.mean(_L(gw)))
    if G_dry <= 0:
        raise ValueError("dry image: the specular patches are black (mean L* = 0)")
    delta_s = (G_wet - G_dry) / G_dry
    Kd_wet = float(base.dry.Kd) * (1 - delta_d)
    Ks_wet = float(base.dry.Ks) * (1 + delta_s)
    if Kd_wet < 0 or Ks_wet < 0:
        raise ValueError(
            f"calibration gives a negative coefficient (Kd_wet = {Kd_wet:g}, Ks_wet = {Ks_wet:g}); "
            "check the patches"
        )
    wd = WetDry(base.dry, base.wet.replace(Kd=Kd_wet, Ks=Ks_wet))
    return Calibration(wd, L_dry, L_wet, delta_d, G_dry, G_wet, delta_s, len(pd))
