"""Atomic file output (kept for its importers): see ``_output.write_atomic``."""

from ._output import write_atomic as write_atomic
