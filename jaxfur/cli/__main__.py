"""``python -m jaxfur.cli``: the ``jaxfur`` command."""

import sys

from ._main import main

sys.exit(main())
