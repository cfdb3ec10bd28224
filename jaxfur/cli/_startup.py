"""The console's start-up: Python's cyclic garbage collector held off while JAX is imported.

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
