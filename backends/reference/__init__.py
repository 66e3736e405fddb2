"""NumPy reference backend (float64): the living definition of the spec."""

from backends.reference.backend import ReferenceBackend

__all__ = ["ReferenceBackend"]
