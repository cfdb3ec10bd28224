"""File input and output shared by every layer: atomic writes (nothing half-written)."""

from ._atomic import write_atomic as write_atomic
