"""Named dry/wet parameter sets from the thesis (chapter 4)."""

from __future__ import annotations

from collections.abc import Callable

from ._params import WetDry


def _default() -> WetDry:
    return WetDry.default()  # Tables 4.1 and 4.2 (SPEC 1 columns)


def _with(
    dry: dict | None = None, wet: dict | None = None, shared: dict | None = None
) -> Callable[[], WetDry]:
    def make() -> WetDry:
        base = WetDry.default()
        d = base.dry.replace(**(shared or {}), **(dry or {}))
        w = base.wet.replace(**(shared or {}), **(wet or {}))
        return WetDry(d, w)

    return make


PRESETS: dict[str, Callable[[], WetDry]] = {
    # Fig. 4.4(b): brown dachshund with Table 4.2.
    "brown_dachshund": _default,
    # Fig. 4.8: same parameters, black texture.
    "black_dachshund": _default,
    # Fig. 4.5: a black dachshund soaked, Ks = 0.4 at fu = 100 %.
    "black_wet_dachshund": _with(wet={"Ks": 0.4}),
    # Fig. 4.4(a): basset texture, Table 4.2.
    "basset": _default,
    # Fig. 3.4 / 4.7(b): white fur scatters forward and backward alike.
    "dalmatian": _with(shared={"rho_reflect": 0.5, "rho_transmit": 0.5}),
    # Table 4.3: other dog models, Ks 0.17 -> 0.22.
    "dog": _with(dry={"Ks": 0.17}, wet={"Ks": 0.22}),
    # Table 4.3: tiger, Ks 0.25 -> 0.33.
    "tiger": _with(dry={"Ks": 0.25}, wet={"Ks": 0.33}),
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
    """The named thesis preset as a ``WetDry``; ``ValueError`` lists the known names."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}") from None
