r"""The generators of the error dynamics and their checks.

W diagonals, :math:`D_k`, the reduced :math:`-\lambda(rL_k + W)`, exponent bounds and the
balancing similarity.

Every kernel of the dense path (:mod:`pin_env.core.log_rho`) starts from these arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from pin_env.checks import short_repr
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "MAX_EXPONENT_ENTRY",
    "balanced_system",
    "check_exponent_bound",
    "check_exponent_range",
    "exponent_norm_bound",
    "gain_matrix",
    "general_generators",
    "reduced_generators",
]

#: Largest |entry| of f_k T D_k for which b is computed (double precision's working range).
MAX_EXPONENT_ENTRY = 1e15


def gain_matrix(system: SwitchedSystem, gains: object) -> np.ndarray:
    """Normalise pinnings to an array of W diagonals, shape (C, N).

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        The gain grid.
    """
    N = system.num_nodes
    if isinstance(gains, Pinning):
        return gains.gain_vector(N)[None, :]
    if isinstance(gains, Sequence) and gains and all(isinstance(g, Pinning) for g in gains):
        return np.stack([g.gain_vector(N) for g in gains])
    try:
        w = np.array(gains, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValidationError(
            "gains", short_repr(gains), "a Pinning, a list of Pinnings or an array of W diagonals"
        ) from None
    if w.ndim == 1:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != N:
        raise ValidationError("gains", f"an array of shape {w.shape}", f"shape (C, {N}): one W diagonal per candidate")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValidationError("gains", "negative, NaN or infinite gains", "finite gains ≥ 0")
    return w


def general_generators(system: SwitchedSystem, w: np.ndarray) -> np.ndarray:
    """Build the generators D for candidates ``w`` (C, N): shape (C, p, Nn, Nn).

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        W diagonals; row c gives the p generators of candidate c.
    """
    N, n, p = system.num_nodes, system.state_dim, system.num_topologies
    eye_n = np.eye(N)
    base = np.stack([np.kron(eye_n, system.A) - system.r * np.kron(L, system.coupling) for L in system.laplacians])
    D = np.broadcast_to(base, (w.shape[0], p, N * n, N * n)).copy()
    D6 = D.reshape(w.shape[0], p, N, n, N, n)
    idx = np.arange(N)
    # advanced indices around a slice move to the front: shape (N, C, p, n, n)
    D6[:, :, idx, :, idx, :] -= w.T[:, :, None, None, None] * system.coupling
    return D


def reduced_generators(system: SwitchedSystem, w: np.ndarray, c: complex) -> np.ndarray:
    """Reduced generators :math:`-c(r L_k + W)` (c real or complex), shape (C, p, N, N).

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        The pinning gains, a row per candidate.
    c : float or complex
        The factor c of the reduced generators -c(rL_k + W).
    """
    M = -c * system.r * system.laplacians
    G = np.broadcast_to(M, (w.shape[0],) + M.shape).copy()
    idx = np.arange(system.num_nodes)
    G[:, :, idx, idx] -= c * w[:, None, :]
    return G


def exponent_norm_bound(
    system: SwitchedSystem, w: np.ndarray, taus: np.ndarray, lam: complex | None = None
) -> np.ndarray:
    r"""Bound :math:`\sum_k \|\tau_k G_k\|_1` from above, per candidate (C,).

    Candidates with a small bound, or :func:`~pin_env.core.near_identity.stiff` ones, go to the
    plain path, which uses :func:`~pin_env.core.near_identity.log_rho_near_identity`.

    With ``lam`` the reduced problem :math:`G_k = -\lambda(rL_k + W)`; without it the full
    :math:`D_k`, bounded by :math:`\tau_k(\|A\|_1 + \|rL_k + W\|_1\|\Lambda\|_1)`.

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        W diagonals (their largest entries enter the bound).
    taus : numpy.ndarray, shape (p,)
        Segment durations :math:`\tau_k = f_k T`.
    lam : complex or None
        The eigenvalue λ of Λ of the reduced problem (None: the full D_k).
    """
    col = np.abs(system.r * system.laplacians).sum(axis=1)  # (p, N): column sums of |r L_k|
    total = (col[None, :, :] + w[:, None, :]).max(axis=2) @ taus  # sum_k tau_k ||r L_k + W||_1
    if lam is not None:
        return abs(lam) * total
    return total * np.abs(system.coupling).sum(axis=0).max() + taus.sum() * np.abs(system.A).sum(axis=0).max()


def check_exponent_bound(biggest: float) -> None:
    """Raise :class:`~pin_env.errors.PinEnvError` unless ``biggest`` <= :data:`MAX_EXPONENT_ENTRY`.

    Parameters
    ----------
    biggest : float
        The largest |entry| of the exponents f_k T D_k (or a bound of it).
    """
    if not biggest <= MAX_EXPONENT_ENTRY:
        raise PinEnvError(
            f"the exponents f_k T D_k have entries up to {biggest:.3g}; pin_env computes b only "
            f"while they stay below {MAX_EXPONENT_ENTRY:.0e} (double precision): reduce T, r, "
            "the gains or A"
        )


def check_exponent_range(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> None:
    """Raise PinEnvError unless every entry of f_k T D_k is within double precision's working range.

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        W diagonals.
    taus : numpy.ndarray, shape (p,)
        Segment durations f_k T (the largest period, for many).
    """
    a, c, lap = system.largest_entries
    r, top = system.r, float(w.max()) if w.size else 0.0
    # in Python floats (p values: fewer NumPy calls than the arrays); an overflow gives inf, without warnings
    bounds = [t * (a + c * (r * g + top)) for t, g in zip(np.asarray(taus).tolist(), lap.tolist(), strict=True)]
    check_exponent_bound(math.nan if any(b != b for b in bounds) else max(bounds))  # NaN (inf * 0): refused too


def balanced_system(system: SwitchedSystem) -> SwitchedSystem:
    r"""Return the same system with A and Λ replaced by :math:`S^{-1} A S`, :math:`S^{-1} \Lambda S`, S diagonal.

    S (powers of two: the similarity is exact in floating point) balances :math:`|A| + |\Lambda|`
    (``scipy.linalg.matrix_balance``); :math:`(I_N \otimes S)` then carries every
    :math:`D_k` into the balanced one, so R keeps its spectrum exactly, while a strongly
    non-normal Λ (say [[1, 1000], [0, 1 + 1e-9]]) loses most of its non-normality; the
    exponentials and their product are then accurate at large r T where the unbalanced
    ones lose digits. Returns ``system`` itself when S = I.

    Parameters
    ----------
    system : SwitchedSystem
    """
    with np.errstate(invalid="ignore"):  # scipy casts its (unused) permutation to int: NaN for some inputs
        _, (scale, _) = scipy.linalg.matrix_balance(
            np.abs(system.A) + np.abs(system.coupling), permute=False, separate=True
        )
    if np.all(scale == 1.0):
        return system
    A = system.A * scale[None, :] / scale[:, None]
    coupling = system.coupling * scale[None, :] / scale[:, None]
    return SwitchedSystem(
        A, coupling, system.r, system.laplacians, dwell=system.dwell, name=system.name, check_assumption=False
    )
