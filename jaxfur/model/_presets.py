"""Named dry/wet parameter sets from the thesis (chapter 4)."""

from __future__ import annotations

from collections.abc import Callable

from ._params import WetDry


def _with(wet: dict | None = None, **dry) -> Callable[[], WetDry]:
    """A preset: the SPEC dry column with ``dry`` changes, its wet column by the SPEC ratios
    (``WET_RATIOS``) except where ``wet`` gives a thesis table's own value."""

    def make() -> WetDry:
        return WetDry.from_dry(wet=wet, **dry)

    return make


PRESETS: dict[str, Callable[[], WetDry]] = {
    # Fig. 4.4(b): brown dachshund with Table 4.2.
    "brown_dachshund": _with(),
    # Fig. 4.8: same parameters, black texture.
    "black_dachshund": _with(),
    # Fig. 4.5: a black dachshund soaked, "Ks = 0,4 e fu = 100%" (not the +30 % ratio).
    "black_wet_dachshund": _with(wet={"Ks": 0.4}),
    # Fig. 4.4(a): basset texture, Table 4.2.
    "basset": _with(),
    # Fig. 3.4 / 4.7(b): white fur scatters forward and backward alike (shared fields).
    "dalmatian": _with(rho_reflect=0.5, rho_transmit=0.5),
    # Table 4.3: other dog models, Ks 0.17 -> 0.22 (0.17 x 1.3 = 0.221, the table rounds).
    "dog": _with(Ks=0.17, wet={"Ks": 0.22}),
    # Table 4.3: tiger, Ks 0.25 -> 0.33 (0.25 x 1.3 = 0.325).
    "tiger": _with(Ks=0.25, wet={"Ks": 0.33}),
}

# A representative linear albedo per preset, for scenes without a texture.
PRESET_ALBEDO: dict[str, tuple[float, float, float]] = {
    "brown_dachshund": (0.30, 0.13, 0.05),
    "black_dachshund": (0.025, 0.022, 0.02),
    "black_wet_dachshund": (0.025, 0.022, 0.02),
    "basset": (0.45, 0.25, 0.10),
    "dalmatian": (0.80, 0.80, 0.76),
    "dog": (0.35, 0.20, 0.09),
    "tiger": (0.60, 0.25, 0.04),
}


def preset(name: str) -> WetDry:
    """The named thesis preset (chapter 4) as a ``WetDry``.

    Arguments:
        name: one of ``PRESETS``.

    Returns:
        The dry/wet pair; wet columns follow the SPEC ratios except where the thesis
        prints a value (Table 4.3, Fig. 4.5).

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}") from None
