"""The command line, ``jaxfur render | parity | animate | preview | calibrate | fit | fit-batch``.

Nothing heavy is imported before the arguments are parsed: ``jaxfur --help`` starts no
JAX backend, and ``XLA_FLAGS`` can still be chosen by a command.
"""

from ._main import console as console
from ._main import main as main
