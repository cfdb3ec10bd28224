"""The colour factors of a fit: what ``params.json`` carries besides the fur parameters.

A fit of a photograph (``jaxfur fit``'s photo free set) solves RGB factors of the hair albedo
and of the skin colour and intensity factors of the lights. They multiply

- the scene's albedo (its texture or uniform colour): ``albedo``;
- its skin colour (the ``[mesh] skin``, or the albedo when the scene has none): ``skin``;
- its light colours, one factor per light: ``lights``.

A parameter file holds them as ``"factors": {"albedo": [r, g, b], "skin": [r, g, b],
"lights": [f0, f1, ...]}``, each key only where the fit solved it (README, "The fitted
colours travel with params.json"). ``apply_factors`` scales a ``Scene`` (before the
G-buffer pass: textures are filtered linearly, so the G-buffer is scaled alike) and
``factor_gbuffer`` a G-buffer and its lights (what ``fitting.fitted_inputs`` renders a fit
with); the two follow one rule (``_scaled``) and are tested against each other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..model._gbuffer import GBuffer, Light


def _checked(values, n: int | None, name: str) -> tuple[float, ...] | None:
    if values is None:
        return None
    out = tuple(float(v) for v in values)
    if (n is not None and len(out) != n) or not out:
        raise ValueError(f"ColourFactors.{name} = {list(out)}: expected {n or 'some'} values")
    if not all(math.isfinite(v) and v >= 0 for v in out):
        raise ValueError(f"ColourFactors.{name} = {list(out)}: expected finite values >= 0")
    return out


@dataclass(frozen=True)
class ColourFactors:
    """RGB factors of the hair albedo and of the skin colour, and light intensity factors.

    Arguments
    ---------
    albedo
        ``(r, g, b)`` multiplying the scene's albedo, or ``None`` (not fitted: 1).
    skin
        ``(r, g, b)`` multiplying the scene's skin colour (the albedo where the scene has
        no skin colour), or ``None`` (1).
    lights
        One factor per light of the scene, multiplying its colour, or ``None`` (1).
    source
        How messages name where the factors came from (a file); not compared.

    Values are finite and ``>= 0`` (a ``ValueError`` otherwise).
    """

    albedo: tuple[float, ...] | None = None  # (r, g, b)
    skin: tuple[float, ...] | None = None  # (r, g, b)
    lights: tuple[float, ...] | None = None
    source: str = dataclasses.field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "albedo", _checked(self.albedo, 3, "albedo"))
        object.__setattr__(self, "skin", _checked(self.skin, 3, "skin"))
        object.__setattr__(self, "lights", _checked(self.lights, None, "lights"))

    def to_dict(self) -> dict:
        """The ``"factors"`` object of a parameter file.

        Returns
        -------
        ``{"albedo": [r, g, b], "skin": [r, g, b], "lights": [...]}``, the keys that are set.
        """
        return {
            k: list(getattr(self, k))
            for k in ("albedo", "skin", "lights")
            if getattr(self, k) is not None
        }

    def then(self, other: ColourFactors | None) -> ColourFactors:
        """The factors of ``other`` applied on top of these (their products).

        Arguments
        ---------
        other
            Factors relative to a scene that wears these (a fit started from them), or
            ``None``.

        Returns
        -------
        ``ColourFactors`` relative to the scene without either; a key is set where either
        sets it.
        """
        if other is None:
            return self

        def prod(a, b):
            if a is None or b is None:
                return a if b is None else b
            if len(a) != len(b):
                raise ValueError(f"factors of {len(a)} and {len(b)} lights do not compose")
            return tuple(x * y for x, y in zip(a, b))

        return ColourFactors(
            prod(self.albedo, other.albedo),
            prod(self.skin, other.skin),
            prod(self.lights, other.lights),
            source=self.source,
        )

    def light_factors(self, n_lights: int) -> tuple[float, ...]:
        """One factor per light of a scene of ``n_lights`` lights.

        Arguments
        ---------
        n_lights
            The scene's number of lights.

        Returns
        -------
        ``lights``, or ``n_lights`` ones; a ``ValueError`` (naming ``source``) when ``lights``
        has another length.
        """
        if self.lights is None:
            return (1.0,) * n_lights
        if len(self.lights) != n_lights:
            where = f"{self.source}: " if self.source else ""
            raise ValueError(
                f"{where}factors.lights gives {len(self.lights)} factor(s) for a scene of "
                f"{n_lights} light(s); expected one per light"
            )
        return self.lights


def _scaled(albedo, skin, factors: ColourFactors, xp, axis: int):
    """``(albedo, skin)`` times their factors, the channel on ``axis`` (``-1`` for a
    scene's ``(h, w, 3)`` or ``(3,)`` colours, ``-3`` for planar G-buffer planes). A skin
    factor, or an albedo factor where the skin is the albedo, gives the skin a colour of its
    own: the albedo it would have read (unscaled) times the skin factor."""

    def times(x, f):
        c = xp.asarray(f, x.dtype)
        return x * c.reshape((3,) + (1,) * (-axis - 1))

    if factors.albedo is None and factors.skin is None:
        return albedo, skin
    base = albedo if skin is None else skin
    new_skin = base if factors.skin is None else times(base, factors.skin)
    new_albedo = albedo if factors.albedo is None else times(albedo, factors.albedo)
    return new_albedo, new_skin


def _lights(lights, factors: ColourFactors) -> tuple[Light, ...]:
    fs = factors.light_factors(len(lights))
    return tuple(
        li if f == 1.0 else Light(li.direction, li.color * jnp.asarray(f, li.color.dtype))
        for li, f in zip(lights, fs)
    )


def apply_factors(scene, factors: ColourFactors | None):
    """A scene whose albedo, skin colour and light colours wear ``factors``.

    Arguments
    ---------
    scene
        A ``Scene`` (``load_scene``); not changed.
    factors
        The ``ColourFactors`` (a parameter file's ``"factors"``), or ``None``.

    Returns
    -------
    A new ``Scene`` (the same one for ``None``). ``factors.lights`` of another length than
    the scene's lights raises ``ValueError``.
    """
    if factors is None:
        return scene
    lights = _lights(scene.lights, factors)
    albedo, skin = _scaled(
        np.asarray(scene.albedo, np.float32),
        None if scene.skin is None else np.asarray(scene.skin, np.float32),
        factors,
        np,
        -1,
    )
    return dataclasses.replace(scene, albedo=albedo, skin=skin, lights=lights)


def factor_gbuffer(gbuffer: GBuffer, lights, factors: ColourFactors | None):
    """A G-buffer and lights that wear ``factors`` (``apply_factors`` after the G-buffer
    pass).

    Arguments
    ---------
    gbuffer
        A planar ``GBuffer`` (a leading target axis is fine).
    lights
        Its ``Light``s.
    factors
        The ``ColourFactors``, or ``None``.

    Returns
    -------
    ``(gbuffer, lights)``: the albedo and skin planes and the light colours times their
    factors.
    """
    if factors is None:
        return gbuffer, tuple(lights)
    albedo, skin = _scaled(gbuffer.albedo, gbuffer.skin, factors, jnp, -3)
    gb = dataclasses.replace(gbuffer, albedo=albedo, skin=skin)
    return gb, _lights(tuple(lights), factors)
