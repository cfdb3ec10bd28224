"""Loading the GLSL twin from package data, with ``#define``s generated from Python.

Two kinds of define come from here, so that nothing the twins share is typed twice:

- ``shared_constants``: the model's constants (thresholds, Table 3.1, the parameter
  fields, the sRGB transfer), read from the modules that own them;
- ``defines``: the terms a scene needs (``Features``), the same rule as the JAX kernel.

Every program (G-buffer, shading, forward, resolve) starts with ``header``.
"""

from __future__ import annotations

import functools
from importlib import resources

import numpy as np

from ..model import _cast_shadow, _colour, _opacity, _safe, _tangents, _wetness
from ..model._features import Features
from ..model._params import FIELDS, WET_FIELDS

# The equation files, in dependency order, prepended to shading.frag.
_LIBRARY = ("safe.glsl", "tangents.glsl", "hair.glsl", "opacity.glsl", "wetness.glsl")
# ... and to gbuffer.frag.
_GBUFFER_LIBRARY = ("safe.glsl", "tangents.glsl")


def _shader_dir():
    """The GLSL files: package data ``jaxfur/shaders`` (in the source tree a link to the
    top-level ``shaders/``; pyproject ships its files as package data)."""
    return resources.files("jaxfur") / "shaders"


@functools.cache
def shader_source(name: str) -> str:
    """The text of ``shaders/<name>``."""
    return (_shader_dir() / name).read_text()


def glsl_float(x: float) -> str:
    """A GLSL float literal that parses to the float32 nearest ``x``, as JAX rounds it."""
    return repr(float(x))  # repr always has a '.' or an exponent, and round-trips


def shared_constants() -> dict[str, float | int | tuple | str]:
    """The Python side of every constant the GLSL twin uses, by its ``#define`` name.

    Values are the Python objects themselves (a float, an int, a tuple of floats or of field
    names); ``constant_defines`` writes them as GLSL.
    """
    f32 = np.float32
    return {
        "EPS": _safe.eps(f32),
        "SQRT_TINY": _safe.tiny(f32) ** 0.5,
        "C_SATURATE": _opacity.C_SATURATE,
        "TANGENT_MAP_MIN_LENGTH": _tangents.TANGENT_MAP_MIN_LENGTH,
        "COMB_MIN_LENGTH": _tangents.COMB_MIN_LENGTH,
        "TABLE_3_1_SIZE": len(_wetness.TABLE_3_1_MAP_VALUES),
        "TABLE_3_1_MAP_VALUES": _wetness.TABLE_3_1_MAP_VALUES,
        "TABLE_3_1_LEVELS": _wetness.TABLE_3_1_LEVELS,
        "WETNESS_FLOOR": _wetness.WETNESS_FLOOR,
        "FUR_PARAMS_FIELDS": FIELDS,
        "WET_FIELDS": WET_FIELDS,
        "SRGB_LINEAR_KNEE": _colour.SRGB_LINEAR_KNEE,
        "SRGB_SLOPE": _colour.SRGB_SLOPE,
        "SRGB_SCALE": _colour.SRGB_SCALE,
        "SRGB_OFFSET": _colour.SRGB_OFFSET,
        "SRGB_GAMMA": _colour.SRGB_GAMMA,
        "SHADOW_MAP_SIZE": _cast_shadow.SHADOW_MAP_SIZE,
        "SHADOW_FACING": _cast_shadow.SHADOW_FACING,
        "SHADOW_DEPTH_BIAS": _cast_shadow.SHADOW_DEPTH_BIAS,
    }


def _glsl_value(name: str, v) -> str:
    if name == "FUR_PARAMS_FIELDS":  # the members of struct FurParams
        return "float " + ", ".join(v) + ";"
    if name == "WET_FIELDS":  # an X-macro: WET_FIELDS(F) applies F to each field
        return " ".join(f"F({field})" for field in v)
    if isinstance(v, tuple):
        return f"float[{len(v)}](" + ", ".join(glsl_float(x) for x in v) + ")"
    if isinstance(v, int):
        return str(v)
    return glsl_float(v)


@functools.cache
def constant_defines() -> tuple[str, ...]:
    """``#define`` lines for ``shared_constants``."""
    out = []
    for name, v in shared_constants().items():
        head = "WET_FIELDS(F)" if name == "WET_FIELDS" else name
        out.append(f"#define {head} {_glsl_value(name, v)}")
    return tuple(out)


def defines(f: Features) -> list[str]:
    """The same "leave out what the scene does not need" rule as the JAX kernel."""
    flags = {
        "TANGENT_MAP": f.tangent_map,
        "LOCAL_WETNESS": f.local_wetness,
        "DRYING": f.drying,
        "WETNESS_MAP": f.wetness_map,
        "DRYING_MAP": f.drying_map,
        "WET_DRY": f.wet_dry,
        "SKIN": f.skin,
        "MASK": f.mask,
        "SPECULAR": f.specular,
        "TINT": f.specular and f.tint,
        "SHIFT": f.specular and f.shift,
        "LOBE_K": f.specular and f.lobe_k,
        "VIEW_TERMINATOR": f.surface_shadow and f.view_terminator,
        "SECOND_LOBE": f.second_lobe,
        "FACET": f.second_lobe and f.facet,
        "DIRECTIONAL": f.directional,
        "SURFACE_SHADOW": f.surface_shadow,
        "HAIR_SHADOW": f.hair_shadow,
        "FINITE_NI": f.finite_ni,
        "MIRROR": f.convention == "mirror",
        "CAST_SHADOW": f.cast_shadow,
    }
    out = [f"#define N_LIGHTS {f.n_lights}", f"#define N_LIGHTS_ARRAY {max(f.n_lights, 1)}"]
    return out + [f"#define {name}" for name, on in flags.items() if on]


def header(flags: tuple[str, ...] = (), values: dict[str, int] | None = None) -> str:
    """``#version``, the shared constants, then ``#define FLAG`` and ``#define NAME value``."""
    lines = ["#version 330 core", *constant_defines()]
    lines += [f"#define {name}" for name in flags]
    lines += [f"#define {k} {v}" for k, v in (values or {}).items()]
    return "\n".join(lines) + "\n"


def fragment_source(f: Features, extra: tuple[str, ...] = ()) -> str:
    """The shading pass; ``extra`` flags select the G-buffer layout (``GBUFFER_PACKED``:
    the G-buffer pass's targets, whose vectors are unit: ``UNIT_FRAME``)."""
    if "GBUFFER_PACKED" in extra:  # the G-buffer pass's own targets: unit vectors
        extra = (*extra, "UNIT_FRAME")
    parts = [header(), *defines(f), *(f"#define {d}" for d in extra)]
    parts += [shader_source(name) for name in _LIBRARY]
    parts.append(shader_source("shading.frag"))
    return "\n".join(parts)


def gbuffer_sources(
    flags: tuple[str, ...], values: dict[str, int] | None = None
) -> tuple[str, str]:
    """Vertex and fragment source of the G-buffer pass with the given flags (``HAS_*``,
    ``VERTEX_*``, ``TWO_SIDED``, ``CAST_SHADOWS``) and ``values`` (``N_SHADOWS``,
    ``VISIBILITY_LOCATION``), defined in both stages."""
    head = header(flags, values)
    frag = head + "".join(shader_source(n) for n in _surface_library(flags))
    return head + shader_source("gbuffer.vert"), frag + shader_source("gbuffer.frag")


def _surface_library(flags) -> tuple[str, ...]:
    """The files the surface stage needs: the frame's, and the shadow lookup's."""
    return _GBUFFER_LIBRARY + (("shadow.glsl",) if "CAST_SHADOWS" in flags else ())


def shadow_sources() -> tuple[str, str]:
    """Vertex and fragment source of the shadow maps' depth pass (``gl/_shadow.py``)."""
    return header() + shader_source("gbuffer.vert"), header() + shader_source("shadow_depth.frag")


def forward_sources(
    f: Features, flags: tuple[str, ...], values: dict[str, int] | None = None
) -> tuple[str, str]:
    """Vertex and fragment source of the forward pass: the G-buffer pass's vertex stage and
    map flags (``HAS_*``, ``VERTEX_*``, ``TWO_SIDED``, ``CAST_SHADOWS`` with ``values``'
    ``N_SHADOWS``), ``forward.frag``'s surface in place of the G-buffer planes, then the
    shading pass (``FORWARD``)."""
    parts = [header(flags, values), *defines(f), "#define FORWARD", "#define UNIT_FRAME"]
    parts += [shader_source(name) for name in _LIBRARY]
    if "CAST_SHADOWS" in flags:
        parts.append(shader_source("shadow.glsl"))
    parts += [shader_source("forward.frag"), shader_source("shading.frag")]
    return header(flags) + shader_source("gbuffer.vert"), "\n".join(parts)


def depth_sources() -> tuple[str, str]:
    """Vertex and fragment source of the forward renderer's depth pre-pass."""
    return header() + shader_source("gbuffer.vert"), header() + shader_source("forward_depth.frag")


def resolve_source(ssaa: int, srgb: bool) -> str:
    """The SSAA resolve pass (with ``srgb``, also the sRGB encoding)."""
    flags = ("ENCODE_SRGB",) if srgb else ()
    return header(flags, {"SSAA": ssaa}) + shader_source("resolve.frag")


def vertex_source() -> str:
    """The full-screen triangle of the shading and resolve passes."""
    return header() + shader_source("fullscreen.vert")
