"""Single-node candidates of the N x N problem by rank-13 updates.

One shared Padé evaluation per segment and rank-13 (Woodbury) updates per candidate.
"""

from __future__ import annotations

import math

import numpy as np

from pin_env.core.dominant import GERSHGORIN_SPAN, log_rho_products, normalised_factors, product_log_rho
from pin_env.core.generators import exponent_norm_bound, reduced_generators
from pin_env.core.near_identity import NEAR_IDENTITY_NORM, stiff
from pin_env.core.system import SwitchedSystem
from pin_env.core.taylor import scaling_squarings

__all__ = ["PADE13_THETA", "log_rho_reduced_rank1", "rank1_factors", "single_node_candidates"]

#: Padé degree 13 and its 1-norm bound (Higham, SIAM J. Matrix Anal. Appl. 26 (2005) 1179, Table 2.3).
PADE13_THETA = 5.371920351148152
_PADE13 = np.array(
    [
        math.factorial(26 - j) * math.factorial(13) / (math.factorial(26) * math.factorial(j) * math.factorial(13 - j))
        for j in range(14)
    ]
)


def _hankel_core(phi: np.ndarray, g: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    r"""Γ (C, 13, 13) with φ(B - α e e^T) - φ(B) = K_c Γ K_r^T (see :func:`rank1_factors`).

    :math:`\gamma_k = -\alpha \sum_{n + k + 1 \le 13} \varphi_{n+k+1} g_n` and
    :math:`\Gamma_{jl} = \gamma_{j+l}` (zero for j + l >= 13).
    """
    D = g.shape[1]
    n, k = np.meshgrid(np.arange(D), np.arange(D), indexing="ij")
    phi_table = np.where(n + k + 1 <= D, phi[np.minimum(n + k + 1, D)], 0.0)  # (n, k)
    gamma = -alpha[:, None] * (g[:, None, :] @ phi_table)[:, 0]  # one product per candidate: the same bits in any batch
    index = n + k  # reused as (row j, column l) of Γ
    return np.where((index < D)[None], gamma[:, np.minimum(index, D - 1)], 0.0)


def rank1_factors(X0: np.ndarray, nodes: np.ndarray, alphas: np.ndarray, squarings: int) -> np.ndarray:
    r""":math:`r_{13}(B_c)^{2^s}` for :math:`B_c = B - \alpha_c e_{i_c} e_{i_c}^T`, :math:`B = X_0 / 2^s`.

    Every candidate differs from the shared base B by one diagonal entry, so for any
    polynomial φ of degree D = 13 (the Padé numerator p and denominator q), with the
    resolvent :math:`(zI - B_c)^{-1}` from Sherman–Morrison,

    .. math::

        \varphi(B_c) - \varphi(B) = K_c \Gamma K_r^T, \quad
        K_c = [e, Be, \dots, B^{12} e], \; K_r = [e, B^T e, \dots, (B^T)^{12} e],
        \; \Gamma_{jl} = \gamma_{j+l},
        \; \gamma_k = -\alpha \sum_{d > k} \varphi_d\, g_{d-k-1},

    where :math:`\sum_n g_n z^{-n} = 1/(1 + \alpha\, e^T (zI - B)^{-1} e)`, from the
    moments :math:`e^T B^k e`. The Padé approximant :math:`q(B_c)^{-1} p(B_c)` follows from
    the shared :math:`q(B)^{-1}`, :math:`q(B)^{-1} p(B)` by Woodbury's identity with a
    13 x 13 capacitance matrix: O(N^2) per candidate instead of a Padé evaluation, then the
    s squarings. The same rational function as scipy's degree-13 Padé, evaluated differently.

    Parameters
    ----------
    X0 : (N, N)
        The shifted, unscaled base :math:`\tau G_0 - \mu I`.
    nodes : numpy.ndarray of int, shape (C,)
        Pinned node of each candidate.
    alphas : numpy.ndarray, shape (C,)
        :math:`\lambda \tau w` of each candidate (before scaling).
    squarings : int
        s, the same for all of them (:math:`\|B_c\|_1 \le \theta_{13}`).
    """
    N = X0.shape[0]
    D = 13
    B = X0 / 2.0**squarings
    alpha = alphas / 2.0**squarings
    powers = [np.eye(N, dtype=B.dtype), B]
    for _ in range(2, D + 1):
        powers.append(powers[-1] @ B)
    P = np.stack(powers)  # (14, N, N)
    signs = (-1.0) ** np.arange(D + 1)
    p0 = np.tensordot(_PADE13, P, axes=1)
    q0 = np.tensordot(_PADE13 * signs, P, axes=1)
    q_inv = np.linalg.inv(q0)
    R0 = q_inv @ p0
    S = q_inv @ P[:D]  # q0^-1 B^j, j < 13
    T = P[:D] @ R0  # B^j R0
    Kc = P[:D][:, :, nodes].transpose(2, 1, 0)  # (C, N, 13): columns B^j e_i
    Kr = P[:D][:, nodes, :].transpose(1, 2, 0)  # (C, N, 13): rows e_i^T B^j (as columns)
    Sc = S[:, :, nodes].transpose(2, 1, 0)  # (C, N, 13): q0^-1 B^j e_i
    KrR0 = T[:, nodes, :].transpose(1, 0, 2)  # (C, 13, N): e_i^T B^j R0
    mu = Kc[np.arange(nodes.size), nodes, :]  # (C, 13): e_i^T B^k e_i
    g = np.zeros((nodes.size, D), dtype=np.result_type(mu, alpha))
    g[:, 0] = 1.0
    for n in range(1, D):
        g[:, n] = -alpha * np.einsum("ck,ck->c", mu[:, :n], g[:, n - 1 :: -1][:, :n])
    gamma_p = _hankel_core(_PADE13, g, alpha)
    gamma_q = _hankel_core(_PADE13 * signs, g, alpha)
    Z = np.swapaxes(Kr, 1, 2) @ Sc  # (C, 13, 13): K_r^T q0^-1 K_c
    W = np.eye(D)[None] + Z @ gamma_q
    Y = Sc @ gamma_q  # (C, N, 13)
    left = Sc @ gamma_p - Y @ np.linalg.solve(W, Z @ gamma_p)
    # R = R0 + left K_r^T - Y W^-1 K_r^T R0, as one product of (C, N, 26) and (C, 26, N)
    outer = np.concatenate([left, -Y], axis=2) @ np.concatenate(
        [np.swapaxes(Kr, 1, 2), np.linalg.solve(W, KrR0)], axis=1
    )
    outer += R0
    R, spare = outer, np.empty_like(outer)
    for _ in range(squarings):
        np.matmul(R, R, out=spare)
        R, spare = spare, R
    return R


def single_node_candidates(w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(node, gain) of each row of ``w`` if every row has at most one nonzero, else None.

    Parameters
    ----------
    w : numpy.ndarray, shape (C, N)
        Rows with at most one nonzero entry (else the answer is None).
    """
    nonzero = np.count_nonzero(w, axis=1)
    if np.any(nonzero > 1):
        return None
    nodes = np.where(nonzero == 1, np.argmax(w != 0, axis=1), 0)
    return nodes, w[np.arange(w.shape[0]), nodes]


def log_rho_reduced_rank1(
    system: SwitchedSystem, w: np.ndarray, taus: np.ndarray, lam: complex, nodes: np.ndarray, gains: np.ndarray
) -> np.ndarray:
    r"""Compute ln ρ(Q) of the N x N problem :math:`Q = \prod_k e^{-\lambda \tau_k (r L_k + W)}` for single-node W.

    Per segment one shared Padé evaluation and :func:`rank1_factors` per candidate;
    candidates whose segment is "wide" (Gershgorin) use the plain batch instead.

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        Single-node W diagonals (one nonzero a row, at ``nodes``).
    taus : numpy.ndarray, shape (p,)
        Segment durations :math:`\tau_k = f_k T`.
    lam : complex or None
        The eigenvalue λ of Λ of the reduced problem (None: the full D_k).
    nodes : sequence of int, optional
        Candidate nodes (default: all).
    gains : float or sequence of float
        The gain grid.
    """
    C, N = w.shape
    factors = np.empty((C, len(taus), N, N), dtype=np.result_type(float, lam))
    log_acc = np.zeros(C)
    plain = np.zeros(C, dtype=bool)
    for k, (L, tau) in enumerate(zip(system.laplacians, taus, strict=True)):
        X0 = -lam * tau * system.r * L
        mu = X0.diagonal().mean()
        X0 = X0 - mu * np.eye(N)
        alphas = lam * tau * gains
        # Gershgorin interval of Re eig(X_c) with X_c = X0 - alpha E_ii, per candidate
        diag = X0.diagonal()
        radius = np.abs(X0).sum(axis=1) - np.abs(diag)
        hi_rows, lo_rows = diag.real + radius, diag.real - radius
        order_hi, order_lo = np.sort(hi_rows)[::-1], np.sort(lo_rows)
        rest_hi = np.where(hi_rows[nodes] == order_hi[0], order_hi[1] if N > 1 else -np.inf, order_hi[0])
        rest_lo = np.where(lo_rows[nodes] == order_lo[0], order_lo[1] if N > 1 else np.inf, order_lo[0])
        hi = np.maximum(rest_hi, hi_rows[nodes] - alphas.real)
        lo = np.minimum(rest_lo, lo_rows[nodes] - alphas.real)
        plain |= (hi - lo) > GERSHGORIN_SPAN
        if k == 0:
            bound = exponent_norm_bound(system, w, taus, lam)
            plain |= bound <= NEAR_IDENTITY_NORM
        norm0 = np.abs(X0).sum(axis=0).max()
        norms = norm0 + np.abs(alphas)
        plans = scaling_squarings(norms, PADE13_THETA)
        for s in np.unique(plans[~plain]):  # a wide segment's e^X may not fit a float: the plain batch's
            rows = np.flatnonzero((plans == s) & ~plain)
            factors[rows, k] = rank1_factors(X0, nodes[rows], alphas[rows], int(s))
        log_acc += mu.real
    out = np.empty(C)
    ok = ~plain
    if np.any(ok):
        F, acc = normalised_factors(factors[ok], log_acc[ok])
        out[ok] = product_log_rho(F, acc)
        plain |= ok & stiff(bound, out)  # recomputed below (R - I where that is accurate)
    if np.any(plain):
        out[plain] = log_rho_products(reduced_generators(system, w[plain], lam), taus)
    return out
