"""Truncation bounds of the exponential's Taylor series (shared by the n = 2 kernel and the sparse path)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["taylor_thetas"]


def taylor_thetas(tol: float, max_degree: int) -> np.ndarray:
    """theta[K]: largest x with sum_{j>K} x^j / j! <= tol (remainder of e^x's Taylor series).

    Parameters
    ----------
    tol : float
        ARPACK's relative tolerance (see :mod:`pin_env.core.sparse`).
    max_degree : int
        The largest Taylor degree.
    """
    thetas = np.zeros(max_degree + 1)
    for degree in range(1, max_degree + 1):

        def remainder(x: float, degree: int = degree) -> float:
            term = x ** (degree + 1) / math.factorial(degree + 1)
            total, j = term, degree + 1
            while term > 1e-30 * total:
                j += 1
                term *= x / j
                total += term
            return total

        lo, hi = 0.0, 1.0
        while remainder(hi) <= tol:
            hi *= 2.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if remainder(mid) <= tol else (lo, mid)
        thetas[degree] = lo
    return thetas
