r"""The one agreement and regret formula of every evaluation, and the gain-grid match.

A choice of speed b *agrees* with the exact oracle's best speed b* when

.. math:: b \le b^* + \text{AGREE\_RTOL}\cdot\max(1, |b^*|)

(a tie with the oracle counts as agreement; smaller b is faster). Its *regret* is b − b* and its
*normalized regret* (b − b*)/|b*|, with |b*| floored at :data:`REGRET_FLOOR`. The evaluation harness
(:mod:`pin_env.evaluation.harness`), the k-set comparisons (:mod:`pin_env.evaluation.sets`) and the
training scripts (``training/compare.py``, ``training/pretrain.py``, ``training/callbacks.py``,
``training/ceiling.py``) all use these functions.

Examples
--------
>>> from pin_env.evaluation.metrics import agrees, normalized_regret
>>> bool(agrees(-0.5, -0.5)), bool(agrees(-0.4, -0.5))
(True, False)
>>> float(normalized_regret(-0.25, -0.5))
0.5
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "AGREE_RTOL",
    "GAIN_RTOL",
    "REGRET_FLOOR",
    "agreement_tolerance",
    "agrees",
    "gain_index",
    "normalized_regret",
    "regret_summary",
]

#: A choice agrees with the oracle when b ≤ b* + AGREE_RTOL·max(1, |b*|) (ties count as agreement).
AGREE_RTOL = 1e-9
#: The floor of |b*| in the normalized regret (b − b*)/|b*|.
REGRET_FLOOR = 1e-12
#: Two gains are the same grid point when they differ by at most GAIN_RTOL·max(1, |w|).
GAIN_RTOL = 1e-12


def agreement_tolerance(b_star):
    """Return the slack of the agreement test: AGREE_RTOL·max(1, |b*|).

    Parameters
    ----------
    b_star : float or array_like
        The oracle's best speed(s) b*.

    Returns
    -------
    float or numpy.ndarray
        Same shape as ``b_star``.
    """
    return AGREE_RTOL * np.maximum(1.0, np.abs(b_star))


def agrees(b, b_star):
    """Whether a choice of speed b is as good as the oracle's b* (b ≤ b* + AGREE_RTOL·max(1, |b*|)).

    Parameters
    ----------
    b : float or array_like
        The speed(s) b = ln ρ(R)/T of the choice(s).
    b_star : float or array_like
        The oracle's best speed(s), broadcastable with ``b``.

    Returns
    -------
    numpy.bool_ or numpy.ndarray of bool
    """
    return np.asarray(b) <= np.asarray(b_star) + agreement_tolerance(b_star)


def normalized_regret(b, b_star):
    """Return the normalized regret (b − b*)/|b*|, |b*| floored at :data:`REGRET_FLOOR`.

    Parameters
    ----------
    b : float or array_like
        The speed(s) of the choice(s).
    b_star : float or array_like
        The oracle's best speed(s), broadcastable with ``b``.

    Returns
    -------
    numpy.float64 or numpy.ndarray
    """
    b_star = np.asarray(b_star, dtype=float)
    return (np.asarray(b, dtype=float) - b_star) / np.maximum(np.abs(b_star), REGRET_FLOOR)


def regret_summary(b, b_star) -> dict[str, float]:
    """Top-1 agreement, mean and median regret b − b* and mean normalized regret of paired speeds.

    Parameters
    ----------
    b : array_like
        Shape (n,): the speeds of the choices.
    b_star : array_like
        Shape (n,): the oracle's best speeds.

    Returns
    -------
    dict
        ``top1``, ``regret``, ``median_regret``, ``normalized_regret`` (floats).
    """
    b, b_star = np.asarray(b, dtype=float), np.asarray(b_star, dtype=float)
    regret = b - b_star
    return {
        "top1": float(np.mean(agrees(b, b_star))),
        "regret": float(np.mean(regret)),
        "median_regret": float(np.median(regret)),
        "normalized_regret": float(np.mean(normalized_regret(b, b_star))),
    }


def gain_index(grid: Sequence[float] | np.ndarray, gain: float) -> int | None:
    """Return the index of ``gain`` in a gain grid, up to GAIN_RTOL·max(1, |w|) (None if it is not a grid point).

    Parameters
    ----------
    grid : sequence of float
        The gain grid.
    gain : float
        A chosen gain.

    Returns
    -------
    int or None
        The first matching index.

    Examples
    --------
    >>> gain_index([1.0, 5.0, 10.0], 5.0 + 1e-14), gain_index([1.0, 5.0], 2.0)
    (1, None)
    """
    grid = np.asarray(grid, dtype=float)
    hits = np.flatnonzero(np.abs(grid - gain) <= GAIN_RTOL * np.maximum(1.0, np.abs(grid)))
    return int(hits[0]) if hits.size else None
