"""Fits that see through a texture the model does not draw (``fit(texture_sigma=)``).

Strand references and photographs of fur vary from pixel to pixel (strands, glints) where
the model is smooth. Compared pixel by pixel in CIELAB, whose cube root is concave, such a
texture is met by an image darker than its local mean colour (Jensen's inequality: the mean
of the pixels' L* lies below the L* of their mean), most where the texture is strongest,
the highlights. The Jensen gap of an image ``x`` over a Gaussian ``B`` of ``sigma`` pixels
within the mask is ``gap(x) = Lab(B x) - B Lab(x)`` (>= 0 in L*).

The target's gap holds the texture's part and the part of the shading's own structure
(silhouettes, creases, terminators), which the model has too. ``fit`` therefore solves
twice: as asked, then against targets whose CIELAB is ``Lab(t) + gap(t) - gap(m)``, ``m``
the first solution's render: the texture's part of the gap is given back, so the fit meets
the CIELAB of the target's local mean colour where the texture is, and the target's own
structure stays. Both passes have the same shapes and options, so they share their
compiled programs.

``photo_defaults``: a photo fit (``target_kind="photo"``) sees through a texture of
``PHOTO_TEXTURE_PX`` with Huber's loss unless told otherwise; on the strand references the
two together fit 9 of 10 closer (blurred ΔE, README *Fitting*), either alone not.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from ..model._colour import D65_WHITE, _lab_to_linear, _linear_to_lab
from ..model._shading import shade
from ._checks import check_data
from ._regions import blur_within
from ._residuals import loss_space

# a photo fit's texture scale, in pixels: the strand references' glints and clumps (320x240;
# their metric blurs by the same 3 px)
PHOTO_TEXTURE_PX = 3.0
# below this (ΔE*ab, any pixel) the targets hold no texture to see through: a render of the
# model changes by ~1e-5 (float32), a strand reference by 4-11 at its most (0.4-1.1 mean)
NO_TEXTURE_DE = 0.01


def _lab(x):  # on the host, float64: no XLA program to compile
    return _linear_to_lab(np.asarray(x, np.float64), D65_WHITE, np)


def jensen_gap(image, mask, sigma: float) -> np.ndarray:
    """``Lab(B x) - B Lab(x)`` of one image (the module doc).

    Arguments
    ---------
    image
        ``(3, h, w)`` linear.
    mask
        ``(h, w)``: the blur's support (``_regions.blur_within``).
    sigma
        In pixels (> 0).

    Returns
    -------
    ``(3, h, w)`` float64 in CIELAB units; 0 where the blurred mask is.
    """
    m = np.asarray(mask, bool)
    (gap,), _ = _gaps([np.asarray(image, np.float64)], m, sigma)
    return gap


def _gaps(images, mask, sigma: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``jensen_gap`` of each image in one blur (the mask's normalisation shared), and
    each image's CIELAB: ``(gaps, labs)``."""
    labs = [_lab(x) for x in images]
    b = blur_within(np.concatenate([*images, *labs]), mask, sigma)
    k = len(images)
    gaps = [
        np.where(mask, _lab(b[3 * i : 3 * i + 3]) - b[3 * (k + i) : 3 * (k + i) + 3], 0.0)
        for i in range(k)
    ]
    return gaps, labs


def texture_targets(targets, fitted, masks, sigma: float) -> tuple[np.ndarray, float]:
    """Targets whose CIELAB is ``Lab(t) + gap(t) - gap(m)`` (the module doc), as linear
    images (the fit's loss takes their CIELAB again); outside the masks, unchanged.

    Arguments
    ---------
    targets, fitted
        ``(n, 3, h, w)`` linear: the targets and a first fit's renders of them.
    masks
        ``(n, h, w)``: the pixels each target is fitted on.
    sigma
        The texture's scale in pixels (> 0).

    Returns
    -------
    ``(targets, largest)``: ``(n, 3, h, w)`` float32, and the largest change of a pixel's
    CIELAB, in ΔE*ab.
    """
    out, largest = np.array(targets, np.float32), 0.0
    for i, (t, f, m) in enumerate(zip(out, np.asarray(fitted), np.asarray(masks, bool))):
        if not m.any():
            continue
        # the mask's bounding box holds every pixel that changes and all its blur reads
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        t, f, m = t[(..., *box)].astype(np.float64), f[(..., *box)], m[box]
        (gap_t, gap_f), (lab_t, _) = _gaps([t, f], m, sigma)
        change = gap_t - gap_f
        largest = max(largest, float(np.sqrt((change**2).sum(axis=0)).max()))
        new = _lab_to_linear(lab_t + change, D65_WHITE, np)
        out[(i, slice(None), *box)] = np.where(m, new, t)
    return out, largest


def second_targets(gbuffer, lights, targets, fus, mask, fit_fu, first, sigma: float):
    """The targets of the texture's second solve: ``texture_targets`` of ``fit``'s data
    against the first solve's renders; ``None`` where a render is not finite (nothing to
    correct by) or where no pixel changes by ``NO_TEXTURE_DE`` (the targets hold no texture
    the model does not draw, a render of the model: the second solve would solve the
    first's problem again).

    Arguments
    ---------
    gbuffer, lights, targets, fus, mask, fit_fu
        ``fit``'s data.
    first
        The first solve's ``FitResult``.
    sigma
        The texture's scale in pixels (> 0).

    Returns
    -------
    ``(targets, why)``: ``(n, 3, h, w)`` float32 and ``""``, or ``None`` and the reason.
    """
    checked, _, masks, _, per_view = check_data(gbuffer, targets, fus, mask, fit_fu)
    fitted = fitted_images(gbuffer, lights, first, per_view)
    if not np.isfinite(fitted).all():
        return None, "not run: the first solve's render is not finite"
    corrected, largest = texture_targets(checked, fitted, masks, sigma)
    if largest < NO_TEXTURE_DE:
        return None, f"not run: no texture (no target pixel changes by {NO_TEXTURE_DE} ΔE)"
    return corrected, ""


def fitted_images(gbuffer, lights, result, per_view: bool) -> np.ndarray:
    """``result``'s render of every target (its parameters, wetness and colour factors).

    Arguments
    ---------
    gbuffer, lights
        As given to ``fit`` (per view: a leading target axis, ``stack_views``).
    result
        ``fit``'s ``FitResult``.
    per_view
        Whether ``gbuffer`` and ``lights`` carry a target axis.

    Returns
    -------
    ``(n, 3, h, w)`` float64.
    """
    from ._fit import fitted_inputs

    out = []
    for i, fu in enumerate(result.fus):

        def view(x, i=i):
            return x[i]

        g = jax.tree_util.tree_map(view, gbuffer) if per_view else gbuffer
        li = jax.tree_util.tree_map(view, tuple(lights)) if per_view else lights
        g2, l2 = fitted_inputs(g, li, result)
        out.append(np.asarray(shade(g2, result.params, l2, fu=fu, kernel="native"), np.float64))
    return np.stack(out)


def photo_defaults(loss, texture_sigma, space, target_kind: str) -> tuple[str, float]:
    """``(loss, texture_sigma)`` of a fit, ``None`` giving the target kind's default: for
    a ``photo`` (an image the model did not make, with a texture it does not draw) Huber's
    loss and a texture of ``PHOTO_TEXTURE_PX`` (in the lab space), for a render least
    squares and none (README, *Fitting*: measured on the strand references). A texture
    sigma is checked: finite, >= 0, and > 0 only with the lab space."""
    photo = target_kind == "photo"
    resolved = loss_space(space, target_kind)
    if loss is None:
        loss = "huber" if photo else "l2"
    if texture_sigma is None:
        texture_sigma = PHOTO_TEXTURE_PX if photo and resolved == "lab" else 0.0
    sigma = texture_sigma
    if not (sigma >= 0 and math.isfinite(sigma)):
        raise ValueError(f"texture_sigma = {sigma!r}: expected a sigma >= 0 in pixels")
    if sigma > 0 and resolved != "lab":
        raise ValueError(
            f"texture_sigma = {sigma!r} with space {resolved!r}: it corrects CIELAB's "
            "curvature, so it needs space='lab' (in linear RGB a texture averages out)"
        )
    return loss, float(sigma)
