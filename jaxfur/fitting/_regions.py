"""What a fit could not explain, per region: ΔE*ab maps and statistics (host, NumPy).

Regions of one view, from its G-buffer and lights (issue 11's diagnosis):

- ``silhouette``: the band of ``SILHOUETTE_PX`` pixels inside the object's outline;
- ``lit``: the object inside the band where the key light (the brightest) faces the
  surface, ``N·L > KEY_LIT_COS`` (off the terminator);
- ``shadowed``: the object inside the band where it does not reach it, ``N·L <= 0``;
- ``highlights``: the brightest 5 % of the target over the object, by the luminance ``Y``
  of the target blurred as below (the highlight bands, not single glints);
- ``all``: the whole object.

``benchmarks/references/score_fit.py`` scores with these same regions.

Per region: the pixel count, the mean and 95th percentile ΔE*ab per pixel, the mean ΔE of
the two images blurred by a Gaussian of ``BLUR_PX`` pixels (normalised within the object,
so the background does not bleed in: the strand texture averages out, what remains is the
shading), and the mean L* of target and fit.
"""

from __future__ import annotations

import functools

import numpy as np

from ..model._colour import _RGB_TO_XYZ, D65_WHITE

SILHOUETTE_PX = 3
BLUR_PX = 3.0
HIGHLIGHT_FRACTION = 0.05
KEY_LIT_COS = 0.2
REGIONS = ("all", "lit", "shadowed", "silhouette", "highlights")

_M = np.array(_RGB_TO_XYZ)  # linear sRGB -> XYZ: one source with model/_colour.py
_WHITE = np.array(D65_WHITE)


def lab(rgb) -> np.ndarray:
    """CIE L*a*b* (D65) on the host, as ``linear_to_lab``.

    Arguments
    ---------
    rgb
        Planar linear sRGB ``(3, ...)``.

    Returns
    -------
    ``(3, ...)`` L*, a*, b* in float64.
    """
    rgb = np.asarray(rgb, np.float64)
    xyz = [
        (_M[i, 0] * rgb[0] + _M[i, 1] * rgb[1] + _M[i, 2] * rgb[2]) / _WHITE[i] for i in range(3)
    ]
    d = 6 / 29
    f = [np.where(v > d**3, np.cbrt(np.maximum(v, d**3)), v / (3 * d * d) + 4 / 29) for v in xyz]
    return np.stack([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def delta_e(a, b, mask=None) -> np.ndarray:
    """ΔE*ab (CIE 1976) per pixel.

    Arguments
    ---------
    a, b
        Planar linear images ``(3, h, w)``.
    mask
        Optional ``(h, w)``: compute only inside its bounding box (0 elsewhere).

    Returns
    -------
    ``(h, w)`` float64.
    """
    a, b = np.asarray(a), np.asarray(b)
    box = (slice(None), slice(None)) if mask is None else _bbox(np.asarray(mask, bool))
    out = np.zeros(a.shape[1:])
    if box is not None:
        out[box] = np.sqrt(np.sum((lab(a[(..., *box)]) - lab(b[(..., *box)])) ** 2, axis=0))
    return out


def _bbox(mask, pad: int = 0):
    """The slices of ``mask``'s bounding box grown by ``pad`` pixels (clipped to the
    image); None for an empty mask."""
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    if rows.size == 0:
        return None
    return (
        slice(max(rows[0] - pad, 0), rows[-1] + pad + 1),
        slice(max(cols[0] - pad, 0), cols[-1] + pad + 1),
    )


def _gaussian_taps(sigma: float) -> np.ndarray:
    """The 1-D Gaussian's taps out to 3 sigma (at least one a side), normalised."""
    half = max(1, int(np.ceil(3 * sigma)))
    t = np.arange(-half, half + 1)
    k = np.exp(-0.5 * (t / sigma) ** 2)
    return k / k.sum()


_BLOCK = 64  # output samples a matrix product
_ROWS = 32  # rows a product: 32 x 82 x 64 multiply-adds, under OpenBLAS's threading threshold


def _blur_last(x, k) -> np.ndarray:
    """``x`` blurred along its last axis by taps ``k``, zero outside: in blocks of
    ``_BLOCK`` outputs, each the product of the inputs it reaches with the band of the
    convolution matrix (a few BLAS calls, where shifted sums were a pass over the image a
    tap). The rows go in stacks of ``_ROWS`` (one ``matmul`` call, a small product each):
    small products run on the calling thread, where large ones woke OpenBLAS's threads,
    which then spin for a while, taking the core the PNG encoders of ``jaxfur fit`` use."""
    half, n = len(k) // 2, x.shape[-1]
    lead = x.shape[:-1]
    rows = x.reshape(-1, n)
    m = rows.shape[0]
    if m % _ROWS:
        rows = np.concatenate([rows, np.zeros((_ROWS - m % _ROWS, n))])
    out = np.empty(rows.shape)
    for a in range(0, n, _BLOCK):
        b = min(a + _BLOCK, n)
        lo, hi = max(a - half, 0), min(b + half, n)
        d = np.arange(lo, hi)[:, None] - np.arange(a, b)[None, :]  # input - output
        band = np.where(np.abs(d) <= half, k[np.clip(d + half, 0, 2 * half)], 0.0)
        stacked = rows[:, lo:hi].reshape(-1, _ROWS, hi - lo)
        out[:, a:b] = (stacked @ band).reshape(-1, b - a)
    return out[:m].reshape(*lead, n)


def blur_within(img, mask, sigma: float = BLUR_PX) -> np.ndarray:
    """Gaussian blur inside a mask: ``B(m x) / B(m)`` (normalised convolution).

    Arguments
    ---------
    img
        ``(c, h, w)``.
    mask
        ``(h, w)``.
    sigma
        In pixels (taps out to 3 sigma).

    Returns
    -------
    ``(c, h, w)`` float64, defined wherever the blurred mask is (0 where it is not).
    """
    img, m = np.asarray(img, np.float64), np.asarray(mask, np.float64)
    out = np.zeros(img.shape)
    # only the mask's bounding box and the kernel's reach: beyond it both sums are 0
    box = _bbox(m > 0, pad=max(1, int(np.ceil(3 * sigma))))
    if box is None:
        return out
    img, m = img[(..., *box)], m[box]
    k = _gaussian_taps(sigma)

    def blur(x):  # separable: the rows, then the columns
        return np.swapaxes(_blur_last(np.swapaxes(_blur_last(x, k), -1, -2), k), -1, -2)

    num, den = blur(img * m), blur(m)
    out[(..., *box)] = np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0)
    return out


def _erode(mask, px: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(px):
        p = np.pad(out, 1, constant_values=False)
        out = out & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return out


def _along(v, planes) -> np.ndarray:
    """``sum_c v[c] planes[c]`` for a 3-vector and ``(3, h, w)`` planes, as three products
    and two sums: ``tensordot`` made it a BLAS product, whose woken threads then spin for a
    while, taking the core the PNG encoders use."""
    return v[0] * planes[0] + v[1] * planes[1] + v[2] * planes[2]


def regions(normal, mask, lights, target, blurred_target=None) -> dict:
    """The regions of one view (see the module doc).

    Arguments
    ---------
    normal
        ``(3, h, w)`` surface normals.
    mask
        ``(h, w)``: the object.
    lights
        A sequence of ``Light`` (the brightest is the key light).
    target
        ``(3, h, w)`` linear (its brightest pixels, blurred within the object, are the
        highlights).
    blurred_target
        ``blur_within(target, mask)``, where the caller has it already.

    Returns
    -------
    ``{name: (h, w) bool}`` for every name of ``REGIONS``.
    """
    mask = np.asarray(mask, bool)
    n = np.asarray(normal, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=0, keepdims=True), 1e-12)
    key = max(lights, key=lambda li: float(np.sum(np.asarray(li.color))))
    L = np.asarray(key.direction, np.float64)
    L = L / np.linalg.norm(L)
    nl = _along(L, n)
    bt = blur_within(target, mask) if blurred_target is None else blurred_target
    Y = _along(_M[1], bt)
    cut = np.quantile(Y[mask], 1 - HIGHLIGHT_FRACTION) if mask.any() else np.inf
    inner = _erode(mask, SILHOUETTE_PX)
    return {
        "all": mask,
        "lit": inner & (nl > KEY_LIT_COS),
        "shadowed": inner & (nl <= 0),
        "silhouette": mask & ~inner,
        "highlights": mask & (Y >= cut),
    }


def region_stats(fitted, target, masks: dict, object_mask) -> dict:
    """ΔE statistics per region.

    Arguments
    ---------
    fitted, target
        ``(3, h, w)`` linear images.
    masks
        ``regions``' masks.
    object_mask
        ``(h, w)``: the object (the blur stays within it).

    Returns
    -------
    Per region: ``pixels``, ``mean_dE``, ``p95_dE``, ``blurred_mean_dE`` (σ = ``BLUR_PX``
    px within the object), ``target_L`` and ``fit_L`` (mean L*); ``{"pixels": 0}`` for an
    empty region.
    """
    fitted, target = np.asarray(fitted, np.float64), np.asarray(target, np.float64)
    om = np.asarray(object_mask, bool)
    masks = {name: np.asarray(m, bool) for name, m in masks.items()}
    # every statistic is over pixels of the object or the regions: work on those only
    sel = np.logical_or.reduce([om, *masks.values()])
    return _stats(fitted, target, None, om, masks, sel)[1]


def diagnose(fitted, target, normal, object_mask, lights) -> tuple[np.ndarray, dict]:
    """``delta_e`` over the object and ``region_stats`` of the ``regions``, with every map
    (CIELAB of both images, the blurred images) computed once.

    Arguments
    ---------
    fitted, target
        ``(3, h, w)`` linear images.
    normal
        ``(3, h, w)`` surface normals.
    object_mask
        ``(h, w)``: the object.
    lights
        A sequence of ``Light`` (the brightest is the key light).

    Returns
    -------
    ``(dE, stats)``: ``(h, w)`` float64 ΔE*ab per pixel of the object (0 elsewhere) and
    ``region_stats``' dict.
    """
    fitted, target = np.asarray(fitted, np.float64), np.asarray(target, np.float64)
    om = np.asarray(object_mask, bool)
    blurred = blur_within(np.concatenate([fitted, target]), om)  # one blur of both
    masks = regions(normal, om, lights, target, blurred_target=blurred[3:])
    de_sel, stats = _stats(fitted, target, blurred, om, masks, om)  # the regions lie in it
    de = np.zeros(om.shape)
    de[om] = de_sel
    return de, stats


def _stats(fitted, target, blurred, om, masks: dict, sel) -> tuple[np.ndarray, dict]:
    """ΔE per pixel of ``sel`` (a mask holding every region) and the statistics per region
    (``region_stats``); ``blurred``: ``blur_within`` of ``fitted`` and ``target``
    concatenated (``None``: blurred here)."""
    if not sel.any():
        return np.zeros(0), {name: {"pixels": 0} for name in masks}
    if blurred is None:
        blurred = blur_within(np.concatenate([fitted, target]), om)
    # CIELAB of the four images' selected pixels in one call
    parts = (fitted[:, sel], target[:, sel], blurred[:3, sel], blurred[3:, sel])
    four = lab(np.concatenate(parts, axis=1))
    lab_f, lab_t, lab_bf, lab_bt = np.split(four, 4, axis=1)
    de = np.sqrt(np.sum((lab_f - lab_t) ** 2, axis=0))
    de_b = np.sqrt(np.sum((lab_bf - lab_bt) ** 2, axis=0))
    lf, lt = lab_f[0], lab_t[0]
    out = {}
    for name, m in masks.items():
        m = m[sel]
        if not m.any():
            out[name] = {"pixels": 0}
            continue
        out[name] = {
            "pixels": int(m.sum()),
            "mean_dE": float(de[m].mean()),
            "p95_dE": float(np.quantile(de[m], 0.95)),
            "blurred_mean_dE": float(de_b[m].mean()),
            "target_L": float(lt[m].mean()),
            "fit_L": float(lf[m].mean()),
        }
    return de, out


def heat(values, mask, vmax: float = 20.0) -> np.ndarray:
    """A heat map: 0 black, ``vmax`` and above white, through red and yellow.

    Arguments
    ---------
    values
        ``(h, w)`` (ΔE per pixel).
    mask
        ``(h, w)``: outside it, mid grey.
    vmax
        The value shown white.

    Returns
    -------
    ``(h, w, 3)`` uint8: the ramp's 766 colours, red rising first, then green, then blue,
    one code a step of ``vmax / 765``.
    """
    t = np.clip(np.asarray(values, np.float32) * np.float32(765 / vmax), 0, 765)
    out = np.take(_heat_ramp(), np.rint(t).astype(np.intp), axis=0)
    out[~np.asarray(mask, bool)] = 128
    return out


@functools.cache
def _heat_ramp() -> np.ndarray:
    """``(766, 3)`` uint8: step ``i`` is red ``i``, green ``i - 255``, blue ``i - 510``, each
    clipped to 0..255."""
    i = np.arange(766)[:, None] - np.array([0, 255, 510])
    return np.clip(i, 0, 255).astype(np.uint8)
