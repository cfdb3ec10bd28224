"""Loading the GLSL twin from package data, with ``#define``s generated from ``Features``."""

from __future__ import annotations

import functools
from importlib import resources

from ..model._features import Features

# The equation files, in dependency order, prepended to shading.frag.
_LIBRARY = ("safe.glsl", "tangents.glsl", "hair.glsl", "opacity.glsl", "wetness.glsl")


def _shader_dir():
    """The GLSL files: package data ``jaxfur/shaders`` (in the source tree a link to the
    top-level ``shaders/``; pyproject ships its files as package data)."""
    return resources.files("jaxfur") / "shaders"


@functools.cache
def shader_source(name: str) -> str:
    return (_shader_dir() / name).read_text()


def defines(f: Features) -> list[str]:
    """The same "leave out what the scene does not need" rule as the JAX kernel."""
    flags = {
        "TANGENT_MAP": f.tangent_map,
        "LOCAL_WETNESS": f.local_wetness,
        "DRYING": f.drying,
        "WET_DRY": f.wet_dry,
        "SKIN": f.skin,
        "MASK": f.mask,
        "SPECULAR": f.specular,
        "DIRECTIONAL": f.directional,
        "SURFACE_SHADOW": f.surface_shadow,
        "HAIR_SHADOW": f.hair_shadow,
        "FINITE_NI": f.finite_ni,
        "MIRROR": f.convention == "mirror",
    }
    out = [f"#define N_LIGHTS {f.n_lights}", f"#define N_LIGHTS_ARRAY {max(f.n_lights, 1)}"]
    return out + [f"#define {name}" for name, on in flags.items() if on]


def fragment_source(f: Features, extra: tuple[str, ...] = ()) -> str:
    """The shading pass; ``extra`` defines select the G-buffer layout (``GBUFFER_PACKED``,
    ``INVERT_WETNESS``)."""
    parts = ["#version 330 core", *defines(f), *(f"#define {d}" for d in extra)]
    parts += [shader_source(name) for name in _LIBRARY]
    parts.append(shader_source("shading.frag"))
    return "\n".join(parts)


def vertex_source() -> str:
    return "#version 330 core\n" + shader_source("fullscreen.vert")
