"""The GLSL twin and the JAX model share names, arities and constants (issue 8, item 3).

- every function defined in ``shaders/*`` has a JAX function (or method) of the same name in
  ``jaxfur.model`` with as many positional parameters as the GLSL one has inputs (GLSL
  ``out`` parameters are the JAX function's extra return values; static choices such as the
  specular form are keyword-only in JAX and ``#define``s in GLSL);
- every generated ``#define`` with a value equals the Python constant it stands for, and no
  shader types one of those values itself.
"""

import importlib
import inspect
import pathlib
import pkgutil
import re

import numpy as np
import pytest

import jaxfur.model
from jaxfur.gl._program import header, shared_constants
from jaxfur.model import _cast_shadow, _colour, _opacity, _tangents, _wetness
from jaxfur.model._params import FIELDS, WET_FIELDS

SHADERS = pathlib.Path(__file__).resolve().parents[2] / "shaders"

# GLSL names that differ from their JAX twin's, and why.
RENAMED = {"normalize_or": "normalize"}  # GLSL reserves `normalize` (a built-in)
# GLSL functions without a JAX twin, and why (kept small).
GLSL_ONLY = {
    "main": "the entry point of each shader stage",
    "log1m": "log1p(-a), which GLSL lacks (jnp.log1p on the JAX side)",
    "log1m_series": "log1m's series alone: safe_pow's two sides share one log (llvmpipe "
    "evaluates both sides of a branch)",
    "one_minus_exp_neg": "-expm1(-c), which GLSL lacks (jnp.expm1 on the JAX side)",
}
_KEYWORDS = {"if", "for", "while", "switch", "return", "else"}


def _strip(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    src = re.sub(r"//[^\n]*", "", src)
    return "\n".join(line for line in src.splitlines() if not line.lstrip().startswith("#"))


def glsl_functions() -> dict[str, tuple[str, int]]:
    """Function definitions (not prototypes) of every shader: name -> (file, in-params)."""
    out = {}
    pattern = re.compile(r"\b(\w+)\s+(\w+)\s*\(([^()]*)\)\s*\{", re.S)
    for path in sorted(SHADERS.iterdir()):
        for ret, name, params in pattern.findall(_strip(path.read_text())):
            if ret in _KEYWORDS or name in _KEYWORDS:
                continue
            args = [a.split() for a in params.split(",") if a.strip() and a.strip() != "void"]
            n_in = sum(1 for a in args if a[0] != "out")
            if name != "main":  # one per stage
                assert name not in out, f"{name} defined twice ({out[name][0]}, {path.name})"
            out[name] = (path.name, n_in)
    return out


def _positional(fn, method: bool) -> int:
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    params = [p for p in inspect.signature(fn).parameters.values() if p.kind in kinds]
    return len(params) - (1 if method else 0)


def jax_functions() -> dict[str, list[int]]:
    """Functions and methods defined in jaxfur.model's modules: name -> positional counts."""
    out: dict[str, list[int]] = {}
    for info in pkgutil.iter_modules(jaxfur.model.__path__):
        mod = importlib.import_module(f"jaxfur.model.{info.name}")
        for name, obj in vars(mod).items():
            if inspect.isfunction(obj) and obj.__module__ == mod.__name__:
                out.setdefault(name, []).append(_positional(obj, False))
            elif inspect.isclass(obj) and obj.__module__ == mod.__name__:
                for mname, m in vars(obj).items():
                    if inspect.isfunction(m) and not mname.startswith("__"):
                        out.setdefault(mname, []).append(_positional(m, True))
    return out


def test_the_parser_sees_the_shaders():
    funcs = glsl_functions()
    # a few by hand, so a parser that finds nothing cannot pass the test below
    assert funcs["specular_base"] == ("hair.glsl", 4)  # + out one_minus_base
    assert funcs["hair_frame"] == ("tangents.glsl", 4)  # + out N, T, E
    assert funcs["local_wetness"] == ("wetness.glsl", 3)
    assert funcs["srgb_encode"] == ("resolve.frag", 1)
    assert len(funcs) >= 25


def test_every_glsl_function_has_a_jax_twin_of_the_same_arity():
    jax_fns = jax_functions()
    problems = []
    for name, (where, n_in) in glsl_functions().items():
        if name in GLSL_ONLY:
            continue
        twin = RENAMED.get(name, name)
        if twin not in jax_fns:
            problems.append(f"{where}: {name} has no JAX function {twin} in jaxfur.model")
        elif n_in not in jax_fns[twin]:
            problems.append(f"{where}: {name} takes {n_in}, JAX {twin} {jax_fns[twin]}")
    assert not problems, "\n".join(problems)


def test_glsl_only_list_is_small_and_used():
    funcs = glsl_functions()
    assert set(GLSL_ONLY) <= set(funcs) and set(RENAMED) <= set(funcs)
    assert len(GLSL_ONLY) + len(RENAMED) <= 5


def _defines() -> dict[str, str]:
    out = {}
    for line in header().splitlines():
        m = re.match(r"#define (\w+(?:\(\w+\))?) (.+)$", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def _floats(text: str) -> tuple[float, ...]:
    m = re.fullmatch(r"float\[(\d+)\]\((.*)\)", text)
    assert m, text
    vals = tuple(float(x) for x in m.group(2).split(","))
    assert len(vals) == int(m.group(1))
    return vals


# The Python constant behind each generated define, looked up here independently of
# _program.shared_constants.
EXPECTED = {
    "EPS": float(np.finfo(np.float32).eps),
    "SQRT_TINY": float(np.finfo(np.float32).tiny) ** 0.5,
    "C_SATURATE": _opacity.C_SATURATE,
    "TANGENT_MAP_MIN_LENGTH": _tangents.TANGENT_MAP_MIN_LENGTH,
    "COMB_MIN_LENGTH": _tangents.COMB_MIN_LENGTH,
    "TABLE_3_1_SIZE": 5,
    "TABLE_3_1_MAP_VALUES": (0.0, 100.0, 150.0, 200.0, 255.0),  # Table 3.1 by hand
    "TABLE_3_1_LEVELS": (1.0, 0.75, 0.5, 0.25, 0.0),
    "WETNESS_FLOOR": _wetness.WETNESS_FLOOR,
    "SRGB_LINEAR_KNEE": 0.0031308,  # IEC 61966-2-1 by hand
    "SRGB_SLOPE": 12.92,
    "SRGB_SCALE": 1.055,
    "SRGB_OFFSET": 0.055,
    "SRGB_GAMMA": 2.4,
    "SHADOW_MAP_SIZE": _cast_shadow.SHADOW_MAP_SIZE,
    "SHADOW_FACING": _cast_shadow.SHADOW_FACING,
    # two texels' worth of window depth over the depth range (docs/model.md), by hand
    "SHADOW_DEPTH_BIAS": 2 * (2 / _cast_shadow.SHADOW_MAP_SIZE) / (3.5 - 0.5),
}


def test_every_generated_define_equals_its_python_constant():
    d = _defines()
    assert set(d) == set(EXPECTED) | {"FUR_PARAMS_FIELDS", "WET_FIELDS(F)"}
    for name, want in EXPECTED.items():
        if isinstance(want, tuple):
            got = _floats(d[name])
        elif isinstance(want, int):
            got = int(d[name])
        else:
            got = float(d[name])
        assert got == want, name
        # and GLSL's float32 parse of the literal is what JAX gets from the Python float
        assert np.array_equal(np.float32(got), np.float32(want)), name
    assert _wetness.TABLE_3_1_MAP_VALUES == EXPECTED["TABLE_3_1_MAP_VALUES"]
    assert _wetness.TABLE_3_1_LEVELS == EXPECTED["TABLE_3_1_LEVELS"]
    for k in ("SRGB_LINEAR_KNEE", "SRGB_SLOPE", "SRGB_SCALE", "SRGB_OFFSET", "SRGB_GAMMA"):
        assert getattr(_colour, k) == EXPECTED[k]
    fields = re.fullmatch(r"float (.*);", d["FUR_PARAMS_FIELDS"]).group(1).split(", ")
    assert tuple(fields) == FIELDS
    assert tuple(re.findall(r"F\((\w+)\)", d["WET_FIELDS(F)"])) == WET_FIELDS
    assert set(shared_constants()) == set(EXPECTED) | {"FUR_PARAMS_FIELDS", "WET_FIELDS"}


def test_no_shader_types_a_shared_constant():
    """The shared values reach GLSL only through the defines: no `const`, and no literal
    equal to one of them (0, 1/2, 1, 2 and the 8-bit scale 255 are arithmetic, not shared
    constants)."""
    values = set()
    for v in EXPECTED.values():  # the floats (TABLE_3_1_SIZE is a count)
        values |= set(v) if isinstance(v, tuple) else {v} if isinstance(v, float) else set()
    values -= {0.0, 0.5, 1.0, 2.0, 255.0}
    number = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+|\.\d+)")
    for path in sorted(SHADERS.iterdir()):
        src = _strip(path.read_text())
        assert not re.search(r"\bconst\b", src), f"{path.name} declares a const"
        for lit in number.findall(src):
            assert float(lit) not in values, f"{path.name} types {lit}"


@pytest.mark.parametrize("name", ["decode_tangent_map", "psi_hair", "local_wetness"])
def test_twins_are_what_shade_runs(name):
    """decode_tangent_map, psi_hair and local_wetness are the functions ``shade`` calls.

    The value path (model/_one_pass.py) factors (3.8) into per-pixel planes and does not
    call ``psi_hair``; the derivative path (the per-pixel layout of ``shade``'s custom JVP)
    does, so ``psi_hair`` is checked through a JVP and the other two through both paths.
    """
    from contextlib import ExitStack
    from unittest import mock

    import jax
    import jax.numpy as jnp

    import jaxfur
    from jaxfur.model import _hair, _shading, _tangents, _wetness

    owner = {"decode_tangent_map": _tangents, "psi_hair": _hair, "local_wetness": _wetness}
    where = {
        "decode_tangent_map": (_tangents,),
        "psi_hair": (_shading,),
        "local_wetness": (_wetness,),  # called by _wetness.local_params, which both use
    }
    real = getattr(owner[name], name)
    calls = []

    def spy(*a, **k):
        calls.append(1)
        return real(*a, **k)

    # a size of its own per case: a cached compilation would not trace the spy
    size = 5 + list(owner).index(name)
    gb, lights = jaxfur.analytic_scene("sphere", size, wetness="height", tangent_map=True)
    wd = jaxfur.WetDry.default()
    fu = jnp.asarray(0.3, jnp.float32)
    with ExitStack() as stack:
        for module in where[name]:
            stack.enter_context(mock.patch.object(module, name, spy))
        # traced, not compiled: the spy is seen while JAX traces shade (and its JVP rule)
        if name == "psi_hair":
            jvp = lambda f: jax.jvp(  # noqa: E731
                lambda g: jaxfur.shade(gb, wd, lights, fu=g), (f,), (jnp.ones_like(f),)
            )
            jax.make_jaxpr(jvp)(fu)
        else:
            jax.make_jaxpr(lambda f: jaxfur.shade(gb, wd, lights, fu=f))(fu)
    assert calls
