"""Exceptions raised by kbref. Every message names what was wrong and what was expected.

NOT IN PAPER: error handling is kbref's own. The command line turns every ``KbrefError``
into a one-line message and exit status 2.
"""


class KbrefError(ValueError):
    """Base class: bad input or a request outside the model's domain."""


class InputError(KbrefError):
    """A file, field or array is malformed (wrong shape, type, NaN, missing key)."""


class DomainError(KbrefError):
    """A point, ray or pixel lies outside the model's valid domain (e.g. θ > θmax)."""


class NonMonotonicError(KbrefError):
    """r(θ) is not monotonically increasing on [0, θmax] (Section 2.1 requires it)."""


class DegenerateError(KbrefError):
    """The data cannot determine the requested quantity (collinear points, too few points)."""
