r"""Truncation bounds of the exponential's Taylor series (shared by the batched, n = 2 and sparse kernels).

:math:`\theta_K(\mathrm{tol})` is the largest x with :math:`\sum_{j > K} x^j / j! \le \mathrm{tol}`: the
remainder of :math:`e^x`'s degree-K Taylor polynomial (equivalently :math:`e^x P(K + 1, x)`, P the regularised
lower incomplete gamma function). A matrix Y with :math:`\|Y\| \le \theta_K` has its exponential's degree-K
Taylor polynomial within tol of :math:`e^{\|Y\|}`.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

__all__ = ["taylor_theta", "taylor_thetas"]


def _remainder(x: float, degree: int) -> float:
    """sum_{j > degree} x^j / j! by the series itself (no cancellation, x >= 0)."""
    term = x ** (degree + 1) / math.factorial(degree + 1)
    total, j = term, degree + 1
    while term > 1e-30 * total:
        j += 1
        term *= x / j
        total += term
    return total


@cache
def taylor_theta(degree: int, tol: float = 2.0**-53) -> float:
    r"""Largest x with :math:`\sum_{j > K} x^j / j! \le` ``tol`` (K = ``degree``), by bisection.

    Parameters
    ----------
    degree : int
        The Taylor degree K ≥ 1.
    tol : float
        The bound on the remainder (default :math:`2^{-53}`, the unit round-off).

    Returns
    -------
    float
        :math:`\theta_K`, to the last bits (60 bisection steps on a bracket found by doubling).

    Examples
    --------
    >>> round(taylor_theta(18), 4)
    1.1433
    """
    lo, hi = 0.0, 1.0
    while _remainder(hi, degree) <= tol:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _remainder(mid, degree) <= tol else (lo, mid)
    return lo


def taylor_thetas(tol: float, max_degree: int) -> np.ndarray:
    """theta[K] = :func:`taylor_theta` (K, tol) for K = 1 … ``max_degree`` (theta[0] = 0).

    Parameters
    ----------
    tol : float
        The bound on the remainder (ARPACK's relative tolerance in :mod:`pin_env.core.sparse`).
    max_degree : int
        The largest Taylor degree.

    Returns
    -------
    numpy.ndarray
        Shape (max_degree + 1,).
    """
    thetas = np.zeros(max_degree + 1)
    for degree in range(1, max_degree + 1):
        thetas[degree] = taylor_theta(degree, tol)
    return thetas
