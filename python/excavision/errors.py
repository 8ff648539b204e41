"""Typed exceptions. The native ones are ValueError/RuntimeError subclasses raised by `_core`;
Python-side validation raises the same classes so callers catch one set."""
from ._core import FileFormatError, InvalidInputError, NumericalError

__all__ = ["FileFormatError", "InvalidInputError", "NumericalError"]
