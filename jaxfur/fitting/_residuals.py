"""Image residuals: rendered minus target over the mask, for every target at once."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model._colour import linear_to_lab
from ..model._gbuffer import GBuffer, Light
from ..model._params import WetDry
from ..model._shading import shade

SPACES = ("linear", "lab")


def loss_space(space: str | None, target_kind: str) -> str | None:
    """The loss space of a fit: ``space``, or by default ``lab`` for a photo (ΔE is what
    a photo fit is judged by) and ``linear`` for a render (matched exactly). Not checked
    here (``FitProblem.make`` checks it against ``SPACES``)."""
    if space is not None:
        return space
    return "lab" if target_kind == "photo" else "linear"


def to_space(images, space: str):
    """Images in the loss space.

    Arguments
    ---------
    images
        Linear ``(..., 3, h, w)`` images.
    space
        ``linear`` RGB, or ``lab``: CIE L*a*b* divided by 100 (a residual of 0.01 is one
        ΔE*ab unit, perceptually even).

    Returns
    -------
    The images, same shape. An unknown space raises ``ValueError``.
    """
    if space == "linear":
        return images
    if space == "lab":
        flat = jnp.reshape(jnp.asarray(images), (-1, *images.shape[-3:]))
        return jnp.reshape(jax.vmap(linear_to_lab)(flat) / 100, images.shape)
    raise ValueError(f"unknown loss space {space!r}; choose from {', '.join(SPACES)}")


def image_residual(
    gb: GBuffer,
    wd: WetDry,
    lights,
    targets,
    fus,
    mask,
    per_view: bool = False,
    space: str = "linear",
):
    """``(shade - target) * mask`` of every target through ``vmap`` (the plain residual,
    without the hoisting of ``FitProblem.residual``: a reference and a building block).

    Arguments
    ---------
    gb, wd, lights
        The G-buffer, the parameters and the lights (``shade``'s).
    targets
        ``(n, 3, h, w)`` in the loss ``space`` (``to_space``).
    fus
        ``(n,)`` wetness of each target.
    mask
        ``(h, w)``, or ``(n, h, w)``: one per target.
    per_view
        The G-buffer, the mask and the lights (see ``stack_views``) carry a leading target
        axis.
    space
        ``linear`` or ``lab``.

    Returns
    -------
    An ``(n, 3, h, w)`` array in the dtype of the unknowns (float64 when x64 is on), as
    optimistix requires.

    Not flattened on purpose: optimistix takes any pytree of residuals, and on XLA CPU a
    ``reshape(-1)`` of the vmapped image de-fuses the shading kernel (25 ms instead of
    4.8 ms at 2 × 256², forward; 13.5 vs 7.6 ms for a 6-column Jacobian)."""

    def one(g, t, f, k, li):
        img = shade(g, wd, li, fu=f)
        return ((linear_to_lab(img) / 100 if space == "lab" else img) - t) * k

    if per_view:
        r = jax.vmap(one)(gb, targets, fus, mask, tuple(lights))
    elif mask.ndim == 3:  # one mask per target
        r = jax.vmap(lambda t, f, k: one(gb, t, f, k, lights))(targets, fus, mask)
    else:
        r = jax.vmap(lambda t, f: one(gb, t, f, mask, lights))(targets, fus)
    return r.astype(jnp.result_type(float))


def stack_views(gbuffers, lights) -> tuple[GBuffer, tuple]:
    """One G-buffer and one set of lights per target (several views or lightings) as the
    stacked ``GBuffer`` and lights ``fit`` takes.

    Arguments
    ---------
    gbuffers
        One ``GBuffer`` per target: the same size and the same optional maps.
    lights
        One sequence of ``Light``s per target; a view with fewer lights than another gets
        black ones (colour 0 adds exactly nothing).

    Returns
    -------
    ``(gbuffer, lights)``: every plane and light field with a leading target axis. Views of
    different sizes or maps raise ``ValueError``.
    """
    gbuffers, lights = list(gbuffers), [tuple(li) for li in lights]
    if len(gbuffers) != len(lights) or not gbuffers:
        raise ValueError(
            f"stack_views: {len(gbuffers)} G-buffers and {len(lights)} light sets; "
            "expected one of each per view"
        )

    def maps(g):
        return [
            f
            for f in ("mask", "wetness", "skin", "tangent_map", "drying", "visibility")
            if getattr(g, f) is not None
        ]

    want = maps(gbuffers[0])
    for i, (g, li) in enumerate(zip(gbuffers, lights)):
        if g.shape != gbuffers[0].shape:
            raise ValueError(
                f"view {i} is {g.shape[1]}x{g.shape[0]}, view 0 is "
                f"{gbuffers[0].shape[1]}x{gbuffers[0].shape[0]}: views must have one size"
            )
        have = maps(g)
        if have != want:
            raise ValueError(
                f"view {i} has the maps {have}, view 0 {want}: views must use the same maps"
            )
        if not li:
            raise ValueError(f"view {i} has no lights")
    # views with fewer lights get black ones (colour 0 adds exactly nothing to 3.19)
    n = max(len(li) for li in lights)
    lights = [
        li + tuple(Light(li[0].direction, (0.0, 0.0, 0.0)) for _ in range(n - len(li)))
        for li in lights
    ]
    stack = lambda *x: jnp.stack(x)  # noqa: E731
    gb = jax.tree_util.tree_map(stack, *gbuffers)
    return gb, tuple(jax.tree_util.tree_map(stack, *[li[j] for li in lights]) for j in range(n))
