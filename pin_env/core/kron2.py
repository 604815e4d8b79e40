"""The n = 2 exponential by Cayley–Hamilton, for a Λ that does not commute with A.

It works over the commutative algebra of :math:`M = rL_k + W` (see the module notes of
:mod:`pin_env.core.speed`).
"""

from __future__ import annotations

import numpy as np

from pin_env.core.dominant import log_rho_products, normalised_factors, product_log_rho
from pin_env.core.generators import exponent_norm_bound, general_generators
from pin_env.core.near_identity import NEAR_IDENTITY_NORM, stiff
from pin_env.core.system import SwitchedSystem
from pin_env.core.taylor import scaling_squarings, taylor_thetas

__all__ = ["kron2_factor", "kron2_narrow", "kron2_plan", "log_rho_kron2"]

#: ... for segments whose Gershgorin width of Re eig(f_k T D_k) is at most this (else scipy's expm) ...
_KRON2_SPAN = 100.0

#: Taylor degrees K (with Paterson–Stockmeyer block q) of the n = 2 exponential; the cheapest is used.
_KRON2_DEGREES = ((12, 4), (18, 5), (24, 5), (30, 6))
_KRON2_THETAS = taylor_thetas(2.0**-53, 30)


def _poly_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Product of polynomials given by coefficient rows (C, a) and (C, b): (C, a + b - 1)."""
    out = np.zeros((p.shape[0], p.shape[1] + q.shape[1] - 1))
    for i in range(q.shape[1]):
        out[:, i : i + p.shape[1]] += p * q[:, i : i + 1]
    return out


def _poly_add(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    out = np.zeros((p.shape[0], max(p.shape[1], q.shape[1])))
    out[:, : p.shape[1]] += p
    out[:, : q.shape[1]] += q
    return out


def kron2_plan(norm: float) -> tuple[int, int, int]:
    """(Taylor degree, Paterson–Stockmeyer block, squarings) of least cost with ||X_s||_1 <= theta.

    Parameters
    ----------
    norm : float
        The 1-norm of the scaled exponent.
    """
    best = None
    for degree, block in _KRON2_DEGREES:
        squarings = scaling_squarings(norm, _KRON2_THETAS[degree])
        cost = (block - 1) + 2 * (degree // block) + 5 * squarings
        if best is None or cost < best[0]:
            best = (cost, degree, block, squarings)
    return best[1:]


def kron2_factor(A: np.ndarray, coupling: np.ndarray, M: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    r""":math:`e^{\tau D'}` with :math:`D' = A \otimes I_N - \Lambda \otimes M_c` (component-major), n = 2.

    The blocks :math:`A_{ab} I - \Lambda_{ab} M` all lie in the commutative algebra of
    polynomials in :math:`M`, so :math:`D'` is a 2 x 2 matrix over it and Cayley–Hamilton
    holds there: :math:`X^2 = t X - d` with :math:`t = \operatorname{tr}`,
    :math:`d = \det` (N x N, polynomials in M). With the trace shift μ, scaling
    :math:`X_s = (\tau D' - \mu)/2^s` and :math:`y = \tau M / 2^s`, the degree-K Taylor
    polynomial of :math:`e^{X_s}` is :math:`\alpha(y) + \beta(y) X_s` (α, β scalar
    polynomials from the recursion :math:`X_s^{j+1} = -b_j d + (a_j + b_j t) X_s`),
    evaluated by Paterson–Stockmeyer; then s squarings
    :math:`(f + gX_s)^2 = (f^2 - g^2 d) + (2fg + g^2 t) X_s`. Every product is N x N
    (5 per squaring against 8 for the 2N x 2N matrix; no 2N x 2N solve), K and s are
    chosen so that :math:`\|X_s\|_1 \le \theta_K` (truncation below :math:`2^{-53}`).

    Parameters
    ----------
    A, coupling : (2, 2)
    M : (C, N, N)
        :math:`r L_k + W` for each candidate.
    tau : float

    Returns
    -------
    (F, mu) : ((C, 2N, 2N), (C,))
        :math:`e^{\tau D' - \mu}` and the shifts: :math:`e^{\tau D'} = e^{\mu} F`.
    """
    C, N, _ = M.shape
    mu, Ap, norms = _shift_and_norms(A, coupling, M, tau)
    plans = [kron2_plan(float(v)) for v in norms]
    if len(set(plans)) > 1:  # each candidate gets its own plan: results independent of batching
        F = np.empty((C, 2 * N, 2 * N))
        for plan in set(plans):
            rows = np.array([i for i, q in enumerate(plans) if q == plan])
            F[rows] = kron2_factor(A, coupling, M[rows], tau)[0]
        return F, mu
    degree, block, squarings = plans[0]
    h = tau / 2.0**squarings
    y = h * M
    inv = _invariants(Ap, coupling)
    alpha, beta = _taylor_coefficients(inv, h, degree, C)
    powers = [np.broadcast_to(np.eye(N), (C, N, N)), y]
    for _ in range(2, block + 1):
        powers.append(powers[-1] @ y)
    f, g = _paterson_stockmeyer(alpha, powers, block), _paterson_stockmeyer(beta, powers, block)
    f, g = _square(f, g, y, powers[2], inv, h, squarings)
    return _assemble(f, g, y, h, Ap, coupling), mu


def _shift_and_norms(
    A: np.ndarray, coupling: np.ndarray, M: np.ndarray, tau: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(μ, A - (μ/τ) I, ||τ D' - μ||_1) per candidate: the trace shift and the norm the plan needs."""
    C, N, _ = M.shape
    eye2 = np.eye(2)
    diag_m = np.diagonal(M, axis1=1, axis2=2)  # (C, N)
    mu = tau * (np.trace(A) / 2.0 - np.trace(coupling) * diag_m.sum(axis=1) / (2.0 * N))
    Ap = A[None] - (mu / tau)[:, None, None] * eye2[None]  # A - (mu / tau) I, (C, 2, 2)
    # 1-norm of tau D' - mu: column (b, j) sums tau sum_a |A'_ab - Λ_ab M_jj| + |Λ_ab| sum_{i != j} |M_ij|
    off_col = np.abs(M).sum(axis=1) - np.abs(diag_m)
    col = np.zeros((C, 2, N))
    for b in range(2):
        for a in range(2):
            col[:, b] += np.abs(Ap[:, a, b][:, None] - coupling[a, b] * diag_m) + abs(coupling[a, b]) * off_col
    return mu, Ap, tau * col.max(axis=(1, 2))


def _invariants(Ap: np.ndarray, coupling: np.ndarray) -> dict[str, np.ndarray | float]:
    """Traces, determinants and the mixed term of A' and Λ (t and d of Cayley–Hamilton come from them)."""
    return {
        "tr_a": Ap[:, 0, 0] + Ap[:, 1, 1],
        "det_a": Ap[:, 0, 0] * Ap[:, 1, 1] - Ap[:, 0, 1] * Ap[:, 1, 0],
        "mixed": (
            Ap[:, 0, 0] * coupling[1, 1]
            + Ap[:, 1, 1] * coupling[0, 0]
            - Ap[:, 0, 1] * coupling[1, 0]
            - Ap[:, 1, 0] * coupling[0, 1]
        ),
        "tr_l": float(np.trace(coupling)),
        "det_l": float(np.linalg.det(coupling)),
    }


def _taylor_coefficients(inv: dict, h: float, degree: int, C: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient rows (in y) of α and β, the degree-K Taylor polynomial of :math:`e^{X_s}` = α + β X_s."""
    # t = h tr A' - tr Λ y, d = h^2 det A' - h mixed y + det Λ y^2 (coefficients in y)
    t_poly = np.stack([h * inv["tr_a"], np.full(C, -inv["tr_l"])], axis=1)
    d_poly = np.stack([h * h * inv["det_a"], -h * inv["mixed"], np.full(C, inv["det_l"])], axis=1)
    a_j, b_j = np.ones((C, 1)), np.zeros((C, 1))
    alpha, beta = a_j.copy(), b_j.copy()
    factorial = 1.0
    for j in range(1, degree + 1):
        a_j, b_j = -_poly_mul(b_j, d_poly), _poly_add(a_j, _poly_mul(b_j, t_poly))
        factorial *= j
        alpha, beta = _poly_add(alpha, a_j / factorial), _poly_add(beta, b_j / factorial)
    return alpha, beta


def _paterson_stockmeyer(coef: np.ndarray, powers: list[np.ndarray], block: int) -> np.ndarray:
    """Evaluate the polynomial with coefficient rows ``coef`` (C, K + 1) at y; ``powers`` = [I, y, ..., y^q]."""
    C, N, _ = powers[1].shape
    top = (coef.shape[1] - 1) // block

    def chunk(b: int) -> np.ndarray:
        out = np.zeros((C, N, N))
        for i in range(block):
            k = b * block + i
            if k < coef.shape[1]:
                out += coef[:, k, None, None] * powers[i]
        return out

    result = chunk(top)
    for b in range(top - 1, -1, -1):
        result = result @ powers[block]
        result += chunk(b)
    return result


def _square(
    f: np.ndarray, g: np.ndarray, y: np.ndarray, y2: np.ndarray, inv: dict, h: float, squarings: int
) -> tuple[np.ndarray, np.ndarray]:
    """Square s times, :math:`(f + gX_s)^2 = (f^2 - g^2 d) + (2fg + g^2 t) X_s`, N x N products only."""
    c_g2 = (h * h * inv["det_a"])[:, None, None]
    c_g2y = (h * inv["mixed"])[:, None, None]
    t_g2 = (h * inv["tr_a"])[:, None, None]
    det_l, tr_l = inv["det_l"], inv["tr_l"]
    for _ in range(squarings):
        g2 = g @ g
        g2y = g2 @ y
        fg = f @ g
        f = f @ f
        f -= c_g2 * g2
        f += c_g2y * g2y
        f -= det_l * (g2 @ y2)
        g = 2.0 * fg
        g += t_g2 * g2
        g -= tr_l * g2y
    return f, g


def _assemble(
    f: np.ndarray, g: np.ndarray, y: np.ndarray, h: float, Ap: np.ndarray, coupling: np.ndarray
) -> np.ndarray:
    """Form the 2N x 2N matrix f + g X_s, block by block (component-major)."""
    C, N, _ = f.shape
    gy = g @ y
    F = np.empty((C, 2 * N, 2 * N))
    for a in range(2):
        for b in range(2):
            blockval = (h * Ap[:, a, b])[:, None, None] * g - coupling[a, b] * gy
            if a == b:
                blockval += f
            F[:, a * N : (a + 1) * N, b * N : (b + 1) * N] = blockval
    return F


def kron2_narrow(A: np.ndarray, coupling: np.ndarray, M: np.ndarray, tau: float) -> np.ndarray:
    r"""Per candidate (C,): Gershgorin width of Re eig(tau D') at most :data:`_KRON2_SPAN`.

    The representation f + g X cancels in the fast-decaying directions; its relative error
    grows with the dynamic range of the exponential (measured: about 1e-12 in b up to a
    width of 300, 3e-11 at 600), so wider segments use ``scipy.linalg.expm``.

    Parameters
    ----------
    A : numpy.ndarray, shape (n, n)
        The agent dynamics A.
    coupling : numpy.ndarray, shape (n, n)
        The inner coupling Λ.
    M : numpy.ndarray, shape (C, N, N)
        :math:`r L_k + W` for each candidate.
    tau : float
        The segment duration :math:`\tau_k`.
    """
    diag_m = np.diagonal(M, axis1=1, axis2=2)
    off_row = np.abs(M).sum(axis=2) - np.abs(diag_m)
    width_hi, width_lo = -np.inf, np.inf
    for a in range(2):
        centre = A[a, a] - coupling[a, a] * diag_m
        radius = sum(np.abs(A[a, b] - coupling[a, b] * diag_m) for b in range(2) if b != a)
        radius = radius + sum(abs(coupling[a, b]) for b in range(2)) * off_row
        width_hi = np.maximum(width_hi, (centre + radius).max(axis=1))
        width_lo = np.minimum(width_lo, (centre - radius).min(axis=1))
    return tau * (width_hi - width_lo) <= _KRON2_SPAN


def log_rho_kron2(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> np.ndarray:
    r"""Compute ln ρ(R) for n = 2 by :func:`kron2_factor` (component-major: the same spectrum as R).

    Candidates with a segment wider than :data:`_KRON2_SPAN` use ``scipy.linalg.expm`` instead.

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        W diagonals; n = 2 and Λ not commuting with A.
    taus : numpy.ndarray, shape (p,)
        Segment durations :math:`\tau_k = f_k T`.
    """
    C, N = w.shape
    idx = np.arange(N)
    Ms = []
    narrow = np.ones(C, dtype=bool)
    for L, tau in zip(system.laplacians, taus, strict=True):
        M = np.broadcast_to(system.r * L, (C, N, N)).copy()
        M[:, idx, idx] += w
        narrow &= kron2_narrow(system.A, system.coupling, M, tau)
        Ms.append(M)
    bound = exponent_norm_bound(system, w, taus)
    narrow &= bound > NEAR_IDENTITY_NORM
    out = np.empty(C)
    if not np.all(narrow):
        out[~narrow] = log_rho_products(general_generators(system, w[~narrow]), taus)
    if np.any(narrow):
        factors = []
        log_acc = np.zeros(int(narrow.sum()))
        for M, tau in zip(Ms, taus, strict=True):
            F, mu = kron2_factor(system.A, system.coupling, M[narrow], tau)
            factors.append(F)
            log_acc += mu
        F, log_acc = normalised_factors(np.stack(factors, axis=1), log_acc)
        out[narrow] = product_log_rho(F, log_acc)
        redo = narrow & stiff(bound, out)
        if np.any(redo):
            out[redo] = log_rho_products(general_generators(system, w[redo]), taus)
    return out
