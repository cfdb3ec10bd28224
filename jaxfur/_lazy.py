"""Names a package re-exports on first use (PEP 562): the top level's whole API, and
``jaxfur.fitting``'s optimistix solvers. Imports nothing but ``importlib``."""

from __future__ import annotations

from importlib import import_module


def reexport(namespace: dict, where: dict, name: str):
    """The package attribute ``name``, imported on first use and stored in ``namespace``.

    Arguments
    ---------
    namespace
        The package's ``globals()`` (later lookups find the name there and skip
        ``__getattr__``).
    where
        Name -> the package's module that defines it (``"model"``, ``"_solvers"``).
    name
        The attribute asked for.

    Returns
    -------
    The attribute; ``AttributeError`` for a name ``where`` does not list.
    """
    package = namespace["__name__"]
    module = where.get(name)
    if module is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    value = getattr(import_module(f"{package}.{module}"), name)
    namespace[name] = value
    return value
