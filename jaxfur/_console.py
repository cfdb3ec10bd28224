"""The ``jaxfur`` executable's entry point, before anything imports NumPy.

NumPy's OpenBLAS starts a thread per core when NumPy is imported, and each one spins
(busy-waits for work) for a while before it sleeps, in the console and in its baking
process (``scene._prebake``): CPU taken from the import and the bake it overlaps, with
nothing for the threads to do (the command makes no BLAS call worth a thread:
``model._maps._dot``; the measurement: the README's *Fitting* section). So the console
asks OpenBLAS for one thread, unless the user chose a number
(``OPENBLAS_NUM_THREADS`` set) or NumPy is already imported (``python -m jaxfur.cli``: too
late to matter). It is set for this process and the processes it starts; a library caller
(``jaxfur.cli.main``, ``import jaxfur``) is left alone.
"""

from __future__ import annotations

import os
import sys
from typing import NoReturn


def one_blas_thread() -> None:
    """``OPENBLAS_NUM_THREADS=1`` for this process and its children, where the user set no
    number and NumPy is not imported yet (after that, OpenBLAS has read it)."""
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def console() -> NoReturn:
    """The ``jaxfur`` executable: one BLAS thread (``one_blas_thread``), then
    ``jaxfur.cli.console``."""
    one_blas_thread()
    from .cli._startup import hold

    hold()  # the collector off from here (``cli._startup``), the command line's import too
    from .cli._main import console as run

    run()
