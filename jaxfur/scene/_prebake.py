"""The built-in mesh's atlas textures baked ahead, in a process of their own.

A command line that reads scenes (``jaxfur fit``, ``render``...) spends its first second
importing JAX on one core. ``start`` runs ``python -m jaxfur.scene._prebake`` beside it:
that process imports NumPy and the bakers only (this subpackage's modules that import JAX
are imported on first use: ``scene/__init__``), reads the scene files, and bakes the
textures and per-vertex maps they need (``textures_needed``) into the asset cache, where
``_builtin`` finds them. ``_builtin`` waits for it (``wait``) before it looks in the
cache; whatever it did not make (it failed, or it was stopped) is baked there as before.
It writes nothing but cache entries, atomically, and says nothing; a Ctrl-C ends it with
the command, and the command's exit stops it (``stop``).

What it predicts is checked against what ``load_scene`` bakes (tests/scene/test_prebake.py):
a wrong guess costs a bake the command did not need, on a core it was not using.
"""

from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys

from ._builtin import (
    BUILTIN_TANGENT_MAP,
    BUILTIN_WETNESS_MAP,
    DEFAULT_FUR_PRESET,
    DEFAULT_SUN,
    atlas_cached,
    builtin_albedo,
    builtin_mesh,
    builtin_tangent_map,
    preset_texture,
    vertex_map,
)
from ._maps import BREEDS

DEFAULT = "-"  # a scene argument that stands for the built-in default scene
WAIT_SECONDS = 60.0  # at most this long for the baking process, then it is stopped
_child: subprocess.Popen | None = None


def textures_needed(d: dict, preset: str | None = None) -> tuple[str, ...]:
    """What the built-in mesh bakes for a scene of TOML dict ``d``: its atlas textures
    ``"albedo-<breed>"`` and ``"tangent"`` (its hair flow), and its per-vertex maps
    ``"rain"`` and ``"sun@x,y,z"`` (toward the sun); nothing for a mesh file. ``preset`` is
    the command line's ``--preset``. A dict ``load_scene`` would reject may give anything."""
    mesh, fur = d.get("mesh", {}), d.get("fur", {})
    if not isinstance(mesh, dict) or not isinstance(fur, dict) or "path" in mesh:
        return ()
    out = []
    albedo = mesh.get("albedo")
    if albedo is None:
        name = preset if preset is not None else fur.get("preset", DEFAULT_FUR_PRESET)
        if preset is None and "params" in fur:
            name = None
        albedo = preset_texture(name)
    if isinstance(albedo, str) and albedo in BREEDS:
        out.append(f"albedo-{albedo}")
    tangent = mesh.get("tangent_map")
    if tangent == BUILTIN_TANGENT_MAP or (tangent is None and "comb" not in fur):
        out.append("tangent")
    if mesh.get("wetness_map", BUILTIN_WETNESS_MAP) == "rain":  # the cached per-vertex maps
        out.append("rain")
    if mesh.get("drying_map") == "sun":
        sun = mesh.get("sun", DEFAULT_SUN)
        out.append("sun@" + ",".join(repr(float(x)) for x in sun))
    return tuple(out)


def bake(names) -> None:
    """Bake the textures ``names`` (``textures_needed``'s) into the cache folder chosen
    (``io.caching``)."""
    for name in names:
        kind, _, toward = name.partition("@")
        if kind in ("rain", "sun"):
            sun = [float(x) for x in toward.split(",")] if toward else DEFAULT_SUN
            vertex_map(kind, builtin_mesh("dachshund"), sun=sun)
        elif atlas_cached(name):  # a later run: nothing to bake, nothing to read
            continue
        elif name == "tangent":
            builtin_tangent_map()
        else:
            builtin_albedo(name.removeprefix("albedo-"))


def start(scenes, folder, preset: str | None = None) -> None:
    """Start the baking process for ``scenes`` (paths, ``None`` for the default scene) into
    the asset cache ``folder``; nothing without a folder, or where a process cannot start
    (the command bakes what it needs itself)."""
    global _child
    if folder is None or _child is not None:
        return
    argv = [sys.executable, "-m", __name__, os.fspath(folder), preset or ""]
    argv += [DEFAULT if s is None else os.path.abspath(s) for s in scenes]
    try:
        _child = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        _child = None
        return
    atexit.register(stop)


def wait() -> None:
    """Wait for the baking process, if one runs (stopped past ``WAIT_SECONDS``)."""
    global _child
    child, _child = _child, None
    if child is None:
        return
    try:
        child.wait(WAIT_SECONDS)
    except subprocess.TimeoutExpired:
        _end(child)


def stop() -> None:
    """Stop the baking process, if one still runs (the command is over)."""
    global _child
    child, _child = _child, None
    if child is not None and child.poll() is None:
        _end(child)


def _end(child: subprocess.Popen) -> None:
    """A Ctrl-C, so that the cache entry it writes is removed whole; then a kill."""
    try:
        child.send_signal(signal.SIGINT)
        child.wait(5.0)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
    except OSError:  # it ended meanwhile
        pass


def _main(argv: list[str]) -> int:
    from ..io._cache import caching
    from ..io._input import read_toml

    folder, preset, scenes = argv[0], argv[1] or None, argv[2:]
    names = []
    for path in scenes:
        d = {} if path == DEFAULT else read_toml(path, "scene file")
        names += [n for n in textures_needed(d, preset) if n not in names]
    with caching(folder):
        bake(names)
    return 0


if __name__ == "__main__":
    try:
        code = _main(sys.argv[1:])
    except BaseException:  # noqa: BLE001 - silent: the command bakes what this did not
        code = 1
    sys.exit(code)
