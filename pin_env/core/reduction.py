"""Reductions of the Nn x Nn problem to N x N ones: the commuting split.

Proposition 1 and its generalisation to commuting, simultaneously diagonalisable or
triangularisable A and Λ.

See the "Reductions to N x N" notes of :mod:`pin_env.core.speed`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["COMMUTATOR_TOL", "SPLIT_MAX_COND", "Groups", "commuting_split"]

#: Largest relative commutator ||A Λ - Λ A|| / (||A|| ||Λ||) counted as commuting.
COMMUTATOR_TOL = 1e-14
#: Largest cond(V) of the common eigenvector basis the split uses.
SPLIT_MAX_COND = 1e3
#: One (λ, max Re a) per distinct eigenvalue λ of Λ (conjugate pairs once).
Groups = list[tuple[complex, float]]


def commuting_split(A: np.ndarray, coupling: np.ndarray) -> list[tuple[complex, float]] | None:
    r"""Return the groups :math:`(\lambda, \max \operatorname{Re} a)` of the split, or None if it does not apply.

    :math:`\Lambda = cI` gives ``[(c, max Re eig(A))]`` exactly. Otherwise A and Λ must
    commute (relative commutator <= 1e-14) and be diagonalised by one V with
    cond(V) <= 1e3 (checked on the residuals). One entry per distinct λ, conjugate
    pairs once (they give conjugate products of equal spectral radius).

    Parameters
    ----------
    A, coupling : numpy.ndarray, shape (n, n)
        The agent dynamics A and the inner coupling Λ whose common structure is sought.
    """
    n = A.shape[0]
    c = coupling[0, 0]
    if np.array_equal(coupling, c * np.eye(n)):
        return [(float(c), float(np.linalg.eigvals(A).real.max()))]
    a_max, c_max = np.abs(A).max(), np.abs(coupling).max()
    if a_max == 0 or c_max == 0:
        return _triangular_split(A, coupling)
    As, Cs = A / a_max, coupling / c_max  # the relative commutator is scale-free; no overflow in the norms
    if np.linalg.norm(As @ Cs - Cs @ As) > COMMUTATOR_TOL * np.linalg.norm(As) * np.linalg.norm(Cs):
        return _triangular_split(A, coupling)
    # a generic combination has the common eigenvectors (if both are diagonalisable)
    _, V = np.linalg.eig(coupling + (np.sqrt(2.0) - 1.0) * A)
    if not np.all(np.isfinite(V)) or np.linalg.cond(V) > SPLIT_MAX_COND:
        return _triangular_split(A, coupling)
    Vinv = np.linalg.inv(V)
    lam_mat = Vinv @ coupling @ V
    a_mat = Vinv @ A @ V
    off = ~np.eye(n, dtype=bool)
    tol = 1e-12
    if np.abs(lam_mat[off]).max(initial=0.0) > tol * max(np.abs(coupling).max(), 1e-300) or np.abs(a_mat[off]).max(
        initial=0.0
    ) > tol * max(np.abs(A).max(), 1e-300):
        return None
    return _split_groups(np.diag(lam_mat), np.diag(a_mat))


def _split_groups(lam: np.ndarray, a: np.ndarray) -> list[tuple[complex, float]]:
    """One (λ, max Re a) per distinct λ (conjugate pairs once) from paired diagonals ``lam``, ``a``."""
    n = lam.size
    groups: list[tuple[complex, float]] = []
    used = np.zeros(n, dtype=bool)
    atol = 1e-12 * max(np.abs(lam).max(), 1e-300)
    for j in range(n):
        if used[j]:
            continue
        same = np.abs(lam - lam[j]) <= atol
        conj = np.abs(lam - np.conj(lam[j])) <= atol
        used |= same | conj
        value = complex(lam[j]) if abs(lam[j].imag) > atol else float(lam[j].real)
        if isinstance(value, complex) and value.imag < 0:
            value = value.conjugate()
        groups.append((value, float(a[same | conj].real.max())))
    return groups


def _triangular_split(A: np.ndarray, coupling: np.ndarray) -> list[tuple[complex, float]] | None:
    r"""Return the split of :func:`commuting_split` from one unitary Schur basis that triangularises both A and Λ.

    Then :math:`D_k` is block upper triangular (component-major) with diagonal blocks
    :math:`a_{jj} I - \lambda_{jj}(rL_k + W)`, and the spectrum of R is the union of the
    diagonal blocks' spectra: exact, and well-conditioned even where Λ is nearly defective
    (its eigenvectors, which :func:`commuting_split` would use, are not). Tried with the
    Schur vectors of Λ, of A and of a generic combination; None if none triangularises both
    (strictly lower parts above 1e-14 of the norms).
    """
    norm_a, norm_l = np.linalg.norm(A), np.linalg.norm(coupling)
    lower = np.tril_indices(A.shape[0], -1)
    for C in (coupling, A, coupling + (np.sqrt(2.0) - 1.0) * A):
        try:
            _, U = scipy.linalg.schur(C.astype(complex), output="complex")
        except (ValueError, np.linalg.LinAlgError):
            continue
        lam_t, a_t = U.conj().T @ coupling @ U, U.conj().T @ A @ U
        if np.abs(lam_t[lower]).max(initial=0.0) <= COMMUTATOR_TOL * norm_l and np.abs(a_t[lower]).max(
            initial=0.0
        ) <= COMMUTATOR_TOL * max(norm_a, 1e-300):
            return _split_groups(np.diag(lam_t), np.diag(a_t))
    return None
