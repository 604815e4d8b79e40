"""Exception and warning types raised by pin_env.

Every check on user input raises :class:`ValidationError` (a ``ValueError``) whose
message names the field, what it got and what it expects, for example::

    ValidationError: dwell: got [0.5, 0.6] (sum 1.1); expected p positive reals summing to 1

so callers can catch one type for all bad input.
"""

from __future__ import annotations

__all__ = ["AssumptionWarning", "PinEnvError", "UnknownArgumentError", "ValidationError"]


class PinEnvError(Exception):
    """Base class of pin_env's own exceptions."""


class ValidationError(PinEnvError, ValueError):
    """Bad input: names the field, the value received and what was expected.

    Parameters
    ----------
    field : str
        The name of the offending field or argument (``"adjacency[2]"``, ``"r"``, ...).
    got : object
        A short description of what was received.
    expected : str
        What would have been accepted.
    """

    def __init__(self, field: str, got: object, expected: str):
        self.field = field
        self.got = got
        self.expected = expected
        super().__init__(f"{field}: got {_text(got)}; expected {expected}")


def _text(got: object) -> str:
    """``str(got)``, also for what ``str`` refuses (an integer beyond Python's digit limit)."""
    if isinstance(got, int) and not isinstance(got, bool) and got.bit_length() > 256:
        return f"an integer of about {int(got.bit_length() * 0.30103)} digits"
    try:
        return str(got)
    except (ValueError, RecursionError):
        return f"a {type(got).__name__}"


class UnknownArgumentError(ValidationError, TypeError):
    """An argument a function or environment does not take, with the closest known names.

    The message says "did you mean" the closest names. Also a ``TypeError``, what Python raises
    for an unexpected keyword argument.

    ``UnknownArgumentError(message)`` with one argument keeps a whole message (Gymnasium's ``make``
    re-raises ``type(e)(message)`` with the env id added).

    Parameters
    ----------
    field : str
        The unknown argument's name, or a whole message (with no other argument).
    got : object, optional
        What was received.
    expected : str, optional
        The known arguments, with the closest names.
    """

    def __init__(self, field: str, got: object = None, expected: str | None = None):
        if got is None and expected is None:
            self.field, self.got, self.expected = None, None, None
            Exception.__init__(self, field)
        else:
            super().__init__(field, got, expected)


class AssumptionWarning(UserWarning):
    """A modelling assumption of the paper fails but the computation is still defined.

    Raised (as a warning) when the average graph has no directed spanning tree
    (the paper's Assumption 1).
    """
