"""Errors raised by the solver.

Tree::

    MillstabError
    ├── InvalidInputError(ValueError)   input outside its documented range; names field, value, range
    ├── ConvergenceError(RuntimeError)  a numerical method did not converge
    └── Cancelled                       the caller asked the computation to stop (progress callback)

Front ends map ``InvalidInputError`` to HTTP 422 / CLI exit 2, everything else to a failed job /
exit 1.
"""

from __future__ import annotations


class MillstabError(Exception):
    """Base class of every error raised on purpose by millstab."""


class InvalidInputError(MillstabError, ValueError):
    """Input outside its documented range.

    Parameters
    ----------
    field : str
        Dotted path of the offending field (``"system.machine.modes.0.damping_ratio"``).
    value : object
        The value that was given.
    expected : str
        What was expected, in words (``"a number in (0, 1)"``).
    """

    def __init__(self, field: str, value: object, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {value!r}, expected {expected}")


class ConvergenceError(MillstabError, RuntimeError):
    """A numerical method did not reach its tolerance."""


class Cancelled(MillstabError):
    """Raised from a progress callback to stop a running computation."""
