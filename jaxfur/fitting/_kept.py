"""Compiled fit programs kept across runs, so that a warm ``jaxfur fit`` neither traces nor
compiles its two programs.

JAX's persistent compilation cache is keyed by the lowered program: a hit saves the XLA
compile but still traces and lowers (1.1 s of the issue-10 command, more than the solve).
Here an entry is keyed by what the traced program is a function of, so it can be found
before tracing:

- the program's name and the ``Program`` that traces it: every attribute, walked down to
  numbers, strings and array bytes (``fingerprint``); dataclasses and ``eqx.Module``\\ s by
  their fields; sets in a fixed order; an object of any other kind makes the program
  unkeyable, and it is compiled as usual;
- the arguments' tree structure, shapes, dtypes and weak types;
- the source of the whole ``jaxfur`` package, the versions of JAX, jaxlib, equinox and
  NumPy, JAX's configuration values, ``XLA_FLAGS``, the backend, its devices, the CPU's
  model and feature flags and the threads this process may run on.

An entry is the executable serialised by ``jax.experimental.serialize_executable``, written
through the output layer (atomically; ``io.write_cached_bytes``). Loading it is loading
native code, as loading JAX's own cache entries is: both trust the user's cache folder.
What fails to load or to serialise is a miss. Only an executable XLA compiled in this
process is kept: one JAX loaded from its own cache does not serialise whole (XLA:CPU keeps
the object code only of what it compiled itself; run, a kept copy fails with "Function ...
not found"). So a program to keep is compiled under a name of its own, which JAX's cache
keys apart from a plain compile's; where JAX's cache served it all the same (its
``/jax/compilation_cache/cache_hits`` event: this folder lost an entry JAX's cache still
has, or another process kept it first), it is compiled once more under a name no one used.

Under ``keeping_programs`` (the command line) a fit compiles ahead (``compile_ahead``): as
soon as its first program's output types are known (``compile_program``'s ``on_avals``:
loaded, or lowered and not yet compiled), the programs that read that output are loaded,
or traced, lowered and compiled, on a thread of their own (``jaxfur-compile``, which the
command line's Ctrl-C handling counts as inside JAX like the main thread) while the main
thread compiles and runs the first. The thread runs in a copy of the caller's context (the
folder, ``_HITS``), and gives up, leaving the program to its caller, where JAX's
configuration there differs from the caller's (a thread-local setting does not follow a
thread); its caller uses what it made only for arguments of exactly the types it was made
for (``arg_types``), or compiles the program itself. Library calls outside
``keeping_programs`` compile in the caller's thread, in order.

Inside one ``keeping_programs`` block a program is made once: another ``Program`` tracing
the same one (the same key) gets it, waiting for it while a thread makes it. So
``fit.compile_fit`` can compile a fit's programs from a placeholder G-buffer while the real
one is rendered, and the fit of the real data finds them. A kept program is not also
written to JAX's persistent cache (``_not_in_jax_cache``).

``kept_value`` keeps plain data the same way (the fit's ``ShadingSplit``, whose planning
evaluates the shading graph abstractly, 0.2 s).

The folder holds at most ``MAX_KEPT_BYTES`` (256 MiB, some 200 kinds of fit): past that,
the programs used least recently are removed.

Nothing is kept unless asked (``keeping_programs``); ``jaxfur fit`` keeps them in
``$XDG_CACHE_HOME/jaxfur/programs`` beside JAX's cache, and ``--no-compile-cache`` turns
both off.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import enum
import functools
import hashlib
import os
import pickle
import platform
import secrets
import sys
import threading
import time
import types
from collections.abc import Iterator
from concurrent.futures import Future

import jax
import numpy as np

from ..io._cache import read_cached_bytes, trim_cache, write_cached_bytes
from ._xla import compile_lowered

_KIND = "programs"
MAX_KEPT_BYTES = 256 * 2**20  # the least recently used programs beyond this are removed
_FOLDER: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "jaxfur_programs", default=None
)
# key -> Future of compile_program's result: the programs made (or being made) inside this
# keeping_programs block, shared by every Program that traces the same one
_MADE: contextvars.ContextVar[dict | None] = contextvars.ContextVar("jaxfur_made", default=None)
_MADE_LOCK = threading.Lock()


@contextlib.contextmanager
def keeping_programs(folder) -> Iterator[None]:
    """Inside the ``with`` block, the fit's compiled programs are kept under
    ``folder/programs`` and read back from there (``None``: nothing is kept), and a program
    made once in the block is made once only: another ``Program`` tracing the same one (the
    same key) gets it, waiting for it if a thread is still making it (``compile_program``).
    What ``jaxfur fit`` does around its fit, and what ``compile_fit`` needs to compile ahead.

    Arguments
    ---------
    folder
        A cache folder (``jaxfur fit``'s: ``$XDG_CACHE_HOME/jaxfur``), or ``None``. Its
        entries are native code, loaded as JAX's own persistent cache loads its: only a
        folder the user trusts; at most 256 MiB, the least recently used removed first.

    Returns
    -------
    A context manager (nothing is bound by ``as``)."""
    folder = None if folder is None else os.fspath(folder)
    token = _FOLDER.set(folder)
    made = _MADE.set(None if folder is None else {})
    try:
        yield
    finally:
        _MADE.reset(made)
        _FOLDER.reset(token)


def keeping() -> bool:
    """Whether the fit's programs are kept here (inside ``keeping_programs``, not ``None``)."""
    return _FOLDER.get() is not None


class Unkeyable(TypeError):
    """A value ``fingerprint`` does not know how to reduce to bytes."""


def fingerprint(obj, h=None):
    """Feed ``obj`` to the hash ``h`` (a new SHA-256 when ``None``) and return ``h``.

    Numbers, strings, bytes, dtypes, NumPy and JAX arrays (dtype, shape and bytes), tuples,
    lists, dicts (in their order), sets (in the order of their elements' digests),
    dataclasses (fields), enums, functions (by qualified name, with their defaults and what
    they close over: the source is in the key apart) and classes. Anything else raises
    ``Unkeyable``."""
    h = hashlib.sha256() if h is None else h

    def put(tag, data=b""):
        h.update(tag.encode() + b"\0" + (data if isinstance(data, bytes) else data.encode()))

    if obj is None or isinstance(obj, (bool, int, float, complex, str)):
        put(type(obj).__name__, repr(obj))
    elif isinstance(obj, bytes):
        put("bytes", obj)
    elif isinstance(obj, np.dtype):
        put("dtype", obj.str)
    elif isinstance(obj, jax.core.Tracer):
        raise Unkeyable("a tracer")
    elif isinstance(obj, (np.ndarray, np.generic, jax.Array)):
        a = np.asarray(obj)
        weak = bool(getattr(obj, "weak_type", False))  # a weak constant promotes otherwise
        put("array", f"{a.dtype.str}{a.shape}{'weak' if weak else ''}")
        h.update(np.ascontiguousarray(a).tobytes())
    elif isinstance(obj, (tuple, list)):
        put(type(obj).__name__, str(len(obj)))
        for x in obj:
            fingerprint(x, h)
    elif isinstance(obj, dict):
        put("dict", str(len(obj)))
        for k, v in obj.items():
            fingerprint(k, h)
            fingerprint(v, h)
    elif isinstance(obj, (set, frozenset)):
        put("set", str(len(obj)))
        for d in sorted(fingerprint(x).digest() for x in obj):
            h.update(d)
    elif isinstance(obj, enum.Enum):
        put("enum", f"{type(obj).__qualname__}.{obj.name}")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        put("dataclass", f"{type(obj).__module__}.{type(obj).__qualname__}")
        for f in dataclasses.fields(obj):
            put("field", f.name)
            fingerprint(getattr(obj, f.name), h)
    elif isinstance(obj, types.FunctionType):  # its code is in the source; what it closes over
        put("function", f"{obj.__module__}.{obj.__qualname__}")
        cells = [c.cell_contents for c in obj.__closure__ or ()]
        fingerprint((obj.__defaults__, obj.__kwdefaults__, cells), h)
    elif isinstance(obj, (types.BuiltinFunctionType, type)):
        put("named", f"{obj.__module__}.{obj.__qualname__}")
    else:
        raise Unkeyable(f"{type(obj).__module__}.{type(obj).__qualname__}")
    return h


@functools.cache
def _source_digest() -> str:
    """SHA-256 of every ``.py`` file of the ``jaxfur`` package, by relative path."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for name in sorted(filenames):
            if name.endswith(".py"):
                path = os.path.join(dirpath, name)
                h.update(os.path.relpath(path, root).encode() + b"\0")
                with open(path, "rb") as f:
                    h.update(f.read())
    return h.hexdigest()


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            lines = [x for x in f.read().splitlines() if x.startswith(("model name", "flags"))]
        return "\n".join(dict.fromkeys(lines))  # the first processor's, once
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


@functools.cache
def _machine_digest() -> str:
    import equinox
    import jaxlib

    devices = jax.devices()
    d = devices[0]
    threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    parts = (
        jax.__version__,
        jaxlib.__version__,
        equinox.__version__,
        np.__version__,
        sys.version,
        d.platform,
        d.device_kind,
        d.client.platform_version,
        len(devices),
        os.environ.get("XLA_FLAGS", ""),
        _cpu(),
        threads,
    )
    return fingerprint(parts).hexdigest()


def arg_types(args) -> tuple:
    """What a traced program sees of its arguments ``args`` (arrays, or
    ``jax.ShapeDtypeStruct``\\ s standing for them): the tree structure, and per leaf its
    dtype, shape and weak type (``"~float64[]"``)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    return str(tree), [str(jax.typeof(x)) for x in leaves]


def config_values() -> list:
    """JAX's configuration as this thread sees it (thread-local settings included)."""
    return sorted((k, repr(v)) for k, v in jax.config.values.items())


def program_key(name: str, owner, args) -> str | None:
    """The key of program ``name`` traced by ``owner`` on ``args`` (arrays, or
    ``jax.ShapeDtypeStruct``\\ s of the same ``arg_types``: the same key), or ``None``
    when some attribute of ``owner`` cannot be keyed (``Unkeyable``)."""
    h = hashlib.sha256()
    tree, avals = arg_types(args)
    config = config_values()
    x64 = str(jax.numpy.result_type(float))
    try:
        fingerprint((name, tree, avals, config, x64, _source_digest(), _machine_digest()), h)
        state = {k: v for k, v in vars(owner).items() if k not in owner.NOT_TRACED}
        fingerprint((type(owner).__module__, type(owner).__qualname__, state), h)
    except Unkeyable:
        return None
    return h.hexdigest()


_HITS: contextvars.ContextVar[list | None] = contextvars.ContextVar("jaxfur_hits", default=None)


def _on_event(event: str, **kwargs) -> None:
    hits = _HITS.get()
    if hits is not None and event == "/jax/compilation_cache/cache_hits":
        hits.append(event)


@functools.cache
def _listen() -> None:
    jax.monitoring.register_event_listener(_on_event)


def _named(fn, name: str):
    """``fn`` under another name: JAX's cache keys a program by its name and its text."""

    def program(*args):
        return fn(*args)

    program.__name__ = program.__qualname__ = name
    return program


def out_avals(stage):
    """The output types of a ``Lowered`` or ``Compiled`` program as a tree of
    ``jax.ShapeDtypeStruct``\\ s, weak types kept (``out_info`` drops them), or ``None``
    where this JAX does not say (then nothing is compiled ahead)."""
    try:
        if isinstance(stage, jax.stages.Lowered):
            tree, avals = stage._out_types
        else:
            tree, avals = stage.out_tree, stage._executable.out_avals
        leaves = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in avals]
        return jax.tree_util.tree_unflatten(tree, leaves)
    except Exception:  # noqa: BLE001 - private attributes of another JAX: no overlap
        return None


def _tell(on_avals, stage) -> None:
    if on_avals is not None:
        avals = out_avals(stage)
        if avals is not None:
            on_avals(avals)


def _not_in_jax_cache():
    """On this thread, a compile JAX's persistent cache does not keep (JAX's thread-local
    ``persistent_cache_min_compile_time_secs``, past any compile): a program kept here is
    found here, and a JAX cache entry of it would serve only a compile under a name of its
    own (``_fresh_compile``), which could not be kept. Where this JAX has no such setting,
    nothing changes."""
    from jax._src import config  # private: guarded

    state = getattr(config, "persistent_cache_min_compile_time_secs", None)
    if state is None or not callable(state):
        return contextlib.nullcontext()
    try:
        return state(float("inf"))
    except Exception:  # noqa: BLE001 - another JAX: its cache as it is
        return contextlib.nullcontext()


def _fresh_compile(fn, name: str, args, on_avals=None):
    """``(compiled, fresh)``: ``fn`` traced on ``args`` and compiled, under a name of its own
    (``jaxfur_kept_<name>``) and, where JAX's persistent cache served that anyway, once more
    under a name no one used; ``fresh``: XLA compiled it in this process (see the module
    doc), so it may be kept. ``on_avals(out)``, once lowered (``compile_program``)."""
    _listen()
    for tag in ("", "_" + secrets.token_hex(4)):
        hits = []
        token = _HITS.set(hits)
        try:
            lowered = jax.jit(_named(fn, f"jaxfur_kept_{name}{tag}")).lower(*args)
            if not tag:
                _tell(on_avals, lowered)
            with _not_in_jax_cache():
                compiled = compile_lowered(lowered)
        finally:
            _HITS.reset(token)
        if not hits:
            return compiled, True
    return compiled, False


def _unpickled(key: str, folder: str):
    """The object kept as entry ``key``, or ``None`` (no entry, or one that does not load)."""
    blob = read_cached_bytes(_KIND, key, folder)
    if blob is None:
        return None
    try:
        return pickle.loads(blob)
    except Exception:  # noqa: BLE001 - an entry that does not load is a miss
        return None


def compile_program(name: str, fn, owner, args, on_avals=None):
    """``(compiled, kept)``: program ``name`` (``fn`` traced on ``args``; ``owner`` the
    object whose attributes it reads) compiled, or loaded from the kept programs
    (``kept=True``). ``owner.NOT_TRACED`` names the attributes the program never reads.
    ``on_avals(out)``, if given, is called with the program's output types (``out_avals``)
    as soon as they are known: once loaded, or once lowered, before XLA compiles it."""
    folder = _FOLDER.get()
    key = None if folder is None else program_key(name, owner, args)
    if key is None:
        lowered = jax.jit(fn).lower(*args)
        _tell(on_avals, lowered)
        return compile_lowered(lowered), False
    made = _MADE.get()
    if made is None:
        return _kept_or_compiled(name, fn, owner, args, on_avals, key, folder)
    with _MADE_LOCK:
        future = made.get(key)
        mine = future is None
        if mine:
            future = made[key] = Future()
    if not mine:
        try:
            compiled, kept = future.result()
        except BaseException:  # noqa: BLE001 - it failed there: made here (and raised here)
            return _kept_or_compiled(name, fn, owner, args, on_avals, key, folder)
        _tell(on_avals, compiled)
        return compiled, kept
    try:
        result = _kept_or_compiled(name, fn, owner, args, on_avals, key, folder)
    except BaseException as e:
        with _MADE_LOCK:
            made.pop(key, None)  # a later caller makes it again
        future.set_exception(e)
        raise
    future.set_result(result)
    return result


def _kept_or_compiled(name: str, fn, owner, args, on_avals, key: str, folder: str):
    """``compile_program``'s work for a keyed program: loaded from ``folder``, else compiled
    (and kept there)."""
    from jax.experimental import serialize_executable

    entry = _unpickled(key, folder)
    if entry is not None:
        try:
            payload, in_tree, out_tree = entry
            compiled = serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
        except Exception:  # noqa: BLE001 - an entry that does not load is a miss
            pass
        else:
            _tell(on_avals, compiled)
            return compiled, True
    compiled, fresh = _fresh_compile(fn, name, args, on_avals)
    if not fresh:  # JAX's cache served it twice (it should not): it runs, it is not kept
        return compiled, False
    try:
        blob = pickle.dumps(serialize_executable.serialize(compiled))
    except Exception:  # noqa: BLE001 - e.g. host callbacks: compiled, not kept
        return compiled, False
    if write_cached_bytes(_KIND, key, blob, folder):
        trim_cache(_KIND, MAX_KEPT_BYTES, folder)
    return compiled, False


COMPILING = "jaxfur-compile"  # the name of the threads compiling ahead (cli._interrupt)


@dataclasses.dataclass(frozen=True)
class Ahead:
    """A program ``compile_ahead`` made: ``compile_program``'s ``(compiled, kept)``, its
    own wall time (``seconds``, on its thread) and the ``arg_types`` it was made for."""

    compiled: object
    kept: bool
    seconds: float
    types: tuple


def compile_ahead(jobs, owner) -> dict:
    """Compile (or load) programs on a thread of their own, in order, while the caller goes
    on (see the module doc).

    Arguments
    ---------
    jobs
        ``(name, fn, args)`` or ``(name, fn, args, on_avals)`` each: ``compile_program(name,
        fn, owner, args, on_avals)``; ``args`` may be ``jax.ShapeDtypeStruct``\\ s.
    owner
        As ``compile_program``'s (its attributes are read on the thread, not written).

    Returns
    -------
    ``{name: Future}``; its ``result()`` is an ``Ahead``, or ``None`` where the thread left
    the program to its caller (JAX's configuration differs there, or an earlier job
    failed); it raises what ``compile_program`` raised. The thread is not a daemon: an
    interpreter that exits waits for it rather than tear JAX down under a running compile.
    """
    jobs = [(*job, None)[:4] for job in jobs]
    futures = {job[0]: Future() for job in jobs}
    config = config_values()

    def work():
        try:
            give_up = config_values() != config
            for name, fn, args, on_avals in jobs:
                if give_up:
                    break
                t0 = time.perf_counter()
                try:
                    compiled, kept = compile_program(name, fn, owner, args, on_avals)
                except BaseException as e:  # noqa: BLE001 - raised where it is needed
                    futures[name].set_exception(e)
                    break
                seconds = time.perf_counter() - t0
                futures[name].set_result(Ahead(compiled, kept, seconds, arg_types(args)))
        finally:  # what was not made is left to the caller
            for future in futures.values():
                if not future.done():
                    future.set_result(None)

    context = contextvars.copy_context()
    name = f"{COMPILING}-{'+'.join(futures)}"
    threading.Thread(target=context.run, args=(work,), name=name).start()
    return futures


def kept_value(name: str, parts, make):
    """``make()``, or the value a call with the same ``name`` and ``parts`` (``fingerprint``)
    kept, under the same package source and machine: for plain data that is slow to
    compute before tracing (a fit's ``ShadingSplit``, planned by one abstract evaluation
    of the shading graph). Pickled, so only for values of this package's own types."""
    folder = _FOLDER.get()
    if folder is None:
        return make()
    try:
        key = fingerprint((name, parts, _source_digest(), _machine_digest())).hexdigest()
    except Unkeyable:
        return make()
    value = _unpickled(key, folder)
    if value is not None:
        return value
    value = make()
    write_cached_bytes(_KIND, key, pickle.dumps(value), folder)
    return value
