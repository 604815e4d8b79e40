"""Generic input validators: the one home of pin_env's checks on user input.

Every function here either returns the value in a normal form or raises
:class:`~pin_env.errors.ValidationError` naming the field, what it got (a short
printable description, :func:`short_repr`) and what it expects. The module depends
only on :mod:`pin_env.errors` and numpy, so every part of the package (core,
scenarios, environments, agents, CLI) can use it.

Examples
--------
>>> from pin_env.checks import check_gains, check_int, short_repr
>>> check_gains([1, 5.0])
(1.0, 5.0)
>>> check_int(3, "episode_length", lo=1)
3
>>> short_repr("x" * 100, limit=10)
"'xxxxxx..."
>>> check_int(0, "episode_length", lo=1)
Traceback (most recent call last):
...
pin_env.errors.ValidationError: episode_length: got 0; expected an integer ≥ 1
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pin_env.errors import ValidationError

__all__ = [
    "MAX_GAINS",
    "MIN_PERIOD",
    "check_bool",
    "check_choice",
    "check_gains",
    "check_int",
    "check_n_jobs",
    "check_nodes",
    "check_nonneg",
    "check_output_path",
    "check_period",
    "check_positive_real",
    "short_repr",
]

#: Most gains a gain grid may hold.
MAX_GAINS = 10_000
#: Smallest switching period accepted: below it ln ρ(R) = b T leaves double precision's
#: normal range (b tends to the average system's b̄).
MIN_PERIOD = 1e-250


def short_repr(value: object, limit: int = 80) -> str:
    """Describe ``value`` for an error message: short, printable, never failing.

    Parameters
    ----------
    value : object
        Anything.
    limit : int, default 80
        Most characters returned; a longer ``repr`` is cut and ends with ``"..."``.

    Returns
    -------
    str
        ``repr(value)`` with non-printable characters escaped, at most ``limit``
        characters; ``"a <type>"`` where ``repr`` fails, and a digit count for
        integers too long to print.

    Examples
    --------
    >>> short_repr([1, 2])
    '[1, 2]'
    >>> short_repr(10**1000)
    'an integer of about 1000 digits'
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # e.g. an int past Python's digit limit, deep nesting
        return f"a {type(value).__name__}"
    # every character escapes to one or more, so cutting the repr at limit + 1 first is exact
    text = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text[: limit + 1])
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_bool(value: object) -> bool:
    return isinstance(value, (bool, np.bool_))


def check_positive_real(value: object, field: str, allow_zero: bool = False) -> float:
    """Convert ``value`` to a finite float > 0 (or ≥ 0).

    Parameters
    ----------
    value : object
        A real number (a Python or numpy int or float); booleans and strings are refused.
    field : str
        The name the error message gives the value.
    allow_zero : bool, default False
        Accept 0.

    Returns
    -------
    float

    Examples
    --------
    >>> check_positive_real(2, "r")
    2.0
    """
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValidationError(field, short_repr(value), "a real number (not a boolean or a string)")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValidationError(field, short_repr(value), "a real number") from None
    except OverflowError:
        raise ValidationError(field, short_repr(value), "a finite real number (|x| < 1.8e308)") from None
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise ValidationError(
            field, short_repr(value), "a finite real number ≥ 0" if allow_zero else "a finite real number > 0"
        )
    return x


def check_nonneg(value: object, field: str) -> float:
    """Check a finite real number ≥ 0 (an int or float, numpy's included; not a boolean).

    Parameters
    ----------
    value : object
        A number (bools, strings and non-finite values are refused).
    field : str
        Its name in the error message.

    Returns
    -------
    float

    Examples
    --------
    >>> check_nonneg(0, "cost")
    0.0
    """
    if (
        _is_bool(value)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or abs(value) > 1e308
        or not math.isfinite(value)
        or value < 0
    ):
        raise ValidationError(field, short_repr(value), "a finite real number ≥ 0")
    return float(value)


def check_int(value: object, field: str, lo: int, hi: int | None = None) -> int:
    """Check an integer in ``[lo, hi]`` (``hi=None``: no upper bound); booleans are refused.

    Parameters
    ----------
    value : object
        The value to check (a Python or numpy integer).
    field : str
        Named in the error message (an env kwarg, a CLI option, ...).
    lo : int
        Smallest value accepted.
    hi : int, optional
        Largest value accepted.

    Returns
    -------
    int

    Examples
    --------
    >>> check_int(4, "budget", 1, 10)
    4
    """
    if _is_bool(value) or not isinstance(value, (int, np.integer)) or value < lo or (hi is not None and value > hi):
        expected = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer ≥ {lo}"
        raise ValidationError(field, short_repr(value), expected)
    return int(value)


def check_bool(value: object, field: str) -> bool:
    """Check ``True`` or ``False`` (numpy's ``bool_`` too); anything else is refused.

    Parameters
    ----------
    value : object
        The flag.
    field : str
        The name of the flag in the error message.

    Returns
    -------
    bool

    Examples
    --------
    >>> check_bool(True, "render")
    True
    """
    if not _is_bool(value):
        raise ValidationError(field, short_repr(value), "True or False")
    return bool(value)


def check_choice(value: object, field: str, choices: tuple) -> Any:
    """Check that ``value`` is one of the strings ``choices``.

    Parameters
    ----------
    value : object
        The option.
    field : str
        The name of the option, for the error message.
    choices : tuple of str
        The accepted values.

    Returns
    -------
    str
        ``value``.

    Examples
    --------
    >>> check_choice("flat", "observation", ("flat", "dict"))
    'flat'
    """
    if not isinstance(value, str) or value not in choices:
        raise ValidationError(field, short_repr(value), f"one of {list(choices)}")
    return value


def check_gains(gains: object, field: str = "gains") -> tuple[float, ...]:
    """Check a non-empty flat list of finite gains ≥ 0 (a single number is a list of one).

    Parameters
    ----------
    gains : number or sequence of numbers
        The gain grid.
    field : str, default "gains"
        Names the grid in the error message.

    Returns
    -------
    tuple of float

    Examples
    --------
    >>> check_gains(5)
    (5.0,)
    """
    if isinstance(gains, dict):
        raise ValidationError(field, "a dict", "a list of gains ≥ 0")
    if isinstance(gains, (str, bytes)) or not hasattr(gains, "__iter__"):
        gains = [gains]
    if (
        isinstance(gains, np.ndarray)
        and gains.ndim > 1
        or isinstance(gains, (list, tuple))
        and any(isinstance(g, (list, tuple, dict, np.ndarray)) for g in gains)
    ):
        raise ValidationError(field, short_repr(gains), "a flat list of gains ≥ 0")
    values = list(gains)  # type: ignore[arg-type]
    if not values:
        raise ValidationError(field, "an empty list", "at least one gain ≥ 0")
    if len(values) > MAX_GAINS:
        raise ValidationError(field, f"{len(values)} gains", f"at most {MAX_GAINS}")
    return tuple(check_positive_real(g, field, allow_zero=True) for g in values)


def check_nodes(nodes: object, num_nodes: int, field: str = "nodes") -> np.ndarray:
    """Check distinct node indices in ``[0, num_nodes - 1]``; ``None`` means every node.

    Parameters
    ----------
    nodes : int, sequence of int or None
        The candidate nodes (0-based).
    num_nodes : int
        N, the number of nodes.
    field : str, default "nodes"
        Names the candidates in the error message.

    Returns
    -------
    numpy.ndarray of int, shape (C,)

    Examples
    --------
    >>> check_nodes([2, 0], 3)
    array([2, 0])
    >>> check_nodes(None, 3)
    array([0, 1, 2])
    """
    if nodes is None:
        return np.arange(num_nodes)
    values = np.atleast_1d(np.asarray(nodes))
    if values.size == 0 or values.dtype.kind not in "iu" or values.ndim != 1:
        raise ValidationError(field, short_repr(nodes), f"a non-empty list of node indices in [0, {num_nodes - 1}]")
    if values.min() < 0 or values.max() >= num_nodes:
        bad = int(values[(values < 0) | (values >= num_nodes)][0])
        raise ValidationError(field, bad, f"a node index in [0, {num_nodes - 1}]")
    if len(set(values.tolist())) != values.size:
        raise ValidationError(field, values.tolist(), "distinct node indices")
    return values.astype(int)


def check_period(period: object, field: str = "period") -> float:
    """Check a switching period T: a finite real number ≥ :data:`MIN_PERIOD`.

    Parameters
    ----------
    period : object
        The period.
    field : str, default "period"
        Names the period in the error message.

    Returns
    -------
    float

    Examples
    --------
    >>> check_period(2)
    2.0
    """
    T = check_positive_real(period, field)
    if T < MIN_PERIOD:
        raise ValidationError(
            field,
            repr(T),
            f"T ≥ {MIN_PERIOD:g}: below it ln ρ(R) = b T leaves double "
            "precision's normal range (b tends to the average system's b̄, "
            "pin_env.core.average.average_speeds_of)",
        )
    return T


def check_n_jobs(n_jobs: object, field: str = "n_jobs") -> int | None:
    """Check a number of worker processes: None (automatic), -1 (every core) or an integer ≥ 1.

    Parameters
    ----------
    n_jobs : object
        None, -1 or a positive integer (a bool is refused).
    field : str, default "n_jobs"
        Names the option in the error message.

    Returns
    -------
    int or None

    Examples
    --------
    >>> check_n_jobs(-1)
    -1
    """
    if n_jobs is not None and (
        _is_bool(n_jobs) or not isinstance(n_jobs, (int, np.integer)) or not (n_jobs >= 1 or n_jobs == -1)
    ):
        raise ValidationError(field, repr(n_jobs), "None (automatic), -1 (all cores) or an integer ≥ 1")
    return None if n_jobs is None else int(n_jobs)


def check_output_path(path: str | os.PathLike, field: str = "--out", force: bool = False) -> Path:
    """Check that ``path`` can be written: its folder exists and is writable, no file there unless ``force``.

    Called before the work, so a long run does not fail at its end.

    Parameters
    ----------
    path : str or os.PathLike
        The file path.
    field : str, default "--out"
        Names the option in the error message.
    force : bool
        An existing file may be replaced.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> check_output_path("/no/such/folder/out.npz", "--json")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pin_env.errors.ValidationError: --json: got /no/such/folder/out.npz; expected a path in an existing folder ...
    """
    target = Path(path)
    if target.is_dir():
        raise ValidationError(field, str(target), "a file path (it is a folder)")
    if target.exists() and not force:
        raise ValidationError(field, str(target), "a path with no file yet (or --force to replace it)")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise ValidationError(field, str(target), f"a path in an existing folder ({folder} does not exist)")
    if not os.access(folder, os.W_OK):
        raise ValidationError(field, str(target), f"a path in a writable folder ({folder} is not writable)")
    return target
