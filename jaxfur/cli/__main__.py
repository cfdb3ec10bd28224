"""``python -m jaxfur.cli``: the ``jaxfur`` command."""

from ._main import console

console()
