"""The certified dominant eigenvalue of a renormalised product and the robust product kernel.

:func:`dominant_log_modulus` (repeated squaring + Rayleigh–Ritz with a certificate, else
``eigvals``) and :func:`log_rho_products`, ln ρ of an ordered product of matrix exponentials
with the shifts and renormalisations of the "Numerics" notes of :mod:`pin_env.core.speed`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from pin_env.core.near_identity import STIFF_MAX_GROWTH, log_rho_near_identity, near_identity, stiff
from pin_env.errors import PinEnvError

__all__ = ["GERSHGORIN_SPAN", "dominant_log_modulus", "log_rho_products", "normalised_factors", "product_log_rho"]

#: The trace shift is used when tau * (Gershgorin width of the real parts) is at most this.
GERSHGORIN_SPAN = 600.0
#: Matrix size from which the dominant eigenvalue comes from squaring + Rayleigh–Ritz (else eigvals).
_SUBSPACE_FROM = 24
#: Subspace dimension of the Rayleigh–Ritz step (clusters up to this minus one are resolved).
_SUBSPACE_DIM = 8
#: Squarings tried (P^(2^j), j <= this) before falling back to eigvals.
_MAX_SQUARINGS = 10
#: Singular values of Z @ Omega below this (relative) count as zero.
_RANK_TOL = 1e-10
#: Largest accepted relative residual ||P x - theta x|| / (||P||_F ||x||) of the dominant Ritz pair.
_RITZ_TOL = 1e-12


def _ritz_certified(
    Pc: np.ndarray, Zt: np.ndarray, Ut: np.ndarray, svt: np.ndarray, p_norm: float, log_z: float, j: int
) -> float | None:
    """Return ln |θ| of the dominant Ritz value on the range of Z = P^(2^j), if certified, else None."""
    m = Pc.shape[0]
    rank = int(np.count_nonzero(svt > _RANK_TOL * svt[0]))
    if rank >= _SUBSPACE_DIM:
        return None
    Q = Ut[:, :rank]
    PQ = Pc @ Q
    theta, Y = np.linalg.eig(Q.conj().T @ PQ)
    i = int(np.argmax(np.abs(theta)))
    y = Y[:, i]
    residual = np.linalg.norm(PQ @ y - theta[i] * (Q @ y)) / (p_norm * np.linalg.norm(y))
    if not residual <= _RITZ_TOL:
        return None
    outside = np.linalg.norm(Zt - Q @ (Q.conj().T @ Zt)) / np.linalg.norm(Zt)
    # every eigenvalue mu outside span(Q): |mu|^(2^j) <= m * outside * maxabs(P^(2^j))
    bound = (np.log(outside + _RANK_TOL) + log_z + np.log(m)) / 2.0**j
    value = np.log(np.abs(theta[i]))
    return value if value > bound else None


def _squaring_ritz(P: np.ndarray, out: np.ndarray, squarings: np.ndarray | None) -> None:
    """Fill ``out`` (NaN: not certified) by repeated squaring + Rayleigh–Ritz (see :func:`dominant_log_modulus`)."""
    C, m, _ = P.shape
    omega = np.random.default_rng(20240528).standard_normal((m, _SUBSPACE_DIM))
    p_norm = np.linalg.norm(P, axis=(1, 2))
    Z = P.copy()
    log_z = np.zeros(C)  # ln maxabs(P^(2^j)) after j squarings
    todo = np.arange(C)
    for j in range(1, _MAX_SQUARINGS + 1):
        Z = Z @ Z
        zs = np.abs(Z).max(axis=(1, 2))
        if not np.all(np.isfinite(zs)) or np.any(zs == 0):
            break  # nilpotent-like or overflow: let eigvals decide
        Z /= zs[:, None, None]
        log_z[todo] = 2 * log_z[todo] + np.log(zs)
        if j < 2:
            continue
        U, sv, _ = np.linalg.svd(Z @ omega, full_matrices=False)
        done = np.zeros(todo.size, dtype=bool)
        for t, cand in enumerate(todo):
            value = _ritz_certified(P[cand], Z[t], U[t], sv[t], p_norm[cand], log_z[cand], j)
            if value is not None:
                out[cand] = value
                done[t] = True
                if squarings is not None:
                    squarings[cand] = j
        if np.any(done):
            keep = ~done
            todo, Z = todo[keep], Z[keep]
        if not todo.size:
            break


def dominant_log_modulus(P: np.ndarray, squarings: np.ndarray | None = None) -> np.ndarray:
    r""":math:`\ln \rho(P)` for a stack ``P`` (C, m, m) with max-abs entries near 1.

    Repeated squaring + Rayleigh–Ritz with a certificate (see the module notes);
    candidates without a certificate fall back to ``numpy.linalg.eigvals`` (marked -1 in
    ``squarings``, if given: an int array (C,) receiving the squarings each one needed).

    Parameters
    ----------
    P : numpy.ndarray, shape (C, m, m)
        Products with max-abs entries near 1.
    squarings : numpy.ndarray of int, shape (C,), optional
        Receives the squarings each candidate needed (-1: eigvals fallback).
    """
    C, m, _ = P.shape
    out = np.full(C, np.nan)
    if squarings is not None:
        squarings[:] = -1
    if m >= _SUBSPACE_FROM:
        _squaring_ritz(P, out, squarings)
    rest = np.flatnonzero(np.isnan(out))
    if rest.size:
        rho = np.abs(np.linalg.eigvals(P[rest])).max(axis=1)
        if np.any(~(rho > 0)) or not np.all(np.isfinite(rho)):
            raise PinEnvError(
                "the spectral radius of the transition matrix could not be resolved "
                "in double precision (product numerically nilpotent or non-finite)"
            )
        out[rest] = np.log(rho)
    return out


def product_log_rho(F: np.ndarray, log_acc: np.ndarray) -> np.ndarray:
    """Compute ln ρ(F_p ... F_1) + log_acc for normalised factors F (C, p, m, m).

    Parameters
    ----------
    F : numpy.ndarray, shape (C, p, m, m)
        The factors of the products (or their product, as documented).
    log_acc : numpy.ndarray, shape (C,)
        Logarithms of the scales taken out so far.
    """
    p = F.shape[1]
    P = F[:, 0]
    for k in range(1, p):
        P = F[:, k] @ P
        scale = np.abs(P).max(axis=(1, 2))
        if np.any(~(scale > 0)) or not np.all(np.isfinite(scale)):
            raise PinEnvError(
                "the transition matrix product lost all precision "
                "(zero or non-finite); the inputs are too extreme for double precision"
            )
        P /= scale[:, None, None]
        log_acc = log_acc + np.log(scale)
    return log_acc + dominant_log_modulus(P)


def normalised_factors(F: np.ndarray, log_acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Scale every factor F[c, k] to max-abs entry 1, adding the logs of the scales to log_acc (C,).

    Parameters
    ----------
    F : numpy.ndarray, shape (C, p, m, m)
        The factors :math:`e^{\tau_k G_k - s_k}` of each candidate, scaled in place.
    log_acc : numpy.ndarray, shape (C,)
        The running ln of everything divided out; the factor scales are added to it.
    """
    factor_scale = np.abs(F).max(axis=(2, 3))
    if np.any(~(factor_scale > 0)) or not np.all(np.isfinite(factor_scale)):
        raise PinEnvError(
            "a transition matrix factor lost all precision "
            "(zero or non-finite); the inputs are too extreme for double precision"
        )
    F /= factor_scale[:, :, None, None]
    return F, log_acc + np.log(factor_scale).sum(axis=1)


def log_rho_products(G: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Compute ln ρ(e^{τ_p G_p} ... e^{τ_1 G_1}) for a batch of generator sequences.

    Parameters
    ----------
    G : ndarray, shape (C, p, m, m), real or complex
    taus : ndarray, shape (p,)

    Returns
    -------
    ndarray, shape (C,)
    """
    C, p, m, _ = G.shape
    near = near_identity(G, taus)
    if np.any(near):  # R close to I: through R - I (small T)
        out = np.empty(C)
        out[near] = log_rho_near_identity(G[near], taus)
        if np.any(~near):
            out[~near] = log_rho_products(G[~near], taus)
        return out
    X = G * taus[None, :, None, None]
    diag = np.diagonal(X, axis1=2, axis2=3)
    radius = np.abs(X).sum(axis=3) - np.abs(diag)
    hi = (diag.real + radius).max(axis=2)  # (C, p): bounds of Re eig(τ_k G_k)
    lo = (diag.real - radius).min(axis=2)
    shift = diag.mean(axis=2)  # trace shift: smallest norm for expm
    wide = (hi - lo) > GERSHGORIN_SPAN
    if np.any(wide):
        eig = np.linalg.eigvals(X[wide])
        shift[wide] = eig.real.max(axis=1)
    idx = np.arange(m)
    norm_total = np.abs(X).sum(axis=2).max(axis=2).sum(axis=1)  # sum_k ||tau_k G_k||_1
    X[:, :, idx, idx] -= shift[:, :, None]
    F, log_acc = normalised_factors(scipy.linalg.expm(X), shift.real.sum(axis=1))
    out = product_log_rho(F, log_acc)
    redo = stiff(norm_total, out) & (np.maximum(hi, 0.0).sum(axis=1) <= STIFF_MAX_GROWTH)
    if np.any(redo):  # huge gain, slow dominant mode: R - I in that mode
        out[redo] = log_rho_near_identity(G[redo], taus)
    return out
