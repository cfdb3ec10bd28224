"""``python -m jaxfur``: the ``jaxfur`` executable (``jaxfur._console``)."""

from ._console import console

console()
