"""Exact synchronization speed of a periodically switched system (Theorem 1).

For a pinning :math:`W` the error dynamics hold the segment matrix

.. math::

    D_k = I_N \\otimes A - (r L_k + W) \\otimes \\Lambda \\qquad (Nn \\times Nn)

for the time :math:`\\tau_k = f_k T` in every period :math:`T`. The one-period
transition (monodromy) matrix is the *ordered product*

.. math::

    R = e^{\\tau_p D_p} \\cdots e^{\\tau_2 D_2} e^{\\tau_1 D_1}

(the paper's eq. (3) writes it as an integral; it is this product). The system
synchronizes iff :math:`\\rho(R) < 1` (Theorem 1) and its synchronization speed is

.. math::

    b = \\ln \\rho(R) / T ,

smaller (more negative) being faster.

Numerics
--------
:math:`\\rho(R)` under- or overflows double precision long before :math:`b` stops
being well defined (``b*T = -2000`` is a fine answer, ``exp(-2000)`` is not a
double). Every factor is therefore shifted by a scalar :math:`s_k`,
:math:`F_k = e^{\\tau_k (D_k - s_k I)}`, scaled to max-abs entry 1 (factor
:math:`c_k`), the product is renormalised after every multiplication (factors
:math:`d_j`), and

.. math::

    \\ln \\rho(R) = \\sum_k \\tau_k \\operatorname{Re} s_k + \\sum_k \\ln c_k + \\sum_j \\ln d_j
    + \\ln \\rho(\\textstyle\\prod_k F_k / (c\\,d)),

which is exact because scalar shifts commute with everything. :math:`s_k` is the mean
of the diagonal of :math:`D_k` (Higham's trace shift: it lowers the norm the scaling and
squaring of ``scipy.linalg.expm`` sees, so it needs fewer squarings) when the Gershgorin
interval of the real parts of the eigenvalues of :math:`\\tau_k D_k` is narrow
(width <= 600, so no mode of :math:`F_k` under- or overflows), and
:math:`\\max \\operatorname{Re} \\lambda(D_k)` otherwise. No eigendecomposition of
:math:`D_k` is reused across periods: the :math:`D_k` are often nearly defective and
that shortcut is badly wrong.

Small periods: when :math:`\\sum_k \\|f_k T D_k\\|_1 \\le 1` the product is close to the
identity and forming it would cost about :math:`10^{-16}/T` of relative accuracy in b;
such candidates go through :func:`pin_env.core.near_identity.log_rho_near_identity`
(:math:`R - I` formed directly, ``log1p`` of its eigenvalues), which keeps b accurate
to about 1e-14 relative down to :data:`~pin_env.checks.MIN_PERIOD` and tends to the average system's
:math:`\\bar b` as :math:`T \\to 0`. Periods below :data:`~pin_env.checks.MIN_PERIOD` are refused.

The dominant eigenvalue of the (renormalised) product :math:`P` is found by repeated
squaring, :math:`Z = P^{2^j}` (renormalised), until :math:`Z` has numerical rank below
8; a Rayleigh–Ritz step with :math:`P` itself on the range of :math:`Z` then gives the
eigenvalue of largest modulus, accepted only with a certificate (relative residual of
the Ritz pair below 1e-12 and every eigenvalue outside the subspace provably smaller,
from :math:`\\|Z - QQ^T Z\\|` and the growth of :math:`\\|P^{2^j}\\|`). Products that
fail the certificate (clusters of more than 7 eigenvalues of equal modulus, tiny gaps)
fall back to ``numpy.linalg.eigvals``. This is 2–4x cheaper than ``eigvals`` for
N n >= 64 and agrees with it to about 1e-13 in :math:`\\ln\\rho`.

Reductions to N x N
-------------------
Proposition 1 fast path: when :math:`\\Lambda = c I` (the paper's case is c = 1),

.. math::

    e^{\\tau D_k} = e^{-c\\tau (r L_k + W)} \\otimes e^{\\tau A}, \\quad
    b = \\ln \\rho(Q)/T + \\max \\operatorname{Re} \\lambda(A), \\quad
    Q = \\prod_k e^{-c f_k T (r L_k + W)},

computed on N x N matrices instead of Nn x Nn. :math:`A` shifts every b by the same
amount (the paper's proof writes this as a product and a scaling; it is an additive
shift), so it never changes the ranking.

More generally, when :math:`A\\Lambda = \\Lambda A` and both are diagonalised by one
well-conditioned :math:`V` (:math:`V^{-1} A V = \\operatorname{diag}(a_j)`,
:math:`V^{-1} \\Lambda V = \\operatorname{diag}(\\lambda_j)`), :math:`D_k` is similar to
the direct sum of the N x N matrices :math:`a_j I - \\lambda_j (r L_k + W)`, and

.. math::

    \\ln\\rho(R) = \\max_j \\bigl[T \\operatorname{Re} a_j
    + \\ln\\rho\\bigl(\\textstyle\\prod_k e^{-\\lambda_j \\tau_k (r L_k + W)}\\bigr)\\bigr],

one (possibly complex) N x N problem per distinct :math:`\\lambda_j` (a conjugate pair
counts once). This is used when the commutator is below 1e-14 relative and
:math:`\\operatorname{cond}(V) \\le 10^3`. Otherwise, if one unitary Schur basis
triangularises both A and Λ (commuting but nearly defective, or both triangular), the
same formula holds with the diagonals of the triangular forms (D_k is then block
triangular and the spectrum of R is the union of the diagonal blocks'); this is exact and
keeps full accuracy for strongly non-normal, nearly defective Λ at large r T, where the
full product's nearly coalescing eigenvalues would not. Otherwise the full Nn x Nn
product is used, of the balanced system (:func:`balanced_system`: an exact diagonal
similarity on the n-dimensional factor that removes most of a strongly non-normal Λ's
non-normality).

For n = 2 and a Λ that does not commute with A the product stays 2N x 2N, but each
factor :math:`e^{\\tau D_k}` is computed from N x N products only: in component-major
order every block :math:`A_{ab} I - \\Lambda_{ab} M` of :math:`D_k` is a polynomial in
:math:`M = rL_k + W`, so :math:`D_k` is a 2 x 2 matrix over a commutative algebra and
:math:`e^{X} = f(M) + g(M) X` (Cayley–Hamilton there); f and g come from a Taylor
polynomial (Paterson–Stockmeyer) and scaling and squaring in that representation (see
``_kron2_factor``). It agrees with ``scipy.linalg.expm`` to about 1e-12 in b; segments
with a Gershgorin width of :math:`\\operatorname{Re}\\lambda(\\tau_k D_k)` above 100,
where the representation cancels badly, use ``scipy.linalg.expm``.

Parallelism
-----------
Candidates are independent: large batches are split into chunks computed by worker
processes of :mod:`pin_env.core.parallel` (fresh interpreters, one BLAS thread each,
kept alive for later calls; safe in daemonic hosts, across fork, on Ctrl-C; see there).
``n_jobs=None`` (the default) picks serial for small batches (estimated single-core work
below :data:`pin_env.core.parallel.PARALLEL_MIN_SECONDS`, or below
:data:`pin_env.core.parallel.COLD_START_SECONDS` while no worker runs) and every available
core above; ``n_jobs=1`` is always serial, ``n_jobs=k`` uses k processes. The result does
not depend on ``n_jobs`` (each candidate is computed by the same code, independently).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from pin_env.checks import check_period, short_repr
from pin_env.core import batched
from pin_env.core.near_identity import (
    NEAR_IDENTITY_NORM,
    STIFF_MAX_GROWTH,
    log_rho_near_identity,
    near_identity,
    stiff,
)
from pin_env.core.parallel import map_tasks, resolve_n_jobs
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "log_spectral_radius",
    "monodromy",
    "segment_matrices",
    "spectral_radius",
    "sync_speed",
    "sync_speeds",
]

#: The trace shift is used when tau * (Gershgorin width of the real parts) is at most this.
_GERSHGORIN_SPAN = 600.0
#: Largest |entry| of f_k T D_k for which b is computed (double precision's working range).
MAX_EXPONENT_ENTRY = 1e15
#: Bytes of segment matrices built at once; larger candidate batches are processed in chunks.
_CHUNK_BYTES = 64 * 2**20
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
#: N x N problems with single-node candidates: one shared Padé per segment + rank-13 updates ...
USE_RANK1 = True
#: ... in chunks of this many bytes.
_RANK1_CHUNK_BYTES = 256 * 2**20
#: Small systems: the batched kernels of pin_env.core.batched (see _log_rho_serial).
USE_BATCHED = True
#: n = 2 with a Λ that does not commute with A: exponentials by Cayley–Hamilton on N x N blocks ...
USE_KRON2 = True
#: ... for segments whose Gershgorin width of Re eig(f_k T D_k) is at most this (else scipy's expm) ...
_KRON2_SPAN = 100.0
#: ... and N at least this (measured crossover: below it the fixed costs dominate).
_KRON2_FROM = 32
#: Commuting split: largest relative commutator ||A Λ - Λ A|| / (||A|| ||Λ||) and cond(V).
_COMMUTATOR_TOL = batched.COMMUTATOR_TOL
_SPLIT_MAX_COND = 1e3
#: Rough single-core rate (flop/s) of the dense kernels and overhead per exponential (s), for that estimate only.
_FLOP_RATE = 3e10
_EXPM_OVERHEAD = 2e-4

_controller = None


def _blas_one_thread():
    """Context manager limiting BLAS to one thread (cached threadpoolctl controller)."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


def _gain_matrix(system: SwitchedSystem, gains: object) -> np.ndarray:
    """Normalise pinnings to an array of W diagonals, shape (C, N)."""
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


def segment_matrices(system: SwitchedSystem, pinning: Pinning | None = None) -> np.ndarray:
    """The segment matrices :math:`D_k = I_N \\otimes A - (r L_k + W) \\otimes \\Lambda`.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning, optional
        The pinned nodes and gains (default: none).

    Returns
    -------
    numpy.ndarray, shape (p, N n, N n)
        Agent-major ordering: rows ``i*n:(i+1)*n`` belong to agent *i*.

    Examples
    --------
    >>> sys = SwitchedSystem.from_adjacency([[[0, 1], [0, 0]]], A=[[0.0]], coupling=[[1.0]])
    >>> segment_matrices(sys, Pinning.single(1, 2.0))[0]
    array([[-1.,  1.],
           [ 0., -2.]])
    """
    w = _gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return _general_generators(system, w)[0]


def _general_generators(system: SwitchedSystem, w: np.ndarray) -> np.ndarray:
    """Generators D for candidates ``w`` (C, N): shape (C, p, Nn, Nn)."""
    N, n, p = system.num_nodes, system.state_dim, system.num_topologies
    eye_n = np.eye(N)
    base = np.stack([np.kron(eye_n, system.A) - system.r * np.kron(L, system.coupling) for L in system.laplacians])
    D = np.broadcast_to(base, (w.shape[0], p, N * n, N * n)).copy()
    D6 = D.reshape(w.shape[0], p, N, n, N, n)
    idx = np.arange(N)
    # advanced indices around a slice move to the front: shape (N, C, p, n, n)
    D6[:, :, idx, :, idx, :] -= w.T[:, :, None, None, None] * system.coupling
    return D


def _reduced_generators(system: SwitchedSystem, w: np.ndarray, c: complex) -> np.ndarray:
    """Reduced generators :math:`-c(r L_k + W)` (c real or complex), shape (C, p, N, N)."""
    M = -c * system.r * system.laplacians
    G = np.broadcast_to(M, (w.shape[0],) + M.shape).copy()
    idx = np.arange(system.num_nodes)
    G[:, :, idx, idx] -= c * w[:, None, :]
    return G


def _commuting_split(A: np.ndarray, coupling: np.ndarray) -> list[tuple[complex, float]] | None:
    """Groups :math:`(\\lambda, \\max \\operatorname{Re} a)` of the split, or None if it does not apply.

    :math:`\\Lambda = cI` gives ``[(c, max Re eig(A))]`` exactly. Otherwise A and Λ must
    commute (relative commutator <= 1e-14) and be diagonalised by one V with
    cond(V) <= 1e3 (checked on the residuals). One entry per distinct λ, conjugate
    pairs once (they give conjugate products of equal spectral radius).
    """
    n = A.shape[0]
    c = coupling[0, 0]
    if np.array_equal(coupling, c * np.eye(n)):
        return [(float(c), float(np.linalg.eigvals(A).real.max()))]
    a_max, c_max = np.abs(A).max(), np.abs(coupling).max()
    if a_max == 0 or c_max == 0:
        return _triangular_split(A, coupling)
    As, Cs = A / a_max, coupling / c_max  # the relative commutator is scale-free; no overflow in the norms
    if np.linalg.norm(As @ Cs - Cs @ As) > _COMMUTATOR_TOL * np.linalg.norm(As) * np.linalg.norm(Cs):
        return _triangular_split(A, coupling)
    # a generic combination has the common eigenvectors (if both are diagonalisable)
    _, V = np.linalg.eig(coupling + (np.sqrt(2.0) - 1.0) * A)
    if not np.all(np.isfinite(V)) or np.linalg.cond(V) > _SPLIT_MAX_COND:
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
    """The split of :func:`_commuting_split` from one unitary Schur basis that triangularises both A and Λ.

    Then :math:`D_k` is block upper triangular (component-major) with diagonal blocks
    :math:`a_{jj} I - \\lambda_{jj}(rL_k + W)`, and the spectrum of R is the union of the
    diagonal blocks' spectra: exact, and well-conditioned even where Λ is nearly defective
    (its eigenvectors, which :func:`_commuting_split` would use, are not). Tried with the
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
        if np.abs(lam_t[lower]).max(initial=0.0) <= _COMMUTATOR_TOL * norm_l and np.abs(a_t[lower]).max(
            initial=0.0
        ) <= _COMMUTATOR_TOL * max(norm_a, 1e-300):
            return _split_groups(np.diag(lam_t), np.diag(a_t))
    return None


def _dominant_log_modulus(P: np.ndarray, squarings: np.ndarray | None = None) -> np.ndarray:
    """:math:`\\ln \\rho(P)` for a stack ``P`` (C, m, m) with max-abs entries near 1.

    Repeated squaring + Rayleigh–Ritz with a certificate (see the module notes);
    candidates without a certificate fall back to ``numpy.linalg.eigvals`` (marked -1 in
    ``squarings``, if given: an int array (C,) receiving the squarings each one needed).
    """
    C, m, _ = P.shape
    out = np.full(C, np.nan)
    if squarings is not None:
        squarings[:] = -1
    k = _SUBSPACE_DIM
    if m >= _SUBSPACE_FROM:
        omega = np.random.default_rng(20240528).standard_normal((m, k))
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
            power = 2.0**j
            done = np.zeros(todo.size, dtype=bool)
            for t, cand in enumerate(todo):
                rank = int(np.count_nonzero(sv[t] > _RANK_TOL * sv[t, 0]))
                if rank >= k:
                    continue
                Q = U[t, :, :rank]
                PQ = P[cand] @ Q
                theta, Y = np.linalg.eig(Q.conj().T @ PQ)
                i = int(np.argmax(np.abs(theta)))
                y = Y[:, i]
                residual = np.linalg.norm(PQ @ y - theta[i] * (Q @ y)) / (p_norm[cand] * np.linalg.norm(y))
                if not residual <= _RITZ_TOL:
                    continue
                outside = np.linalg.norm(Z[t] - Q @ (Q.conj().T @ Z[t])) / np.linalg.norm(Z[t])
                # every eigenvalue mu outside span(Q): |mu|^(2^j) <= m * outside * maxabs(P^(2^j))
                bound = (np.log(outside + _RANK_TOL) + log_z[cand] + np.log(m)) / power
                if np.log(np.abs(theta[i])) > bound:
                    out[cand] = np.log(np.abs(theta[i]))
                    done[t] = True
                    if squarings is not None:
                        squarings[cand] = j
            if np.any(done):
                keep = ~done
                todo, Z = todo[keep], Z[keep]
            if not todo.size:
                break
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


def _product_log_rho(F: np.ndarray, log_acc: np.ndarray) -> np.ndarray:
    """ln ρ(F_p ... F_1) + log_acc for normalised factors F (C, p, m, m)."""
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
    return log_acc + _dominant_log_modulus(P)


def _normalised(F: np.ndarray, log_acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale every factor F[c, k] to max-abs entry 1, adding the logs of the scales to log_acc (C,)."""
    factor_scale = np.abs(F).max(axis=(2, 3))
    if np.any(~(factor_scale > 0)) or not np.all(np.isfinite(factor_scale)):
        raise PinEnvError(
            "a transition matrix factor lost all precision "
            "(zero or non-finite); the inputs are too extreme for double precision"
        )
    F /= factor_scale[:, :, None, None]
    return F, log_acc + np.log(factor_scale).sum(axis=1)


def _log_rho_products(G: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """ln ρ(e^{τ_p G_p} ... e^{τ_1 G_1}) for a batch of generator sequences.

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
            out[~near] = _log_rho_products(G[~near], taus)
        return out
    X = G * taus[None, :, None, None]
    diag = np.diagonal(X, axis1=2, axis2=3)
    radius = np.abs(X).sum(axis=3) - np.abs(diag)
    hi = (diag.real + radius).max(axis=2)  # (C, p): bounds of Re eig(τ_k G_k)
    lo = (diag.real - radius).min(axis=2)
    shift = diag.mean(axis=2)  # trace shift: smallest norm for expm
    wide = (hi - lo) > _GERSHGORIN_SPAN
    if np.any(wide):
        eig = np.linalg.eigvals(X[wide])
        shift[wide] = eig.real.max(axis=1)
    idx = np.arange(m)
    norm_total = np.abs(X).sum(axis=2).max(axis=2).sum(axis=1)  # sum_k ||tau_k G_k||_1
    X[:, :, idx, idx] -= shift[:, :, None]
    F, log_acc = _normalised(scipy.linalg.expm(X), shift.real.sum(axis=1))
    out = _product_log_rho(F, log_acc)
    redo = stiff(norm_total, out) & (np.maximum(hi, 0.0).sum(axis=1) <= STIFF_MAX_GROWTH)
    if np.any(redo):  # huge gain, slow dominant mode: R - I in that mode
        out[redo] = log_rho_near_identity(G[redo], taus)
    return out


# --- n = 2: the exponential by Cayley–Hamilton over the algebra of M = r L_k + W -----------------
def _taylor_thetas(tol: float, max_degree: int) -> np.ndarray:
    """theta[K]: largest x with sum_{j>K} x^j / j! <= tol (remainder of e^x's Taylor series)."""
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


#: Taylor degrees K (with Paterson–Stockmeyer block q) of the n = 2 exponential; the cheapest is used.
_KRON2_DEGREES = ((12, 4), (18, 5), (24, 5), (30, 6))
_KRON2_THETAS = _taylor_thetas(2.0**-53, 30)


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


def _kron2_plan(norm: float) -> tuple[int, int, int]:
    """(Taylor degree, Paterson–Stockmeyer block, squarings) of least cost with ||X_s||_1 <= theta."""
    best = None
    for degree, block in _KRON2_DEGREES:
        squarings = max(0, math.ceil(math.log2(norm / _KRON2_THETAS[degree]))) if norm > 0 else 0
        cost = (block - 1) + 2 * (degree // block) + 5 * squarings
        if best is None or cost < best[0]:
            best = (cost, degree, block, squarings)
    return best[1:]


def _kron2_factor(A: np.ndarray, coupling: np.ndarray, M: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """:math:`e^{\\tau D'}` with :math:`D' = A \\otimes I_N - \\Lambda \\otimes M_c` (component-major), n = 2.

    The blocks :math:`A_{ab} I - \\Lambda_{ab} M` all lie in the commutative algebra of
    polynomials in :math:`M`, so :math:`D'` is a 2 x 2 matrix over it and Cayley–Hamilton
    holds there: :math:`X^2 = t X - d` with :math:`t = \\operatorname{tr}`,
    :math:`d = \\det` (N x N, polynomials in M). With the trace shift μ, scaling
    :math:`X_s = (\\tau D' - \\mu)/2^s` and :math:`y = \\tau M / 2^s`, the degree-K Taylor
    polynomial of :math:`e^{X_s}` is :math:`\\alpha(y) + \\beta(y) X_s` (α, β scalar
    polynomials from the recursion :math:`X_s^{j+1} = -b_j d + (a_j + b_j t) X_s`),
    evaluated by Paterson–Stockmeyer; then s squarings
    :math:`(f + gX_s)^2 = (f^2 - g^2 d) + (2fg + g^2 t) X_s`. Every product is N x N
    (5 per squaring against 8 for the 2N x 2N matrix; no 2N x 2N solve), K and s are
    chosen so that :math:`\\|X_s\\|_1 \\le \\theta_K` (truncation below :math:`2^{-53}`).

    Parameters
    ----------
    A, coupling : (2, 2)
    M : (C, N, N)
        :math:`r L_k + W` for each candidate.
    tau : float

    Returns
    -------
    (F, mu) : ((C, 2N, 2N), (C,))
        :math:`e^{\\tau D' - \\mu}` and the shifts: :math:`e^{\\tau D'} = e^{\\mu} F`.
    """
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
    norms = tau * col.max(axis=(1, 2))
    plans = [_kron2_plan(float(v)) for v in norms]
    if len(set(plans)) > 1:  # each candidate gets its own plan: results independent of batching
        F = np.empty((C, 2 * N, 2 * N))
        for plan in set(plans):
            rows = np.array([i for i, q in enumerate(plans) if q == plan])
            F[rows] = _kron2_factor(A, coupling, M[rows], tau)[0]
        return F, mu
    degree, block, squarings = plans[0]
    h = tau / 2.0**squarings
    y = h * M
    tr_a = Ap[:, 0, 0] + Ap[:, 1, 1]
    det_a = Ap[:, 0, 0] * Ap[:, 1, 1] - Ap[:, 0, 1] * Ap[:, 1, 0]
    mixed = (
        Ap[:, 0, 0] * coupling[1, 1]
        + Ap[:, 1, 1] * coupling[0, 0]
        - Ap[:, 0, 1] * coupling[1, 0]
        - Ap[:, 1, 0] * coupling[0, 1]
    )
    tr_l = float(np.trace(coupling))
    det_l = float(np.linalg.det(coupling))
    # t = h tr A' - tr Λ y, d = h^2 det A' - h mixed y + det Λ y^2 (coefficients in y)
    t_poly = np.stack([h * tr_a, np.full(C, -tr_l)], axis=1)
    d_poly = np.stack([h * h * det_a, -h * mixed, np.full(C, det_l)], axis=1)
    a_j, b_j = np.ones((C, 1)), np.zeros((C, 1))
    alpha, beta = a_j.copy(), b_j.copy()
    factorial = 1.0
    for j in range(1, degree + 1):
        a_j, b_j = -_poly_mul(b_j, d_poly), _poly_add(a_j, _poly_mul(b_j, t_poly))
        factorial *= j
        alpha, beta = _poly_add(alpha, a_j / factorial), _poly_add(beta, b_j / factorial)
    powers = [np.broadcast_to(np.eye(N), (C, N, N)), y]
    for _ in range(2, block + 1):
        powers.append(powers[-1] @ y)

    def evaluate(coef: np.ndarray) -> np.ndarray:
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

    f, g = evaluate(alpha), evaluate(beta)
    y2 = powers[2]
    c_g2 = (h * h * det_a)[:, None, None]
    c_g2y = (h * mixed)[:, None, None]
    t_g2 = (h * tr_a)[:, None, None]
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
    gy = g @ y
    F = np.empty((C, 2 * N, 2 * N))
    for a in range(2):
        for b in range(2):
            blockval = (h * Ap[:, a, b])[:, None, None] * g - coupling[a, b] * gy
            if a == b:
                blockval += f
            F[:, a * N : (a + 1) * N, b * N : (b + 1) * N] = blockval
    return F, mu


def _kron2_narrow(A: np.ndarray, coupling: np.ndarray, M: np.ndarray, tau: float) -> np.ndarray:
    """Per candidate (C,): Gershgorin width of Re eig(tau D') at most :data:`_KRON2_SPAN`.

    The representation f + g X cancels in the fast-decaying directions; its relative error
    grows with the dynamic range of the exponential (measured: about 1e-12 in b up to a
    width of 300, 3e-11 at 600), so wider segments use ``scipy.linalg.expm``.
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


def _log_rho_kron2(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """ln ρ(R) for n = 2 by :func:`_kron2_factor` (component-major: the same spectrum as R).

    Candidates with a segment wider than :data:`_KRON2_SPAN` use ``scipy.linalg.expm`` instead.
    """
    C, N = w.shape
    idx = np.arange(N)
    Ms = []
    narrow = np.ones(C, dtype=bool)
    for L, tau in zip(system.laplacians, taus, strict=True):
        M = np.broadcast_to(system.r * L, (C, N, N)).copy()
        M[:, idx, idx] += w
        narrow &= _kron2_narrow(system.A, system.coupling, M, tau)
        Ms.append(M)
    bound = _exponent_norm_bound(system, w, taus)
    narrow &= bound > NEAR_IDENTITY_NORM
    out = np.empty(C)
    if not np.all(narrow):
        out[~narrow] = _log_rho_products(_general_generators(system, w[~narrow]), taus)
    if np.any(narrow):
        factors = []
        log_acc = np.zeros(int(narrow.sum()))
        for M, tau in zip(Ms, taus, strict=True):
            F, mu = _kron2_factor(system.A, system.coupling, M[narrow], tau)
            factors.append(F)
            log_acc += mu
        F, log_acc = _normalised(np.stack(factors, axis=1), log_acc)
        out[narrow] = _product_log_rho(F, log_acc)
        redo = narrow & stiff(bound, out)
        if np.any(redo):
            out[redo] = _log_rho_products(_general_generators(system, w[redo]), taus)
    return out


# --- single-node candidates of the N x N problem: one Padé per segment + rank-13 updates ----------------
#: Padé degree 13 and its 1-norm bound (Higham, SIAM J. Matrix Anal. Appl. 26 (2005) 1179, Table 2.3).
_PADE13_THETA = 5.371920351148152
_PADE13 = np.array(
    [
        math.factorial(26 - j) * math.factorial(13) / (math.factorial(26) * math.factorial(j) * math.factorial(13 - j))
        for j in range(14)
    ]
)
#: The shared-Padé path needs at least this many nodes (below it the plain batch is as fast).
_RANK1_FROM = 32


def _hankel_core(phi: np.ndarray, g: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Γ (C, 13, 13) with φ(B - α e e^T) - φ(B) = K_c Γ K_r^T (see :func:`_rank1_factors`).

    :math:`\\gamma_k = -\\alpha \\sum_{n + k + 1 \\le 13} \\varphi_{n+k+1} g_n` and
    :math:`\\Gamma_{jl} = \\gamma_{j+l}` (zero for j + l >= 13).
    """
    D = g.shape[1]
    n, k = np.meshgrid(np.arange(D), np.arange(D), indexing="ij")
    phi_table = np.where(n + k + 1 <= D, phi[np.minimum(n + k + 1, D)], 0.0)  # (n, k)
    gamma = -alpha[:, None] * (g @ phi_table)
    index = n + k  # reused as (row j, column l) of Γ
    return np.where((index < D)[None], gamma[:, np.minimum(index, D - 1)], 0.0)


def _rank1_factors(X0: np.ndarray, nodes: np.ndarray, alphas: np.ndarray, squarings: int) -> np.ndarray:
    """:math:`r_{13}(B_c)^{2^s}` for :math:`B_c = B - \\alpha_c e_{i_c} e_{i_c}^T`, :math:`B = X_0 / 2^s`.

    Every candidate differs from the shared base B by one diagonal entry, so for any
    polynomial φ of degree D = 13 (the Padé numerator p and denominator q), with the
    resolvent :math:`(zI - B_c)^{-1}` from Sherman–Morrison,

    .. math::

        \\varphi(B_c) - \\varphi(B) = K_c \\Gamma K_r^T, \\quad
        K_c = [e, Be, \\dots, B^{12} e], \\; K_r = [e, B^T e, \\dots, (B^T)^{12} e],
        \\; \\Gamma_{jl} = \\gamma_{j+l},
        \\; \\gamma_k = -\\alpha \\sum_{d > k} \\varphi_d\\, g_{d-k-1},

    where :math:`\\sum_n g_n z^{-n} = 1/(1 + \\alpha\\, e^T (zI - B)^{-1} e)`, from the
    moments :math:`e^T B^k e`. The Padé approximant :math:`q(B_c)^{-1} p(B_c)` follows from
    the shared :math:`q(B)^{-1}`, :math:`q(B)^{-1} p(B)` by Woodbury's identity with a
    13 x 13 capacitance matrix: O(N^2) per candidate instead of a Padé evaluation, then the
    s squarings. The same rational function as scipy's degree-13 Padé, evaluated differently.

    Parameters
    ----------
    X0 : (N, N)
        The shifted, unscaled base :math:`\\tau G_0 - \\mu I`.
    nodes : (C,) int, alphas : (C,)
        Pinned node and :math:`\\lambda \\tau w` of each candidate (before scaling).
    squarings : int
        s, the same for all of them (:math:`\\|B_c\\|_1 \\le \\theta_{13}`).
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


def _single_node_candidates(w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(node, gain) of each row of ``w`` if every row has at most one nonzero, else None."""
    nonzero = np.count_nonzero(w, axis=1)
    if np.any(nonzero > 1):
        return None
    nodes = np.where(nonzero == 1, np.argmax(w != 0, axis=1), 0)
    return nodes, w[np.arange(w.shape[0]), nodes]


def _log_rho_reduced_rank1(
    system: SwitchedSystem, w: np.ndarray, taus: np.ndarray, lam: complex, nodes: np.ndarray, gains: np.ndarray
) -> np.ndarray:
    """ln ρ(Q) of the N x N problem :math:`Q = \\prod_k e^{-\\lambda \\tau_k (r L_k + W)}` for single-node W.

    Per segment one shared Padé evaluation and :func:`_rank1_factors` per candidate;
    candidates whose segment is "wide" (Gershgorin) use the plain batch instead.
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
        plain |= (hi - lo) > _GERSHGORIN_SPAN
        if k == 0:
            bound = _exponent_norm_bound(system, w, taus, lam)
            plain |= bound <= NEAR_IDENTITY_NORM
        norm0 = np.abs(X0).sum(axis=0).max()
        norms = norm0 + np.abs(alphas)
        plans = np.maximum(0, np.ceil(np.log2(np.maximum(norms, 1e-300) / _PADE13_THETA))).astype(int)
        for s in np.unique(plans):
            rows = np.flatnonzero(plans == s)
            factors[rows, k] = _rank1_factors(X0, nodes[rows], alphas[rows], int(s))
        log_acc += mu.real
    out = np.empty(C)
    ok = ~plain
    if np.any(ok):
        F, acc = _normalised(factors[ok], log_acc[ok])
        out[ok] = _product_log_rho(F, acc)
        plain |= ok & stiff(bound, out)  # recomputed below (R - I where that is accurate)
    if np.any(plain):
        out[plain] = _log_rho_products(_reduced_generators(system, w[plain], lam), taus)
    return out


def _exponent_norm_bound(
    system: SwitchedSystem, w: np.ndarray, taus: np.ndarray, lam: complex | None = None
) -> np.ndarray:
    """Per candidate (C,): an upper bound of :math:`\\sum_k \\|\\tau_k G_k\\|_1` (candidates with a small
    one, or :func:`~pin_env.core.near_identity.stiff` ones, go to the plain path, which uses
    :func:`~pin_env.core.near_identity.log_rho_near_identity`).

    With ``lam`` the reduced problem :math:`G_k = -\\lambda(rL_k + W)`; without it the full
    :math:`D_k`, bounded by :math:`\\tau_k(\\|A\\|_1 + \\|rL_k + W\\|_1\\|\\Lambda\\|_1)`.
    """
    col = np.abs(system.r * system.laplacians).sum(axis=1)  # (p, N): column sums of |r L_k|
    total = (col[None, :, :] + w[:, None, :]).max(axis=2) @ taus  # sum_k tau_k ||r L_k + W||_1
    if lam is not None:
        return abs(lam) * total
    return total * np.abs(system.coupling).sum(axis=0).max() + taus.sum() * np.abs(system.A).sum(axis=0).max()


def _check_exponent_range(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> None:
    """Raise PinEnvError unless every entry of f_k T D_k is within double precision's working range."""
    with np.errstate(over="ignore", invalid="ignore"):
        lap = np.abs(system.laplacians).max(axis=(1, 2))
        gen = np.abs(system.A).max() + np.abs(system.coupling).max() * (system.r * lap + (w.max() if w.size else 0.0))
        biggest = float(np.max(taus * gen))
    if not biggest <= MAX_EXPONENT_ENTRY:
        raise PinEnvError(
            f"the exponents f_k T D_k have entries up to {biggest:.3g}; pin_env computes b only "
            f"while they stay below {MAX_EXPONENT_ENTRY:.0e} (double precision): reduce T, r, "
            "the gains or A"
        )


def _problem_size(system: SwitchedSystem) -> tuple[int, int, bool]:
    """(matrix size m, number of m x m problems per candidate, complex?) of the dense path."""
    groups = _commuting_split(system.A, system.coupling)
    if groups is None:
        return system.num_nodes * system.state_dim, 1, False
    return system.num_nodes, len(groups), any(isinstance(lam, complex) for lam, _ in groups)


def balanced_system(system: SwitchedSystem) -> SwitchedSystem:
    """The same system with A and Λ replaced by :math:`S^{-1} A S`, :math:`S^{-1} \\Lambda S`, S diagonal.

    S (powers of two: the similarity is exact in floating point) balances :math:`|A| + |\\Lambda|`
    (``scipy.linalg.matrix_balance``); :math:`(I_N \\otimes S)` then carries every
    :math:`D_k` into the balanced one, so R keeps its spectrum exactly, while a strongly
    non-normal Λ (say [[1, 1000], [0, 1 + 1e-9]]) loses most of its non-normality; the
    exponentials and their product are then accurate at large r T where the unbalanced
    ones lose digits. Returns ``system`` itself when S = I.
    """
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


def _log_rho_serial(system: SwitchedSystem, w: np.ndarray, period: float) -> np.ndarray:
    """ln ρ(R) for every candidate W diagonal in ``w`` (C, N) in this process, one BLAS thread.

    Small systems (:func:`pin_env.core.batched.batched_pays`) go to the batched kernels of
    :mod:`pin_env.core.batched`; the candidates they decline, and everything else, to
    :func:`_log_rho_dense`.
    """
    if USE_BATCHED and batched.batched_pays(system):
        with _blas_one_thread():
            out = batched.small_system_log_rho(system, w, period)
        rest = np.isnan(out)
        if rest.any():
            out[rest] = _log_rho_dense(system, w[rest], period)
        return out
    return _log_rho_dense(system, w, period)


def _log_rho_dense(system: SwitchedSystem, w: np.ndarray, period: float) -> np.ndarray:
    """ln ρ(R) for every candidate W diagonal in ``w`` (C, N) in this process; chunked, one BLAS thread."""
    taus = system.dwell * period
    groups = _commuting_split(system.A, system.coupling)
    if groups is None and system.state_dim > 1:
        system = balanced_system(system)
    if groups is not None:
        m = system.num_nodes
        problems = [
            (lambda chunk, lam=lam: _reduced_generators(system, chunk, lam), period * alpha) for lam, alpha in groups
        ]
    else:
        m = system.num_nodes * system.state_dim
        problems = [(lambda chunk: _general_generators(system, chunk), 0.0)]
    per_candidate = 3 * system.num_topologies * m * m * 16
    step = max(1, _CHUNK_BYTES // per_candidate)
    out = np.full(w.shape[0], -np.inf)
    kron2 = groups is None and system.state_dim == 2 and USE_KRON2 and system.num_nodes >= _KRON2_FROM

    single = _single_node_candidates(w) if groups is not None and m >= _RANK1_FROM and USE_RANK1 else None
    if single is not None:  # shared Padé per segment: larger chunks amortise it better
        step = max(1, _RANK1_CHUNK_BYTES // ((system.num_topologies + 3) * m * m * 16))

    def run() -> None:
        for start in range(0, w.shape[0], step):
            chunk = w[start : start + step]
            if kron2:
                out[start : start + step] = _log_rho_kron2(system, chunk, taus)
                continue
            for (build, offset), (lam, _) in zip(problems, groups or [(None, 0.0)] * len(problems), strict=True):
                if single is not None:
                    nodes, gains = single[0][start : start + step], single[1][start : start + step]
                    value = _log_rho_reduced_rank1(system, chunk, taus, lam, nodes, gains) + offset
                else:
                    value = _log_rho_products(build(chunk), taus) + offset
                out[start : start + step] = np.maximum(out[start : start + step], value)

    with _blas_one_thread():  # always: a second BLAS thread only adds latency at these sizes (14 us)
        run()
    return out


# --- parallel evaluation over candidates (the pool: pin_env.core.parallel) ----------------
def _estimated_seconds(system: SwitchedSystem, candidates: int) -> float:
    """Rough single-core seconds of the dense path (for the automatic n_jobs only).

    Flops at :data:`_FLOP_RATE` plus a fixed cost per matrix exponential (scipy's expm
    has about 0.2 ms of overhead per call at small sizes).
    """
    m, problems, is_complex = _problem_size(system)
    p = system.num_topologies
    if problems == 1 and m == 2 * system.num_nodes and USE_KRON2 and system.num_nodes >= _KRON2_FROM:
        N = system.num_nodes
        flops = candidates * (p * 60 * N**3 + 20 * m**3)
    else:
        flops = candidates * problems * (4.0 if is_complex else 1.0) * (30 * p + 20) * m**3
    return flops / _FLOP_RATE + candidates * problems * p * _EXPM_OVERHEAD


def _log_rho_batch(system: SwitchedSystem, w: np.ndarray, period: float, n_jobs: int | None = 1) -> np.ndarray:
    """ln ρ(R) for every candidate W diagonal in ``w`` (C, N); serial or over worker processes.

    The same per-candidate computation either way, so the result does not depend on ``n_jobs``.
    """
    C = w.shape[0]
    _check_exponent_range(system, w, system.dwell * period)
    jobs = 1 if n_jobs == 1 else resolve_n_jobs(n_jobs, _estimated_seconds(system, C), C)
    if jobs == 1:
        return _log_rho_serial(system, w, period)
    pieces = np.array_split(np.arange(C), min(C, 4 * jobs))
    results = map_tasks(_log_rho_serial, [(system, w[rows], period) for rows in pieces], jobs)
    return np.concatenate(results)


def _log_rho_auto(
    system: object,
    w: np.ndarray,
    period: float,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> np.ndarray:
    """ln ρ(R) for the W diagonals ``w`` (C, N) by the dense or the sparse path (see :mod:`pin_env.core.sparse`)."""
    from pin_env.core.sparse import SparseSwitchedSystem, _sparse_log_rho_batch, use_dense

    period = check_period(period)
    if use_dense(system, method, dense_max):
        dense = system.to_dense() if isinstance(system, SparseSwitchedSystem) else system
        return _log_rho_batch(dense, w, period, n_jobs=n_jobs)
    return _sparse_log_rho_batch(system, w, period, n_jobs=n_jobs)


def sync_speeds(
    system: SwitchedSystem,
    pinnings: object,
    period: object,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> np.ndarray:
    """Synchronization speeds :math:`b = \\ln\\rho(R)/T` of many pinnings at once.

    Parameters
    ----------
    system : SwitchedSystem
    pinnings : Pinning, list of Pinning, or array_like of shape (C, N)
        Candidates; an array gives the diagonal of :math:`W` for each candidate.
    period : float
        Switching period :math:`T > 0`.
    n_jobs : int, optional
        Worker processes: None (default) is serial for small batches and every core for
        large ones, 1 is serial, k uses k processes, -1 every core (see the module notes).
        The result does not depend on it.
    method : {"auto", "dense", "sparse"}
        "auto" (default): the dense path up to matrix size ``dense_max`` (default
        :data:`pin_env.core.sparse.DENSE_MAX_SIZE`), the sparse path (ARPACK on the period
        map, tolerance documented in :mod:`pin_env.core.sparse`) above it. ``system`` may
        also be a :class:`pin_env.core.sparse.SparseSwitchedSystem`.
    dense_max : int, optional
        Override of the size threshold of "auto".

    Returns
    -------
    numpy.ndarray, shape (C,)
        b for each candidate; always finite.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sc = load_scenario("paper-system-1")
    >>> np.round(sync_speeds(sc.system, np.eye(4) * 5.0, 6.0), 4)
    array([ 0.0888, -0.143 , -0.0357, -0.0541])
    """
    T = check_period(period)
    w = _gain_matrix(system, pinnings)
    return _log_rho_auto(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max) / T


def log_spectral_radius(
    system: SwitchedSystem, pinning: Pinning | None, period: object, method: str = "auto", dense_max: int | None = None
) -> float:
    """:math:`\\ln \\rho(R)` of the monodromy matrix, finite even where ρ(R) is not a double.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning or None
    period : float
        :math:`T > 0`.
    method, dense_max
        Dense or sparse path, as in :func:`sync_speeds`.

    Returns
    -------
    float
    """
    T = check_period(period)
    w = _gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return float(_log_rho_auto(system, w, T, n_jobs=1, method=method, dense_max=dense_max)[0])


def sync_speed(
    system: SwitchedSystem, pinning: Pinning | None, period: object, method: str = "auto", dense_max: int | None = None
) -> float:
    """Synchronization speed :math:`b = \\ln \\rho(R) / T` (smaller is faster; b < 0 synchronizes).

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning or None
        Pinned nodes and gains; None is the unpinned system.
    period : float
        Switching period :math:`T > 0`.
    method, dense_max
        Dense or sparse path, as in :func:`sync_speeds`.

    Returns
    -------
    float
        b, finite.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-system-1").system
    >>> round(sync_speed(sys, Pinning.single(1, 5.0), 6.0), 4)
    -0.143
    """
    T = check_period(period)
    return log_spectral_radius(system, pinning, T, method=method, dense_max=dense_max) / T


def spectral_radius(system: SwitchedSystem, pinning: Pinning | None, period: object) -> float:
    """:math:`\\rho(R)`; 0.0 or inf only where it truly under- or overflows a double."""
    with np.errstate(over="ignore", under="ignore"):
        return float(np.exp(log_spectral_radius(system, pinning, period)))


def monodromy(system: SwitchedSystem, pinning: Pinning | None, period: object) -> np.ndarray:
    """The monodromy matrix :math:`R = e^{f_p T D_p} \\cdots e^{f_1 T D_1}`, shape (Nn, Nn).

    The plain ordered product, with no rescaling: its entries may under- or overflow
    for extreme periods or gains. Use :func:`log_spectral_radius` or
    :func:`sync_speed` for the speed.

    Examples
    --------
    >>> sys = SwitchedSystem.from_adjacency([[[0, 1], [1, 0]]], A=[[0.0]], coupling=[[1.0]])
    >>> R = monodromy(sys, Pinning.single(0, 1.0), 1.0)
    >>> R.shape
    (2, 2)
    """
    T = check_period(period)
    D = segment_matrices(system, pinning)
    R = np.eye(D.shape[1])
    for f, Dk in zip(system.dwell, D, strict=True):
        R = scipy.linalg.expm(f * T * Dk) @ R
    return R
