"""The console's start-up: Python's cyclic garbage collector held off while JAX is imported,
and the built-in mesh's textures baked meanwhile, in a process of their own (``prebake``).

Importing JAX, equinox and jaxfur makes several hundred thousand long-lived objects (modules,
functions, classes) and no garbage worth collecting; with the collector on, its full
collections traverse all of them again and again (the README's *Fitting* section has the
measurement). The console entry point (not ``main``, which a library caller or a test runs
in its own process) turns the collector off first (``hold``); once the arguments are parsed
and the modules every command uses are imported (``settle``), those objects are frozen
(``gc.freeze``: moved out of the collector's generations, never scanned again) and the
collector is turned back on for the command itself, so the command's own garbage is
collected as usual.
"""

from __future__ import annotations

import gc

_held = False


def hold() -> None:
    """Turn the collector off until ``settle`` (the console entry point's first call)."""
    global _held
    if gc.isenabled():
        gc.disable()
        _held = True


def settle() -> None:
    """After parsing: import what every command imports (JAX, the scene reader, which
    imports the model), freeze what exists and turn the collector back on, where ``hold``
    turned it off; nothing otherwise."""
    global _held
    if not _held:
        return
    try:
        import jax.numpy  # noqa: F401 - every command shades or fits with JAX

        from ..scene._file import load_scene  # noqa: F401 - every command reads a scene
    finally:
        gc.freeze()
        gc.enable()
        _held = False


def prebake(args, cache) -> None:
    """Start baking the built-in textures the command's scenes need into the asset cache
    ``cache`` (``scene._prebake``), for the commands that read scene files; ``None``: no
    cache, nothing baked ahead. The console entry point's only (after ``hold``): ``main``
    in a caller's process starts no process."""
    if not _held or cache is None or not hasattr(args, "scene"):  # the console only
        return
    from ..scene._prebake import start
    from ._fit import parse_target

    scenes = []
    for spec in getattr(args, "target", None) or ():  # jaxfur fit's --target ...:scene=
        try:
            scenes.append(parse_target(spec).scene or args.scene)
        except Exception:  # noqa: BLE001 - the command reports it
            pass
    start(list(dict.fromkeys(scenes or [args.scene])), cache, getattr(args, "preset", None))
