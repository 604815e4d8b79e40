r"""Truncation bounds of the exponential's Taylor series (shared by the batched, n = 2 and sparse kernels).

:math:`\theta_K(\mathrm{tol})` is the largest x with :math:`\sum_{j > K} x^j / j! \le \mathrm{tol}`: the
remainder of :math:`e^x`'s degree-K Taylor polynomial (equivalently :math:`e^x P(K + 1, x)`, P the regularised
lower incomplete gamma function). A matrix Y with :math:`\|Y\| \le \theta_K` has its exponential's degree-K
Taylor polynomial within tol of :math:`e^{\|Y\|}`.

:func:`taylor18` evaluates the degree-18 Taylor polynomial of a matrix in five products (Paterson–Stockmeyer
needs six for degree 16), so the batched kernels scale by :math:`\theta_{18}` = 1.1433 instead of
:math:`\theta_{16}` = 0.8246, often one squaring fewer.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

__all__ = ["TAYLOR18_TABLE", "scaling_squarings", "taylor18", "taylor18_stack", "taylor_theta", "taylor_thetas"]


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


def scaling_squarings(norms, theta: float):
    r"""Return the least s ≥ 0 with :math:`2^{-s} \nu \le \theta`: the squarings of scaling and squaring.

    Exactly :math:`\max(0, \lceil \log_2(\nu / \theta) \rceil)` of the rounded quotient :math:`x = \nu / \theta`,
    but from the exponent e of ``frexp`` (:math:`x' = f 2^e`, :math:`f \in [0.5, 1)`) of the next double below
    x, so an exact power of two :math:`2^k` gives k, not k + 1, and no rounded logarithm can give one squaring
    too few. No squarings for ν = 0 or NaN. Every kernel that scales an exponent (or a φ-function) by
    :math:`2^{-s}` takes s from here.

    Parameters
    ----------
    norms : float or ndarray
        The norms ν (≥ 0) of the matrices to scale.
    theta : float
        The largest norm the kernel's polynomial (or Padé approximant) takes, e.g. :func:`taylor_theta`.

    Returns
    -------
    int or ndarray of int
        s, elementwise (a Python int for a scalar ν).

    Examples
    --------
    >>> scaling_squarings(8.0, 1.0), scaling_squarings(8.000001, 1.0), scaling_squarings(0.3, 1.0)
    (3, 4, 0)
    >>> scaling_squarings(np.array([0.0, 2.0, 5.0]), 1.0).tolist()
    [0, 1, 3]
    """
    if np.ndim(norms) == 0:
        x = float(norms) / theta
        return max(0, math.frexp(math.nextafter(x, 0.0))[1]) if x == x else 0
    return np.maximum(np.frexp(np.nextafter(np.asarray(norms, dtype=float) / theta, 0.0))[1], 0)


#: Coefficients of :func:`taylor18`: row i holds :math:`B_{i+1}` on :math:`(I, Y, Y^2, Y^3, Y^6)`.
TAYLOR18_TABLE = np.array(
    [
        [0.0, 0.012576716386230051, 0.001006137310898404, 0.00011179303454426712, 0.0],
        [1.0, 0.24591022090110864, 1.3626670832081904, 0.4989210256916943, -0.0006409274300585366],
        [-11.148502971774368, 1.680158138789062, 0.05717798464788655, -0.0069821012248805206, 3.3497501708607054e-05],
        [0.0, -0.06764045190713819, 0.06759613017704597, 0.029555257042931552, -1.391802575160607e-05],
        [0.0, 0.0, 0.7368698130692187, 0.13515777876401897, 0.00011179303454426712],
    ]
)
#: ... the same on the stacked powers (Y, Y^2, Y^3, Y^6, I) of :func:`taylor18_stack`.
_STACKED_TABLE = np.ascontiguousarray(np.roll(TAYLOR18_TABLE, -1, axis=1))


def taylor18_stack(powers: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    r"""Evaluate the degree-18 Taylor polynomial of a stack in the caller's buffers (five products, no solve).

    ``powers`` (5, B, m, m) holds Y in ``powers[0]`` and identities in ``powers[4]`` (kept); ``blocks``
    (5, B, m, m) is scratch. Computes :math:`Y^2, Y^3, Y^6 = (Y^3)^2` into ``powers[1:4]``, the five
    combinations :math:`B_i` of :math:`(I, Y, Y^2, Y^3, Y^6)` (rows of :data:`TAYLOR18_TABLE`) in one
    contraction, :math:`A_9 = B_1 B_5 + B_4` into ``powers[0]`` and
    :math:`T_{18}(Y) = B_2 + (B_3 + A_9) A_9` into ``powers[1]`` (Y is overwritten). See :func:`taylor18`.

    Parameters
    ----------
    powers : numpy.ndarray, shape (5, B, m, m)
        Y, three work stacks and identities (C-contiguous).
    blocks : numpy.ndarray, shape (5, B, m, m)
        Work stacks (C-contiguous).

    Returns
    -------
    numpy.ndarray, shape (B, m, m)
        :math:`T_{18}(Y)`: the view ``powers[1]``.
    """
    np.matmul(powers[0], powers[0], out=powers[1])
    np.matmul(powers[1], powers[0], out=powers[2])
    np.matmul(powers[2], powers[2], out=powers[3])
    np.matmul(_STACKED_TABLE, powers.reshape(5, -1), out=blocks.reshape(5, -1))
    np.matmul(blocks[0], blocks[4], out=powers[0])
    powers[0] += blocks[3]  # A_9
    blocks[2] += powers[0]
    np.matmul(blocks[2], powers[0], out=powers[1])
    powers[1] += blocks[1]
    return powers[1]


def taylor18(Y: np.ndarray) -> np.ndarray:
    r"""Evaluate the degree-18 Taylor polynomial :math:`T_{18}(Y) = \sum_{j \le 18} Y^j / j!` in five products.

    .. math::

        A_9 = B_1 B_5 + B_4, \qquad T_{18}(Y) = B_2 + (B_3 + A_9) A_9,

    with :math:`B_i` linear combinations of :math:`I, Y, Y^2, Y^3, Y^6 = (Y^3)^2`
    (:data:`TAYLOR18_TABLE`): the products :math:`Y^2, Y^3, Y^6, B_1 B_5, (B_3 + A_9) A_9`.
    In exact arithmetic this *is* the Taylor polynomial (:math:`A_9` has degree 9, every one of the
    19 coefficients matches :math:`1/j!`), so the truncation bound of :func:`taylor_theta` (18)
    holds unchanged: for :math:`\|Y\| \le \theta_{18}` = 1.1433 the remainder is below
    :math:`2^{-53} e^{\|Y\|}`.

    How the table was found (this project's derivation): :math:`A_9 = B_1 B_5 + B_4` can be any
    polynomial q of degree 9 (:math:`B_1 B_5` gives the terms of degree 4, 5, 7, 8, 9 and
    :math:`B_4` the rest), and :math:`q^2 + B_3 q + B_2 = T_{18}` with :math:`B_2, B_3` on the
    powers 0, 1, 2, 3, 6 is, after the top three coefficients of q (from degrees 18, 17, 16) and
    :math:`B_2` (degrees 0–3, 6), a square system of 11 polynomial equations (degrees 4, 5,
    7–15) in 11 unknowns (:math:`q_1, \dots, q_6` and :math:`B_3`; :math:`q_0 = 0` without loss).
    Least squares from random starts finds 6 real solutions up to the sign of q; Newton
    (mpmath, 50 digits) polishes them. The one kept has the smallest coefficients
    (:math:`B_3`'s identity term −11.15, the others below 2 in modulus), and measured the smallest rounding
    error on matrices with :math:`\|Y\|_1 \le \theta_{18}` (≤ 3.2e-16 relative against a
    long-double Taylor sum; Paterson–Stockmeyer at degree 16: 1.6e-16); :math:`B_1 B_5` is the
    factorisation with :math:`B_5`'s Y term 0 and its :math:`Y^6` coefficient equal to
    :math:`B_1`'s :math:`Y^3` one. The tests expand the table in exact rational arithmetic.

    Parameters
    ----------
    Y : numpy.ndarray, shape (..., m, m)
        A matrix or a stack of matrices.

    Returns
    -------
    numpy.ndarray, shape (..., m, m)
        :math:`T_{18}(Y)` of each matrix.

    Examples
    --------
    >>> import scipy.linalg
    >>> Y = np.array([[-0.5, 0.4], [0.1, -0.2]])
    >>> bool(np.abs(taylor18(Y) - scipy.linalg.expm(Y)).max() < 1e-15)
    True
    >>> bool(abs(taylor18(np.array([[1.0]]))[0, 0] - sum(1 / math.factorial(j) for j in range(19))) < 1e-15)
    True
    """
    Y = np.asarray(Y, dtype=float)
    m = Y.shape[-1]
    stack = Y.reshape(-1, m, m)
    powers = np.empty((5, *stack.shape))
    powers[0] = stack
    powers[4] = np.eye(m)
    return taylor18_stack(powers, np.empty_like(powers)).reshape(Y.shape).copy()
