"""The optional native forward kernel: ``shade(..., kernel="native")`` (issue 10, item 3).

``csrc/jaxfur_native.c`` evaluates the same equations and guards as the JAX one-pass
kernel (``_one_pass.py``) per pixel in C, vectorised across pixels and spread over the
machine's cores with the GIL released. It is built by ``pip install`` when a C compiler is
there (``setup.py``: an optional extension; without one the install warns and goes on).

Scope: a float32 G-buffer, and parameters whose fields are scalars (0-d): a ``FurParams``,
or a ``WetDry`` with a global ``fu``, with or without wetness/drying maps, tangent map,
skin, mask and cast shadows (``GBuffer.visibility``: light i's weights times its plane, as
``_one_pass.pixel_weights``), any number of lights, every ``Features`` flag (the second,
white lobe of docs/model.md R32 included) and both specular conventions, on arrays that
live on the CPU. Everything else (per-pixel parameter maps, float64, bfloat16/float16,
arrays on an accelerator or sharded over several devices, ``adjoint="hand"``) runs the JAX
kernel, as does every call where the extension is not built (``native_available()`` says
whether it is). The value matches the JAX float32 kernel to float32 rounding (the
transcendentals are glibc's, not XLA's).

Inside a user's ``jit``/``vmap``/``grad``: the kernel is a ``jax.pure_callback`` inside a
``jax.custom_jvp`` whose tangent rule is JAX's own derivative of the JAX kernel (so
gradients are exactly the default kernel's, and reverse mode transposes that JVP).
``vmap_method="expand_dims"``: a batch reaches the callback as leading axes (size 1 where
an argument is not batched), and the callback runs the kernel once per batch element
(views, no copies of the unbatched G-buffer planes).

Threads: ``JAXFUR_NATIVE_THREADS`` (a positive integer), else the CPUs this process may
run on (``os.sched_getaffinity``).
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from ._features import Features
from ._gbuffer import FLOAT_PLANES
from ._params import FIELDS, WET_FIELDS, WetDry

# Bits of the C kernel's flags (csrc/jaxfur_native.c, enum F_*), in this order.
_FLAG_BITS = (
    "tangent_map",
    "local_wetness",
    "drying",
    "wetness_map",
    "drying_map",
    "wet_dry",
    "skin",
    "mask",
    "specular",
    "tint",
    "shift",
    "directional",
    "surface_shadow",
    "hair_shadow",
    "finite_ni",
    "cast_shadow",
    "second_lobe",
    "facet",
    "lobe_k",
    "view_terminator",
)
_GOLDMAN_BIT = 1 << len(_FLAG_BITS)  # after the booleans (F_GOLDMAN)
_N_PARAMS = len(FIELDS) + len(WET_FIELDS) + 1  # FIELDS, the wet WET_FIELDS, fu
# The float32 planes, in the C kernel's argument order (visibility: (n_lights, h, w))
_PLANES = FLOAT_PLANES

_ext = None
_loaded = False


def _load():
    """The compiled module, or None where it is not built (imported once)."""
    global _ext, _loaded
    if not _loaded:
        try:
            from . import _native_ext as ext
        except ImportError:
            ext = None
        _ext, _loaded = ext, True
    return _ext


def native_available() -> bool:
    """Whether the native forward kernel is built (``shade(..., kernel="native")`` uses it
    where the inputs are in its scope; otherwise, and without it, the JAX kernel runs).

    Arguments
    ---------
    None.

    Returns
    -------
    ``True`` if ``jaxfur.model._native_ext`` imports.
    """
    return _load() is not None


def native_info() -> dict | None:
    """The built kernel's ISA clone in use and whether it calls libmvec, or None."""
    ext = _load()
    return None if ext is None else dict(ext.info())


def threads() -> int:
    """Worker threads of one call: ``JAXFUR_NATIVE_THREADS``, else the usable CPUs."""
    v = os.environ.get("JAXFUR_NATIVE_THREADS")
    if v is not None and v.strip():
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"JAXFUR_NATIVE_THREADS = {v!r}; allowed: a positive integer")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _on_cpu(x) -> bool:
    """False for a concrete array on an accelerator or on several devices."""
    if isinstance(x, jax.core.Tracer) or not isinstance(x, jax.Array):
        return True
    devs = x.sharding.device_set
    return len(devs) == 1 and next(iter(devs)).platform == "cpu"


def out_of_scope(gbuffer, params, adjoint: str = "jax") -> str | None:
    """Why the native kernel cannot shade these inputs (None: it can). Shapes and dtypes
    only, so it works on traced values too."""
    if _load() is None:
        return "the native extension is not built"
    if adjoint != "jax":
        return f"adjoint={adjoint!r} (the native kernel has JAX's derivative only)"
    if jax.default_backend() != "cpu":
        return f"JAX's default backend is {jax.default_backend()!r} (the kernel is a CPU one)"
    if gbuffer.dtype != jnp.float32:
        return f"the G-buffer is {gbuffer.dtype} (the native kernel is float32)"
    sets = (params.dry, params.wet) if isinstance(params, WetDry) else (params,)
    for p in sets:
        for name in FIELDS:
            if jnp.shape(getattr(p, name)) != ():
                return f"parameter {name} has shape {jnp.shape(getattr(p, name))} (not 0-d)"
    for name in _PLANES + ("mask",):
        x = getattr(gbuffer, name)
        if x is not None and name != "mask" and x.dtype != jnp.float32:
            return f"GBuffer.{name} is {x.dtype} (the native kernel is float32)"
        if x is not None and not _on_cpu(x):
            return f"GBuffer.{name} is not on one CPU device"
    return None


def flags_of(f: Features) -> int:
    """The C kernel's flag word for a ``Features``."""
    bits = sum(1 << i for i, name in enumerate(_FLAG_BITS) if getattr(f, name))
    return bits | (_GOLDMAN_BIT if f.convention == "goldman" else 0)


def _param_values(params, fu) -> list:
    """The kernel's parameter values, in its order: FIELDS, the wet values of WET_FIELDS,
    fu."""
    dry = params.dry if isinstance(params, WetDry) else params
    wet = params.wet if isinstance(params, WetDry) else params
    return [getattr(dry, n) for n in FIELDS] + [getattr(wet, n) for n in WET_FIELDS] + [fu]


def _param_vector(params, fu):
    """``_param_values`` as one float32 array (traced values are fine)."""
    return jnp.stack([jnp.asarray(v, jnp.float32) for v in _param_values(params, fu)])


def _host(f: Features, hw: tuple[int, int], present: tuple[bool, ...], n_lights: int):
    """The callback: numpy arrays in (a batch as leading axes), the image out."""
    ext = _load()
    h, w = hw
    # (3, h, w) planes and visibility (n_lights, h, w): 3 axes; the maps (h, w): 2
    base_ndim = [3 if name not in ("wetness", "drying") else 2 for name in _PLANES]
    base_ndim = [nd for nd, p in zip(base_ndim, present) if p] + ([2] if f.mask else [])
    base_ndim += [2, 2, 1]  # dirs, colors, params
    flags = flags_of(f)

    def call(*arrays):
        batch = np.broadcast_shapes(*(a.shape[: a.ndim - nd] for a, nd in zip(arrays, base_ndim)))
        out = np.empty((*batch, 3, h, w), np.float32)
        nthreads = threads()
        for idx in np.ndindex(*batch):

            def pick(a, nd, idx=idx):
                lead = a.shape[: a.ndim - nd]
                return np.ascontiguousarray(a[tuple(i if s > 1 else 0 for i, s in zip(idx, lead))])

            args = [pick(a, nd) for a, nd in zip(arrays, base_ndim)]
            it = iter(args)
            planes = {name: (next(it) if p else None) for name, p in zip(_PLANES, present)}
            mask = next(it) if f.mask else None
            dirs, colors, pvec = next(it), next(it), next(it)
            ext.shade(
                h * w,
                out[idx],
                *(planes[name] for name in _PLANES),
                mask,
                dirs,
                colors,
                pvec,
                n_lights,
                flags,
                nthreads,
            )
        return out

    return call


def concrete(*trees) -> bool:
    """True if no leaf of ``trees`` is traced (then ``shade_now`` can run the kernel at
    once, without a callback)."""
    leaves = jax.tree_util.tree_leaves(trees)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def _aligned_empty(shape) -> np.ndarray:
    """A float32 array whose data starts on a 64-byte boundary: ``jax.device_put`` then
    takes it without a copy on the CPU."""
    k = int(np.prod(shape))
    raw = np.empty(k + 16, np.float32)
    off = (-raw.ctypes.data % 64) // 4
    return raw[off : off + k].reshape(shape)


def shade_now(f: Features, gb, params, lights, fu):
    """The native kernel on concrete inputs, outside any trace: the G-buffer planes are
    read in place (``np.asarray`` of a CPU array is a view), the image is written into a
    64-byte-aligned buffer that becomes the returned ``jax.Array`` without a copy (a
    ``pure_callback`` copies every operand and the result: ~2 ms per 1024^2 plane here)."""
    ext = _load()
    h, w = gb.shape
    planes = []
    for name in _PLANES:
        x = getattr(gb, name)
        planes.append(None if x is None else np.ascontiguousarray(np.asarray(x)))
    mask = np.ascontiguousarray(np.asarray(gb.mask)) if f.mask else None
    dirs = np.zeros((len(lights), 3), np.float32)
    colors = np.zeros((len(lights), 3), np.float32)
    for i, light in enumerate(lights):
        dirs[i] = np.asarray(light.direction).astype(np.float32)
        colors[i] = np.asarray(light.color).astype(np.float32)
    vals = _param_values(params, fu)
    pvec = np.array([np.asarray(v).astype(np.float32) for v in vals], np.float32)
    out = _aligned_empty((3, h, w))
    ext.shade(h * w, out, *planes, mask, dirs, colors, pvec, len(lights), flags_of(f), threads())
    return jax.device_put(out)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def radiance_native(f: Features, gb, params, dirs, colors, fu):
    """lambda of (3.19) summed over the lights, masked, by the native kernel ``(3, h, w)``
    float32. Tangents: JAX's derivative of the JAX kernel (``_shading._radiance``)."""
    present = tuple(getattr(gb, name) is not None for name in _PLANES)
    planes = [getattr(gb, name) for name, p in zip(_PLANES, present) if p]
    mask = [gb.mask] if f.mask else []
    h, w = gb.shape
    out_type = jax.ShapeDtypeStruct((3, h, w), jnp.float32)
    return jax.pure_callback(
        _host(f, (h, w), present, f.n_lights),
        out_type,
        *planes,
        *mask,
        jnp.asarray(dirs, jnp.float32).reshape(-1, 3),
        jnp.asarray(colors, jnp.float32).reshape(-1, 3),
        _param_vector(params, fu),
        vmap_method="expand_dims",
    )


def radiance_jax(f: Features, gb, params, dirs, colors, fu):
    """The JAX kernel on the same arguments (``_shading._radiance``, masked)."""
    import equinox as eqx

    from ._shading import _radiance

    unmasked = eqx.tree_at(lambda g: g.mask, gb, None, is_leaf=lambda x: x is None)
    out = _radiance(f, unmasked, params, dirs, colors, fu)
    return jnp.where(gb.mask, out, 0) if f.mask else out


@radiance_native.defjvp
def _radiance_native_jvp(f, primals, tangents):
    return jax.jvp(lambda *a: radiance_jax(f, *a), primals, tangents)
