r"""Many small systems at once: :math:`\ln\rho(R)` of a whole stack of candidates in batched array operations.

At N = 10 the exact oracle's work is a few hundred exponentials of 10 x 10 (or 20 x 20)
matrices, and one call per candidate (or per scenario) is all Python overhead. Here every
candidate of every scenario in a batch becomes one slice of a stack ``X`` of shape
(B, p, m, m), :math:`X_{b,k} = \tau_k D_{b,k}`, and

.. math::

    \ln \rho\bigl(e^{X_{b,p}} \cdots e^{X_{b,1}}\bigr), \qquad b = 1, \dots, B,

is computed with a fixed number of NumPy calls, whatever B is:

1. **Exponentials.** Trace shift :math:`\mu = \operatorname{tr} X / m` (exact: scalar
   shifts commute), scaling by :math:`2^{-s}` with s chosen per matrix so that
   :math:`\|2^{-s}(X - \mu I)\|_1 \le \theta_{18}`, the degree-18 Taylor polynomial
   (:func:`pin_env.core.taylor.taylor18`: 5 products, no solve; Paterson–Stockmeyer needs 6 for
   degree 16), s squarings (per matrix, on the stack sorted by s). The
   truncation error of the Taylor polynomial is below :math:`2^{-53}` relative to
   :math:`e^{\|Y\|}` (:math:`\theta_K` solves
   :math:`e^{\theta}P(K+1, \theta) = 2^{-53}`, P the regularised lower incomplete gamma
   function, :func:`taylor_theta`).
2. **Product.** :math:`P = F_p \cdots F_1`, renormalised to max-abs entry 1 after every
   product; the logarithms of the scales are summed (a zero or non-finite scale: declined).
3. **Dominant eigenvalue.** Repeated squaring :math:`Z = P^{2^j}` (renormalised) and a
   Rayleigh–Ritz step with P on the two-dimensional space :math:`\operatorname{span}(Z\Omega)`
   (Ω two fixed random vectors), which holds a dominant real eigenvalue or a dominant
   complex pair. A Ritz value θ is accepted only with a certificate: relative residual
   :math:`\|P Q y - \theta Q y\| / (|\theta| \|Qy\|) \le 10^{-14}` (relative to
   |θ|, not to :math:`\|P\|`: products of non-normal factors can have
   :math:`\rho(P) \ll \|P\|`), and every eigenvalue
   outside the space provably smaller, :math:`|\mu|^{2^j} \le m \, \|Z - QQ^TZ\|_F / \|Z\|_F
   \cdot \max|P^{2^j}|` (the certificate of :mod:`pin_env.core.speed`, on a subspace of
   dimension 2). Stacks without a certificate (clusters of eigenvalues of equal modulus,
   tiny gaps) fall back to ``numpy.linalg.eigvals``.

Candidates are **declined** (NaN in the result; :mod:`pin_env.core.speed` computes them on
its own path) where this scheme would lose digits: a segment whose Gershgorin interval of
:math:`\operatorname{Re}\lambda(X_k)` is wider than 600 (a mode of :math:`e^{X_k - \mu}`
would under- or overflow), and tiny exponents, :math:`\sum_k \|X_k\|_1 < 10^{-3}`
(:math:`T\|D\|` small), where :math:`\rho(R) \to 1` and
:math:`\ln\rho` is better computed by the core's small-T path.

Two reductions build the stacks from a :class:`~pin_env.core.system.SwitchedSystem`
(:func:`candidate_stack`): :math:`\Lambda = cI` gives the N x N generators
:math:`-c(rL_k + W)` and the additive shift :math:`T \max\operatorname{Re}\lambda(A)`
(Proposition 1); any other Λ that does not commute with A gives the full Nn x Nn
:math:`D_k = I_N \otimes A - (rL_k + W) \otimes \Lambda`. Commuting non-scalar Λ is
left to :mod:`pin_env.core.speed` (its split into N x N problems).

Every candidate is computed by the same per-slice operations (the Taylor degree is fixed,
the squarings are chosen per matrix), so a candidate's value does not depend on what else
is in the batch.

Examples
--------
>>> X = np.array([[[[-1.0, 1.0], [0.0, -2.0]]]])          # one candidate, one segment
>>> float(np.round(stacked_log_rho(X)[0], 12))
-1.0
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from functools import cache, partial

import numpy as np
import scipy.linalg.lapack

from pin_env.core.reduction import COMMUTATOR_TOL
from pin_env.core.system import SwitchedSystem, union_reach
from pin_env.core.taylor import scaling_squarings, taylor18_stack, taylor_theta

__all__ = [
    "DECLINE_NORM",
    "MAX_FULL_SIZE",
    "MAX_REDUCED_SIZE",
    "SingleNodeSpeeds",
    "batched_pays",
    "batched_size",
    "candidate_stack",
    "diagonal_log_rho",
    "perron_log_rho",
    "reduced_stack",
    "single_node_log_rho",
    "uninfluenced",
    "small_system_log_rho",
    "stack_size",
    "stacked_log_rho",
    "stacked_single_node_log_rho",
]

#: Taylor degree of the exponentials (:func:`pin_env.core.taylor.taylor18`: five products).
TAYLOR_DEGREE = 18
#: Segments whose Gershgorin interval of Re eig(X_k) is wider than this are declined.
GERSHGORIN_SPAN = 600.0
#: Candidates with sum_k ||X_k||_1 below this are declined (rho(R) -> 1: the core's small-T path).
DECLINE_NORM = 1e-3
#: Largest matrix size m for which :mod:`pin_env.core.speed` uses this module (measured crossovers, see
#: docs/performance.md): N x N problems (Λ = cI; from N = 32 the core's shared-Padé path is faster) ...
MAX_REDUCED_SIZE = 32
#: ... and Nn x Nn problems (Λ not commuting with A).
MAX_FULL_SIZE = 48
#: Squarings of the dominant-eigenvalue step before the eigvals fallback.
MAX_SQUARINGS = 12
#: Certificate tolerances: the residual tolerance is tighter than the core's 1e-12 (whose eigenvalue error can
#: reach ~1e-12 in ln rho, i.e. 1e-11 in b at T = 0.05), the rank tolerance the core's.
RITZ_TOL = 1e-14
RANK_TOL = 1e-10
#: Collatz–Wielandt bounds of :func:`perron_log_rho`: accepted at this relative width, checked from this squaring.
PERRON_TOL = 1e-13
PERRON_FIRST_CHECK = 3
#: Bytes of stacked matrices processed at once (small enough to stay in cache, and for the temporaries to
#: stay below malloc's mmap threshold: measured 28 % faster at N = 16, general Λ, than 512 KiB).
CHUNK_BYTES = 96 * 2**10
PRODUCT_CHUNK_BYTES = 1 * 2**20
#: ... and by :func:`diagonal_log_rho` (one chunk's stack of exponents; measured: 10 x 10 exponentials cost
#: half as much in stacks of 150-300 as in stacks of 600).
DIAGONAL_CHUNK_BYTES = 192 * 2**10
#: Chunks of :func:`diagonal_log_rho`'s other steps: temporaries below malloc's mmap threshold (128 KiB), so
#: they are reused heap memory, not fresh pages (first-touch faults cost more than this arithmetic).
SMALL_ARRAY_BYTES = 96 * 2**10
#: Largest bound Σ on |ln ||partial product||| for which :func:`diagonal_log_rho` renormalises a product of
#: factors only at the end (e^±300: far from float64's overflow and underflow at e^±708).
PRODUCT_LOG_RANGE = 300.0
#: Largest stack of the exponential buffers each thread keeps between calls (in one arena shared by every size:
#: 10 stacks, at most 2.5 MiB per thread); larger ones (one big system per chunk) are allocated per call.
MAX_CACHED_STACK_BYTES = 256 * 2**10


#: Stacks of B m x m matrices in one set of exponential buffers (:func:`_exp_work`): the powers and the blocks.
_WORK_STACKS = 10


def _exponentials(Y: np.ndarray, squarings: np.ndarray) -> np.ndarray:
    r""":math:`T_{18}(Y)^{2^s}` per matrix of the stack ``Y`` (B, m, m) (already scaled by :math:`2^{-s}`).

    :func:`_sorted_exponentials` on the stack sorted by s (a gather into this thread's buffers before and a
    scatter into a new array after, where the squarings differ).
    """
    B, m, _ = Y.shape
    if B == 0 or squarings.min() == squarings.max():
        return _sorted_exponentials(Y, squarings)
    order = np.argsort(squarings, kind="stable")
    work = _cached_work(_work_buffers(), B, m)
    np.take(Y, order, axis=0, out=work[0][0], mode="clip")  # valid indices; "clip" skips the copy "raise" makes of out
    out = np.empty_like(Y)
    out[order] = _sorted_exponentials(work[0][0], squarings[order], work)
    return out


def _exp_work(B: int, m: int, memory: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    r"""Buffers of :func:`_sorted_exponentials` for B matrices m x m: powers (5, B, m, m), blocks, E, tmp.

    The powers are :math:`Y, Y^2, Y^3, Y^6` and a stack of identities (set here, never overwritten: measured
    as fast as adding the two identity terms on the diagonals with one stack fewer), the blocks the five
    combinations of :func:`pin_env.core.taylor.taylor18_stack`; E and tmp, the buffers of the squarings, are
    the second and first powers (the polynomial ends in ``powers[1]``), which keeps the working set of a call
    two stacks smaller (it is out of cache on every call that follows other work: each stack not touched saves
    its cache misses). Views of ``memory`` (a flat float64 array of at least
    :data:`_WORK_STACKS` B m² entries) if given, else of a new array.
    """
    size = B * m * m
    flat = np.empty(_WORK_STACKS * size) if memory is None else memory[: _WORK_STACKS * size]
    powers = flat[: 5 * size].reshape(5, B, m, m)
    powers[4] = np.eye(m)
    return powers, flat[5 * size :].reshape(5, B, m, m), powers[1], powers[0]


def _sorted_exponentials(Y: np.ndarray, s: np.ndarray, work: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
    r""":math:`T_{18}(Y)^{2^s}` per matrix of a stack ``Y`` (B, m, m) whose squarings ``s`` are sorted ascending.

    The degree-18 Taylor polynomial in five products (:func:`pin_env.core.taylor.taylor18_stack`), then the
    squarings on contiguous tails of the stack (squaring j: the matrices with s > j), from one buffer into
    the other and back; the matrices with an odd s are copied back once at the end. Every step writes into
    the buffers ``work`` (:func:`_exp_work`; ``Y`` may be its first power); the result is one of them.
    """
    B, m, _ = Y.shape
    powers, blocks, E, tmp = _exp_work(B, m) if work is None else work
    if Y is not powers[0]:
        powers[0] = Y
    taylor18_stack(powers, blocks)  # into E
    if not B:
        return E
    if s[0] == s[-1]:
        for _ in range(int(s[0])):
            np.matmul(E, E, out=tmp)
            E, tmp = tmp, E
        return E
    buffers = (E, tmp)  # ping-pong: after squaring j a matrix's value is in buffers[j % 2] ...
    bounds = [0, *np.cumsum(np.bincount(s)).tolist()]  # bounds[j]: the first matrix with s >= j
    for j in range(len(bounds) - 2):
        first = bounds[j + 1]
        np.matmul(buffers[j % 2][first:], buffers[j % 2][first:], out=buffers[1 - j % 2][first:])
    for odd in range(1, len(bounds) - 1, 2):  # ... so at the end in buffers[s % 2]
        E[bounds[odd] : bounds[odd + 1]] = tmp[bounds[odd] : bounds[odd + 1]]
    return E


def _factors(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r""":math:`e^{X - \mu I}` of a stack X (B, p, m, m): (F, :math:`\sum_k \mu_k` (B,), declined (B,) bool)."""
    B, p, m, _ = X.shape
    idx = np.arange(m)
    diag = X[:, :, idx, idx]  # (B, p, m)
    mu = diag.mean(axis=2)  # (B, p): trace shift
    absx = np.abs(X)
    abs_diag = np.abs(diag)
    radius = absx.sum(axis=3) - abs_diag
    wide = ((diag + radius).max(axis=2) - (diag - radius).min(axis=2) > GERSHGORIN_SPAN).any(axis=1)
    columns = absx.sum(axis=2) - abs_diag  # off-diagonal column sums
    shifted_diag = diag - mu[:, :, None]
    norms = (columns + np.abs(shifted_diag)).max(axis=2)  # (B, p): ||X_k - mu_k I||_1
    tiny = (columns + abs_diag).max(axis=2).sum(axis=1) < DECLINE_NORM
    s = scaling_squarings(norms, taylor_theta(TAYLOR_DEGREE))
    s[wide] = 0
    s = np.minimum(s, 1000)
    Y = X * np.exp2(-s)[:, :, None, None]
    Y[:, :, idx, idx] = shifted_diag * np.exp2(-s)[:, :, None]
    Y[wide] = 0.0  # declined: computed harmlessly, then dropped
    E = _exponentials(Y.reshape(B * p, m, m), s.reshape(-1)).reshape(B, p, m, m)
    # not normalised: _product renormalises after every factor, and shows a non-finite or zero factor as lost
    return E, mu.sum(axis=1), wide | tiny


def _product(
    F: np.ndarray, log_acc: np.ndarray, renormalise: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r""":math:`F_p \cdots F_1` renormalised (B, m, m), the logs added to ``log_acc`` (in place), and lost precision.

    Renormalised after every factor; or, where ``renormalise`` (B,) bool is given, only the products it marks
    are, and the others (the caller knows their partial products stay far from overflow and underflow) once
    at the end. A per-product decision: a product's value does not depend on the others in the stack.
    """
    P = F[:, 0]
    rows = None if renormalise is None else np.flatnonzero(renormalise)
    for k in range(1, F.shape[1]):
        P = F[:, k] @ P
        if rows is None or k == F.shape[1] - 1:
            scale = np.maximum.reduce(np.abs(P).reshape(P.shape[0], -1), axis=1)
            P /= scale[:, None, None]  # a scale of 0, inf or NaN makes ln of it non-finite: lost, flagged below
            log_acc += np.log(scale)
        elif rows.size:
            scale = np.abs(P[rows]).max(axis=(1, 2))
            P[rows] /= scale[:, None, None]
            log_acc[rows] += np.log(scale)
    if F.shape[1] == 1:  # one factor: normalise it here (callers may pass factors that are not)
        scale = np.abs(P).max(axis=(1, 2))
        P = P / scale[:, None, None]
        log_acc += np.log(scale)
    return P, log_acc, ~np.isfinite(log_acc)


@cache
def _omega(m: int) -> np.ndarray:
    return np.random.default_rng(20240528).standard_normal((m, 2))


def _ritz_certified(
    P: np.ndarray, p_norm: np.ndarray, Z: np.ndarray, log_z: np.ndarray, power: float
) -> tuple[np.ndarray, np.ndarray]:
    """(ln|θ|, accepted) of the dominant Ritz value of P on span(Z Ω), per matrix (see the module notes)."""
    m = P.shape[-1]
    V = Z @ _omega(m)  # (b, m, 2)
    v1, v2 = V[:, :, 0], V[:, :, 1]
    n1 = np.sqrt(np.einsum("bi,bi->b", v1, v1))
    ok = n1 > 0
    q1 = v1 / np.where(ok, n1, 1.0)[:, None]
    n2_before = np.sqrt(np.einsum("bi,bi->b", v2, v2))
    for _ in range(2):  # Gram–Schmidt, twice
        v2 = v2 - q1 * np.einsum("bi,bi->b", q1, v2)[:, None]
    n2 = np.sqrt(np.einsum("bi,bi->b", v2, v2))
    keep2 = n2 > 1e-13 * np.maximum(n2_before, 1e-300)
    q2 = np.where(keep2[:, None], v2 / np.where(keep2, n2, 1.0)[:, None], 0.0)
    Q = np.stack([q1, q2], axis=2)  # (b, m, 2)
    PQ = P @ Q
    H = np.swapaxes(Q, 1, 2) @ PQ  # (b, 2, 2)
    a, b, c, d = H[:, 0, 0], H[:, 0, 1], H[:, 1, 0], H[:, 1, 1]
    half = 0.5 * (a + d)
    disc = np.sqrt((0.25 * (a - d) ** 2 + b * c).astype(complex))
    theta = np.where(np.abs(half + disc) >= np.abs(half - disc), half + disc, half - disc)
    y1 = np.stack([b + 0j, theta - a], axis=1)
    y2 = np.stack([theta - d, c + 0j], axis=1)
    y = np.where((np.linalg.norm(y1, axis=1) >= np.linalg.norm(y2, axis=1))[:, None], y1, y2)
    none = np.linalg.norm(y, axis=1) == 0  # H = θ I: any vector
    y[none] = [1.0, 0.0]
    x = np.einsum("bij,bj->bi", Q, y)
    res = np.einsum("bij,bj->bi", PQ, y) - theta[:, None] * x
    x_norm = np.linalg.norm(x, axis=1)
    # relative to |θ| (not ||P||): a non-normal P can have rho(P) far below its norm
    residual = np.linalg.norm(res, axis=1) / (np.minimum(p_norm, np.abs(theta)) * x_norm)
    outside = np.linalg.norm(Z - Q @ (np.swapaxes(Q, 1, 2) @ Z), axis=(1, 2)) / np.linalg.norm(Z, axis=(1, 2))
    bound = (np.log(outside + RANK_TOL) + log_z + math.log(m)) / power
    log_theta = np.log(np.abs(theta))
    accepted = ok & (residual <= RITZ_TOL) & (log_theta > bound) & np.isfinite(log_theta)
    return log_theta, accepted


def dominant_log_modulus(P: np.ndarray, direct: bool = False) -> np.ndarray:
    r""":math:`\ln\rho(P)` of a stack P (B, m, m) with max-abs entries 1 (NaN where it is not resolvable).

    Squaring + two-dimensional Rayleigh–Ritz with a certificate, ``numpy.linalg.eigvals``
    for the rest (see the module notes); ``direct=True``: ``eigvals`` for all (cheaper for a
    handful of matrices, whose squaring loop is all fixed cost).

    Parameters
    ----------
    P : numpy.ndarray, shape (C, m, m)
        Products with max-abs entries near 1.
    direct : bool
        Use ``eigvals`` directly, without the squaring step.
    """
    B, m, _ = P.shape
    out = np.full(B, np.nan)
    todo = np.arange(0 if direct else B)
    p_norm = np.linalg.norm(P, axis=(1, 2))
    Z = P
    log_z = np.zeros(B)
    for j in range(1, MAX_SQUARINGS + 1 if todo.size else 1):
        Z = Z @ Z
        zs = np.abs(Z).max(axis=(1, 2))
        alive = np.isfinite(zs) & (zs > 0)
        if not alive.all():  # nilpotent-like: leave to eigvals
            todo, Z, zs, log_z = todo[alive], Z[alive], zs[alive], log_z[alive]
        Z = Z / zs[:, None, None]
        log_z = 2.0 * log_z + np.log(zs)
        if j < 2 or not todo.size:
            continue
        value, accepted = _ritz_certified(P[todo], p_norm[todo], Z, log_z, 2.0**j)
        out[todo[accepted]] = value[accepted]
        keep = ~accepted
        todo, Z, log_z = todo[keep], Z[keep], log_z[keep]
        if not todo.size:
            break
    rest = np.flatnonzero(np.isnan(out) & np.isfinite(P).all(axis=(1, 2)))
    if rest.size:
        rho = np.abs(np.linalg.eigvals(P[rest])).max(axis=1)
        out[rest] = np.where(np.isfinite(rho) & (rho > 0), np.log(rho), np.nan)
    return out


def stacked_log_rho(X: np.ndarray, direct_eigvals: bool = False) -> np.ndarray:
    r""":math:`\ln\rho(e^{X_{b,p}} \cdots e^{X_{b,1}})` for every b of a real stack X (B, p, m, m).

    Parameters
    ----------
    X : ndarray, shape (B, p, m, m)
        The exponents :math:`\tau_k D_k` of each candidate, in switching order.
    direct_eigvals : bool
        The dominant eigenvalue by ``numpy.linalg.eigvals`` for every product (faster for
        a few candidates; agrees with the default to about 1e-13).

    Returns
    -------
    ndarray, shape (B,)
        :math:`\ln\rho` of each product; NaN where the candidate is declined (wide
        Gershgorin interval, tiny exponents, lost precision: see the module notes).

    Examples
    --------
    >>> X = np.zeros((3, 2, 3, 3))
    >>> X[:, 0] = -np.eye(3)
    >>> X[:, 1] = -0.5 * np.eye(3)
    >>> X[1, 1, 0, 1] = 4.0                        # a non-normal second segment: the same spectrum
    >>> X[2] *= 1e-5                               # T ||D|| tiny: declined (the core's small-T path)
    >>> np.round(stacked_log_rho(X), 12).tolist()
    [-1.5, -1.5, nan]
    """
    X = np.asarray(X, dtype=float)
    with np.errstate(all="ignore"):  # under- and overflow are detected and declined explicitly
        return _stacked_log_rho(X, direct_eigvals)


def _stacked_log_rho(X: np.ndarray, direct_eigvals: bool) -> np.ndarray:
    B, p, m, _ = X.shape
    products = np.empty((B, m, m))
    log_acc = np.empty(B)
    declined = np.empty(B, dtype=bool)
    step = max(1, CHUNK_BYTES // (p * m * m * 8))
    for start in range(0, B, step):
        rows = slice(start, start + step)
        F, acc, dropped = _factors(X[rows])
        products[rows], log_acc[rows], lost = _product(F, acc)
        declined[rows] = dropped | lost
    out = np.empty(B)
    step = max(1, PRODUCT_CHUNK_BYTES // (m * m * 8))  # the eigenvalue step: larger chunks
    for start in range(0, B, step):
        rows = slice(start, start + step)
        out[rows] = dominant_log_modulus(products[rows], direct_eigvals) + log_acc[rows]
    out[declined] = np.nan
    return out


def stack_size(system: SwitchedSystem) -> int | None:
    """Matrix size m of :func:`candidate_stack`'s exponents (N for Λ = cI, Nn otherwise); None if unsupported.

    Parameters
    ----------
    system : SwitchedSystem
    """
    if system.coupling_scalar is not None:
        return system.num_nodes
    A, lam = system.A, system.coupling
    scale = np.linalg.norm(A) * np.linalg.norm(lam)
    if scale > 0 and np.linalg.norm(A @ lam - lam @ A) <= COMMUTATOR_TOL * scale:
        return None
    return system.num_nodes * system.state_dim


def batched_size(system: SwitchedSystem) -> int | None:
    """:func:`stack_size` where this module is the faster dense path for ``system`` (below the crossover), else None.

    Parameters
    ----------
    system : SwitchedSystem
    """
    size = stack_size(system)
    if size is None or size > (MAX_REDUCED_SIZE if size == system.num_nodes else MAX_FULL_SIZE):
        return None
    return size


def batched_pays(system: SwitchedSystem) -> bool:
    """Whether this module is the faster dense path for ``system`` (Λ supported, matrix size below the crossover).

    Parameters
    ----------
    system : SwitchedSystem
    """
    return batched_size(system) is not None


def candidate_stack(system: SwitchedSystem, w: np.ndarray, period: float) -> tuple[np.ndarray, float] | None:
    r"""Return the exponent stack of candidates ``w`` (C, N) and the additive shift of ln ρ, or None.

    ``(X, offset)`` with X (C, p, m, m): for :math:`\Lambda = cI` the N x N exponents
    :math:`-c\tau_k(rL_k + W)` and offset :math:`T\max\operatorname{Re}\lambda(A)`;
    for a Λ that does not commute with A the Nn x Nn exponents :math:`\tau_k D_k`
    (agent-major) and offset 0. None for a commuting non-scalar Λ (left to the core).

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        The W diagonal of each candidate.
    period : float
        Switching period T > 0.
    """
    size = stack_size(system)
    if size is None:
        return None
    A, lam = system.A, system.coupling
    n = A.shape[0]
    taus = system.dwell * period
    C, N = w.shape
    idx = np.arange(N)
    c0 = lam[0, 0]
    if size == N and system.coupling_scalar is not None:
        base = -c0 * system.r * system.laplacians  # (p, N, N)
        X = np.broadcast_to(base, (C,) + base.shape).copy()
        X[:, :, idx, idx] -= c0 * w[:, None, :]
        X *= taus[None, :, None, None]
        return X, period * system.spectral_abscissa
    p = system.num_topologies
    # I_N ⊗ A − r L_k ⊗ Λ, agent-major, in one broadcast (the same roundings as np.kron term by term)
    base = -(system.r * (system.laplacians[:, :, None, :, None] * lam[None, None, :, None, :]))  # (p, N, n, N, n)
    base[:, idx, :, idx, :] += A
    base = base.reshape(p, N * n, N * n)
    D = np.broadcast_to(base, (C,) + base.shape).copy()
    D6 = D.reshape(C, p, N, n, N, n)
    D6[:, :, idx, :, idx, :] -= w.T[:, :, None, None, None] * lam
    D *= taus[None, :, None, None]
    return D, 0.0


def small_system_log_rho(system: SwitchedSystem, w: np.ndarray, period: float) -> np.ndarray | None:
    r""":math:`\ln\rho(R)` of the candidates ``w`` (C, N) by :func:`stacked_log_rho`; NaN where declined.

    None if the system's Λ is a commuting non-scalar matrix (see :func:`candidate_stack`).

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        Candidates (W diagonals), a row each; declined rows come back NaN.
    period : float
        Switching period T > 0.
    """
    w = np.asarray(w, dtype=float)
    reduced = reduced_stack(system, w, period)
    if reduced is not None:  # Λ = cI: the N x N exponents differ only on the diagonal
        X0, diagonals, offset, metzler = reduced
        out = diagonal_log_rho(X0[None], diagonals[None], metzler)[0]
        if system.coupling[0, 0] > 0 and (w >= 0).all():
            reach = system.union_reach  # where every node hears every node: unheard = no positive pin
            out[~(w > 0).any(axis=1) if reach.all() else _unheard(reach[None], w[None] > 0)[0]] = 0.0
        return out + offset
    stack = candidate_stack(system, w, period)
    if stack is None:
        return None
    X, offset = stack
    return stacked_log_rho(X) + offset


def single_node_log_rho(
    systems: Sequence[SwitchedSystem], periods: Sequence[float], gains: np.ndarray
) -> np.ndarray | None:
    r""":math:`\ln\rho(R)` of every single-node pinning of many :math:`\Lambda = cI` systems of one size, at once.

    The systems share N and p; candidate (a, g) pins node a alone with ``gains[s, g]``:
    :func:`stacked_single_node_log_rho` of their stacked arrays. None unless every system
    has :math:`\Lambda = cI`.

    Parameters
    ----------
    systems : sequence of SwitchedSystem
        S systems with the same N and p.
    periods : sequence of float
        Their periods T > 0 (validated by the caller).
    gains : numpy.ndarray, shape (S, G)
        The gain grid of each system.

    Returns
    -------
    numpy.ndarray, shape (S, N, G) or None
        ln ρ(R) of node a pinned with ``gains[s, g]``; NaN where declined.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sc = load_scenario("paper-system-1")
    >>> (single_node_log_rho([sc.system], [6.0], np.array([[5.0]]))[0, :, 0] / 6.0).round(4).tolist()
    [0.0888, -0.143, -0.0357, -0.0541]
    """
    return stacked_single_node_log_rho(
        np.stack([system.laplacians for system in systems]),
        np.stack([system.dwell for system in systems]),
        periods,
        np.array([system.r for system in systems]),
        np.stack([system.A for system in systems]),
        np.stack([system.coupling for system in systems]),
        gains,
    )


def stacked_single_node_log_rho(
    laplacians: np.ndarray,
    dwell: np.ndarray,
    periods: Sequence[float] | np.ndarray,
    r: np.ndarray,
    A: np.ndarray,
    coupling: np.ndarray,
    gains: np.ndarray,
) -> np.ndarray | None:
    r""":func:`single_node_log_rho` of S systems given as stacked arrays (valid, as a SwitchedSystem holds them).

    The exponents are built for the whole stack without a loop over systems and go to
    :func:`diagonal_log_rho` in one call. None unless every :math:`\Lambda = cI` (the
    callers' other paths handle the rest).

    Parameters
    ----------
    laplacians : numpy.ndarray, shape (S, p, N, N)
        The Laplacians of each system.
    dwell : numpy.ndarray, shape (S, p)
        Dwell fractions.
    periods : sequence of float, shape (S,)
        Periods T > 0.
    r : numpy.ndarray, shape (S,)
        Coupling strengths.
    A : numpy.ndarray, shape (S, n, n)
        Node dynamics.
    coupling : numpy.ndarray, shape (S, n, n)
        Inner couplings Λ.
    gains : numpy.ndarray, shape (S, G)
        The gain grid of each system.

    Returns
    -------
    numpy.ndarray, shape (S, N, G) or None
        As :func:`single_node_log_rho`.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> s = load_scenario("paper-system-1").system
    >>> b = stacked_single_node_log_rho(s.laplacians[None], s.dwell[None], [6.0], np.array([s.r]), s.A[None],
    ...                                 s.coupling[None], np.array([[5.0]]))
    >>> (b[0, :, 0] / 6.0).round(4).tolist()
    [0.0888, -0.143, -0.0357, -0.0541]
    """
    S, p, N, _ = laplacians.shape
    gains = np.asarray(gains, dtype=float)
    c = coupling[:, 0, 0].copy()
    n = coupling.shape[1]
    if not np.array_equal(coupling, c[:, None, None] * np.eye(n)):
        return None
    G = gains.shape[1]
    taus = dwell * np.asarray(periods, dtype=float)[:, None]  # (S, p)
    X0 = laplacians * (-(c * r)[:, None] * taus)[:, :, None, None]
    idx = np.arange(N)
    diagonals = np.broadcast_to(X0[:, None, :, idx, idx], (S, N * G, p, N)).copy()
    pins = (c[:, None, None] * taus[:, None, :]) * gains[:, :, None]  # (S, G, p): subtracted at the pinned node
    view = diagonals.reshape(S, N, G, p, N)
    view[:, idx, :, :, idx] -= pins[None]
    offsets = np.asarray(periods, dtype=float) * np.linalg.eigvals(A).real.max(axis=1)
    out = diagonal_log_rho(X0, diagonals, c >= 0)
    pinned = np.broadcast_to((gains > 0)[:, None, :, None] & np.eye(N, dtype=bool)[None, :, None, :], (S, N, G, N))
    exact = uninfluenced(laplacians, pinned.reshape(S, N * G, N))
    out[exact & (c > 0)[:, None] & (gains >= 0).all(axis=1)[:, None]] = 0.0
    return (out + offsets[:, None]).reshape(S, N, G)


def uninfluenced(laplacians: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    r"""Candidates whose pinned nodes do not influence every node: there :math:`\rho(R) = 1` exactly (Λ = cI, c > 0).

    A node i is influenced if a directed path of the union graph leads from a pinned node
    to it (information flows j → i where :math:`L_{k,ij} \ne 0`). The nodes U that are not
    only listen to each other in every topology and carry no pin, so with
    :math:`W \ge 0` every :math:`e^{-c\tau_k(rL_k + W)}` is block triangular with a
    row-stochastic U block, and sub-stochastic as a whole: :math:`\rho = 1`, which the
    callers use exactly (the computed value is within rounding of 0, of either sign, and
    the sign decides "synchronizes").

    Parameters
    ----------
    laplacians : numpy.ndarray, shape (S, p, N, N)
        The Laplacians of S systems.
    pinned : numpy.ndarray of bool, shape (S, C, N)
        The pinned nodes (w > 0) of each candidate.

    Returns
    -------
    numpy.ndarray of bool, shape (S, C)

    Examples
    --------
    >>> L = np.array([[[[1.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]])   # 0 listens to 1; 2 alone
    >>> uninfluenced(L, np.array([[[False, True, False], [True, True, True]]])).tolist()
    [[True, False]]
    """
    return _unheard(union_reach(laplacians), pinned)


def _unheard(reach: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    """(S, C) bool: some node hears no pinned node of the candidate (:func:`uninfluenced` from a union_reach)."""
    heard = reach @ np.swapaxes(pinned, 1, 2).astype(float)  # (S, N, C): node i hears some pinned node
    return ~(heard > 0).all(axis=1)


def _one_log_rho(X: np.ndarray) -> float:
    """Compute :func:`stacked_log_rho` of one candidate X (p, m, m) with the fewest NumPy calls.

    The dominant eigenvalue comes from LAPACK's ``dgeev`` (``eigvals`` without its checks); NaN where that declines it.
    """
    p, m, _ = X.shape
    idx = np.arange(m)
    diag = X[:, idx, idx]
    mu = diag.mean(axis=1)
    absx = np.abs(X)
    abs_diag = np.abs(diag)
    radius = absx.sum(axis=2) - abs_diag
    columns = absx.sum(axis=1) - abs_diag
    shifted = diag - mu[:, None]
    norms = (columns + np.abs(shifted)).max(axis=1)
    if ((diag + radius).max(axis=1) - (diag - radius).min(axis=1)).max() > GERSHGORIN_SPAN or (columns + abs_diag).max(
        axis=1
    ).sum() < DECLINE_NORM:
        return math.nan
    s = scaling_squarings(norms, taylor_theta(TAYLOR_DEGREE))
    scale = np.exp2(-s)
    Y = X * scale[:, None, None]
    Y[:, idx, idx] = shifted * scale[:, None]
    E = _exponentials(Y, s)
    sizes = np.abs(E).max(axis=(1, 2))
    log_acc = float(mu.sum() + np.log(sizes).sum())
    E /= sizes[:, None, None]
    P = E[0]
    for k in range(1, p):
        P = E[k] @ P
        size = float(np.abs(P).max())
        if not 0.0 < size < math.inf:
            return math.nan
        P /= size
        log_acc += math.log(size)
    if not np.isfinite(P).all():
        return math.nan
    real, imag, _, _, info = scipy.linalg.lapack.dgeev(P, compute_vl=0, compute_vr=0)
    rho = float(np.hypot(real, imag).max()) if info == 0 else math.nan
    return log_acc + math.log(rho) if 0.0 < rho < math.inf else math.nan


class SingleNodeSpeeds:
    r"""Exact :math:`\ln\rho(R)` of single-node pinnings of one system at one period, query by query.

    For callers that ask for one (node, gain) at a time (``PinningContinuous-v0``'s exact
    mode): the exponent stack of the unpinned system is built once, a query adds
    :math:`\tau_k w` at the pinned node and runs the steps of :func:`stacked_log_rho` on it
    with the fewest NumPy calls (dominant eigenvalue by LAPACK's ``dgeev``: one candidate), and
    every answer is memoised (the same
    (node, gain) again costs a dict lookup). Agrees with :func:`pin_env.core.speed.sync_speeds`
    to about 1e-13.

    Parameters
    ----------
    system : SwitchedSystem
    period : float
        T > 0 (validated by the caller).
    memo_size : int
        Answers kept; the memo is cleared when it is full.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> speeds = SingleNodeSpeeds(load_scenario("paper-system-1").system, 6.0)
    >>> round(speeds.log_rho(1, 5.0) / 6.0, 4)
    -0.143
    """

    def __init__(self, system: SwitchedSystem, period: float, memo_size: int = 65536):
        N = system.num_nodes
        self.supported = batched_pays(system)
        self._memo: dict[tuple[int, float], float] = {}
        self._memo_size = memo_size
        if not self.supported:
            return
        self._base, self._offset = candidate_stack(system, np.zeros((1, N)), period)
        taus = system.dwell * period
        if self._base.shape[-1] == N:  # Λ = cI: -c τ_k w at (i, i)
            self._n = 1
            self._step = (-system.coupling[0, 0] * taus)[:, None, None]
            self._prepare_reduced()
        else:  # -τ_k w Λ on block (i, i)
            self._n = system.state_dim
            self._step = -taus[:, None, None] * system.coupling[None]

    def _prepare_reduced(self) -> None:
        """Per-segment invariants of the N x N stack: a query changes one diagonal entry per segment only."""
        X0 = self._base[0]  # (p, m, m)
        p, m, _ = X0.shape
        self._idx = np.arange(m)
        self._diag = X0[:, self._idx, self._idx].copy()  # (p, m)
        absx = np.abs(X0)
        self._off_columns = absx.sum(axis=1) - np.abs(self._diag)  # off-diagonal column sums
        self._radius = absx.sum(axis=2) - np.abs(self._diag)  # off-diagonal row sums
        hi, lo = self._diag + self._radius, self._diag - self._radius
        # the bounds of the Gershgorin interval over every row but i, per (segment, i)
        self._hi_other = np.stack([np.delete(hi, i, axis=1).max(axis=1, initial=-np.inf) for i in range(m)], axis=1)
        self._lo_other = np.stack([np.delete(lo, i, axis=1).min(axis=1, initial=np.inf) for i in range(m)], axis=1)
        self._step_flat = self._step[:, 0, 0]
        self._scaled: dict[int, np.ndarray] = {}
        self._work = _exp_work(p, m)

    def _reduced_log_rho(self, node: int, gain: float) -> float:
        """Run :func:`stacked_log_rho`'s steps for one N x N candidate.

        The segment invariants are precomputed, and one number of squarings s (the largest the
        segments need) serves all p exponentials.
        """
        changed = self._diag[:, node] + gain * self._step_flat  # (p,)
        width = np.maximum(self._hi_other[:, node], changed + self._radius[:, node]) - np.minimum(
            self._lo_other[:, node], changed - self._radius[:, node]
        )
        diag = self._diag.copy()
        diag[:, node] = changed
        if width.max() > GERSHGORIN_SPAN or (self._off_columns + np.abs(diag)).max(axis=1).sum() < DECLINE_NORM:
            return math.nan
        mu = diag.mean(axis=1)  # (p,)
        norm = float((self._off_columns + np.abs(diag - mu[:, None])).max())
        s = scaling_squarings(norm, taylor_theta(TAYLOR_DEGREE))
        scaled = self._scaled.get(s)
        if scaled is None:
            scaled = self._scaled[s] = self._base[0] * 2.0**-s
        Y = self._work[0][0]
        np.copyto(Y, scaled)
        p, m, _ = Y.shape
        Y.reshape(p, m * m)[:, :: m + 1] = (diag - mu[:, None]) * 2.0**-s
        E = _sorted_exponentials(Y, np.full(p, s), self._work)
        sizes = np.abs(E).max(axis=(1, 2))
        log_acc = float(mu.sum() + np.log(sizes).sum())
        E /= sizes[:, None, None]
        P = E[0]
        for k in range(1, p):
            P = E[k] @ P
        size = float(np.abs(P).max())  # p normalised m x m factors: no overflow
        if not 1e-250 < size < math.inf:
            return math.nan
        real, imag, _, _, info = scipy.linalg.lapack.dgeev(P / size, compute_vl=0, compute_vr=0)  # 8 µs < eigvals
        rho = float(np.hypot(real, imag).max()) if info == 0 else math.nan
        return log_acc + math.log(size) + math.log(rho) if 0.0 < rho < math.inf else math.nan

    def log_rho(self, node: int, gain: float) -> float:
        r""":math:`\ln\rho(R)` with node ``node`` pinned alone with gain ``gain``; NaN where declined.

        Parameters
        ----------
        node : int
            The pinned node.
        gain : float
            The pinning gain.
        """
        key = (node, gain)
        value = self._memo.get(key)
        if value is None:
            if not self.supported:
                return math.nan
            with np.errstate(all="ignore"):
                if self._n == 1:
                    value = self._reduced_log_rho(node, gain) + self._offset
                else:
                    X = self._base[0].copy()
                    rows = slice(node * self._n, (node + 1) * self._n)
                    X[:, rows, rows] += gain * self._step
                    value = _one_log_rho(X) + self._offset
            if len(self._memo) >= self._memo_size:
                self._memo.clear()
            self._memo[key] = value
        return value


# --- Λ = cI: the N x N exponents of diagonal candidates -------------------------------------------------------
def reduced_stack(
    system: SwitchedSystem, w: np.ndarray, period: float
) -> tuple[np.ndarray, np.ndarray, float, bool] | None:
    r"""Build the N x N problem of candidates ``w`` (C, N) for :math:`\Lambda = cI` (a shared off-diagonal).

    ``(X0, diagonals, offset, metzler)``: candidate c's exponent of segment k is ``X0[k]``
    with its diagonal replaced by ``diagonals[c, k]``, :math:`-c\tau_k(rL_k + W_c)`;
    ``offset`` is :math:`T\max\operatorname{Re}\lambda(A)` (Proposition 1) and ``metzler``
    whether every off-diagonal entry is ≥ 0 (c ≥ 0: the exponentials and their product are
    non-negative matrices, see :func:`perron_log_rho`). None unless :math:`\Lambda = cI`.

    Parameters
    ----------
    system : SwitchedSystem
        The system (its A, Λ, r, Laplacians and dwell fractions).
    w : numpy.ndarray, shape (C, N)
        Candidates: one W diagonal per row.
    period : float
        T > 0, validated by the caller.
    """
    c0 = system.coupling_scalar
    if c0 is None:
        return None
    taus = system.dwell * period
    X0 = (-c0 * system.r * taus)[:, None, None] * system.laplacians  # (p, N, N)
    pins = (c0 * taus)[None, :, None] * np.asarray(w, dtype=float)[:, None, :]
    diagonals = np.diagonal(X0, axis1=1, axis2=2)[None] - pins
    return X0, diagonals, period * system.spectral_abscissa, c0 >= 0


def diagonal_log_rho(X0: np.ndarray, diagonals: np.ndarray, metzler: np.ndarray | bool = False) -> np.ndarray:
    r""":func:`stacked_log_rho` of candidates that differ from a shared exponent stack only on the diagonal.

    Candidate c of system s has the exponents ``X0[s, k]`` with the diagonal
    ``diagonals[s, c, k]`` (single-node pinnings of :math:`\Lambda = cI` systems:
    :func:`reduced_stack`). The same steps as :func:`stacked_log_rho` (the same Taylor degree
    and squarings per matrix, the same declines), but the norms, trace shifts and Gershgorin
    intervals come from the (s, c, k) diagonals and the shared off-diagonal row and column
    sums, without a pass over the candidates' matrices; the stack is built already sorted by
    the number of squarings; and where ``metzler`` (off-diagonal entries ≥ 0) the dominant
    eigenvalue comes from :func:`perron_log_rho`. The scalar shift of each exponent is the μ
    that minimises :math:`\|X - \mu I\|_1` or :math:`\|X - \mu I\|_\infty` (whichever is
    smaller; the Taylor bound holds in either norm), not the trace mean: often one squaring fewer.

    Parameters
    ----------
    X0 : numpy.ndarray, shape (S, p, m, m)
        The shared exponents (their diagonals are ignored).
    diagonals : numpy.ndarray, shape (S, C, p, m)
        The diagonal of every candidate's exponents.
    metzler : bool or numpy.ndarray of bool, shape (S,)
        Systems whose off-diagonal entries are all ≥ 0 (checked here too).

    Returns
    -------
    numpy.ndarray, shape (S, C)
        ln ρ of each candidate's product; NaN where declined.

    Examples
    --------
    >>> X0 = np.array([[[[0.0, 1.0], [0.0, 0.0]]]])               # one system, one segment
    >>> diagonal_log_rho(X0, np.array([[[[-1.0, -2.0]], [[-3.0, -0.5]]]]), True).round(12).tolist()
    [[-1.0, -0.5]]
    """
    X0 = np.asarray(X0, dtype=float)
    diagonals = np.asarray(diagonals, dtype=float)
    S, C, p, m = diagonals.shape
    off = X0.copy()
    off.reshape(S * p, m * m)[:, :: m + 1] = 0.0
    metzler = np.asarray(metzler, dtype=bool) & (off.reshape(S, -1) >= 0).all(axis=1)
    with np.errstate(all="ignore"):
        step = max(1, SMALL_ARRAY_BYTES // (C * p * m * 8))  # systems per chunk of the scaling step
        s, mu, declined = _by_chunks(_diagonal_scaling, S, step, off, diagonals)
        step = max(1, DIAGONAL_CHUNK_BYTES // (p * m * m * 8 * C))  # systems per chunk of exponentials
        works = _work_buffers()
        products, log_acc, lost = _by_chunks(
            partial(_diagonal_products, works), S, step, off, mu, s, declined.reshape(S, C)
        )
        declined |= lost
        step = max(1, SMALL_ARRAY_BYTES // (m * m * 8))
        if metzler.all() and S * C <= step:  # one chunk, all non-negative (a single ranking): no gathers
            value = perron_log_rho(products)
        else:
            value = np.full(S * C, np.nan)
            positive = np.flatnonzero(np.repeat(metzler, C))
            if positive.size == S * C:  # all: chunks by slices (views, no gathers)
                chunks = [slice(start, start + step) for start in range(0, S * C, step)]
            else:
                chunks = [positive[start : start + step] for start in range(0, positive.size, step)]
            for rows in chunks:
                value[rows] = perron_log_rho(products[rows])
        missing = np.isnan(value)
        rest = np.flatnonzero(missing & ~declined) if missing.any() else missing[:0]
        for start in range(0, rest.size, step):
            rows = rest[start : start + step]
            value[rows] = dominant_log_modulus(products[rows])
        value += log_acc
    value[declined] = np.nan
    return value.reshape(S, C)


def _by_chunks(step_fn, S: int, step: int, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Return ``step_fn(*arrays)`` computed ``step`` systems (leading rows) at a time, the outputs concatenated.

    One chunk (the usual case for a single system): one call and no copies.
    """
    if step >= S:
        return step_fn(*arrays)
    parts = [step_fn(*(a[start : start + step] for a in arrays)) for start in range(0, S, step)]
    return tuple(np.concatenate(column) for column in zip(*parts, strict=True))


_THREAD_STATE = threading.local()


def _work_buffers() -> dict:
    """Return this thread's exponential buffers (an arena kept across calls, and the layout of its current set).

    Fresh arrays above malloc's mmap threshold are new pages whose first-touch faults cost more than the
    arithmetic (measured: a single N = 16 ranking spent about as long faulting its buffers in as computing);
    kept per thread, so concurrent callers never share one.
    """
    works = getattr(_THREAD_STATE, "works", None)
    if works is None:
        works = _THREAD_STATE.works = {}
    return works


def _cached_work(works: dict, B: int, m: int) -> tuple[np.ndarray, ...]:
    """Return the buffers of :func:`_exp_work` for B matrices m x m, in the arena of ``works`` where they fit.

    One arena per thread serves every size (a call uses one set at a time), so a new size (the first N = 16
    ranking after N = 10 labels, say) reuses pages that are already mapped instead of faulting in new ones; the
    identities are rewritten only when the layout changes. Stacks above :data:`MAX_CACHED_STACK_BYTES`: new
    arrays, not kept.
    """
    if B * m * m * 8 > MAX_CACHED_STACK_BYTES:
        return _exp_work(B, m)
    if works.get("layout") != (B, m):
        arena = works.get("arena")
        if arena is None:
            arena = works["arena"] = np.empty(_WORK_STACKS * MAX_CACHED_STACK_BYTES // 8)
        works["work"], works["layout"] = _exp_work(B, m, arena), (B, m)
    return works["work"]


def _diagonal_scaling(off: np.ndarray, diagonals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Squarings s (S, C, p), shifted diagonals (S, C, p, m + 1; the shift last) and declined (S C,) of candidates.

    ``off`` (S, p, m, m): the shared off-diagonal parts (zero diagonal); see :func:`diagonal_log_rho`. The
    reductions over the m entries run on an m-major copy (elementwise across m slices: short last-axis
    reductions are slow in NumPy).
    """
    S, C, p, m = diagonals.shape
    d = diagonals.transpose(3, 0, 1, 2).copy()  # (m, S, C, p)
    absoff = np.abs(off)
    # the off-diagonal column and row sums, broadcast once (2, m, S, C, p), so both norms go through each step
    # together in contiguous loops
    sums = np.empty((2, *d.shape))
    sums[0] = absoff.sum(axis=2).transpose(2, 0, 1)[:, :, None]  # columns
    sums[1] = absoff.sum(axis=3).transpose(2, 0, 1)[:, :, None]  # rows: the Gershgorin radii
    high = np.maximum.reduce(d + sums, axis=1)  # (2, S, C, p): max(columns + d), the Gershgorin top ...
    low = np.minimum.reduce(d - sums, axis=1)  # ... -max(columns - d), the Gershgorin bottom
    width = high - low  # twice the least norm of X - shift I (1-norm, inf-norm): max(high - shift, shift - low)
    wide = np.logical_or.reduce(width[1] > GERSHGORIN_SPAN, axis=2)
    tiny = np.add.reduce(np.maximum.reduce(sums[0] + np.abs(d)), axis=2) < DECLINE_NORM
    # the scalar shift that minimises the 1-norm (or the inf-norm) of X - shift I, whichever is smaller: the
    # midpoint, where that norm is half the width (to rounding: a few units in the last place of the norm)
    shifts = 0.5 * (high + low)  # (mu_1, mu_inf)
    shift = np.where(width[0] <= width[1], shifts[0], shifts[1])
    s = scaling_squarings(0.5 * np.minimum.reduce(width), taylor_theta(TAYLOR_DEGREE))
    s[wide] = 0
    mu = np.empty((S, C, p, m + 1))
    np.subtract(diagonals, shift[..., None], out=mu[..., :m])
    mu[..., m] = shift
    return np.minimum(s, 1000), mu, (wide | tiny).reshape(-1)


def _diagonal_products(
    works: dict,
    off: np.ndarray,
    mu: np.ndarray,
    s: np.ndarray,
    declined: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Normalised products (S C, m, m), their ln scales and lost precision (S C,) of a chunk of systems.

    ``works``: this thread's buffers (:func:`_cached_work`). For a
    candidate not ``declined`` (S, C) every shifted exponent has :math:`\|X_k - \mu_k I\| \le \theta 2^{s_k}`
    in a subordinate norm, so the partial products of its factors lie between :math:`e^{\mp\Sigma}` in norm,
    :math:`\Sigma = \theta\sum_k 2^{s_k}`; where Σ ≤ :data:`PRODUCT_LOG_RANGE` its product is renormalised
    once, not after every factor.
    """
    S, C, p = s.shape
    m = off.shape[-1]
    s = s.reshape(-1)  # candidate-major, segment-minor
    work = _cached_work(works, s.size, m)
    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    scale = np.exp2(-s_sorted)
    source = order % p if S == 1 else (order // (C * p)) * p + order % p  # the (system, segment) of each matrix
    Y = work[0][0]
    np.take(off.reshape(S * p, m, m), source, axis=0, out=Y, mode="clip")  # valid indices: no buffered copy of out
    Y *= scale[:, None, None]
    flat = mu.reshape(-1, m + 1)[order]
    Y.reshape(-1, m * m)[:, :: m + 1] = flat[:, :m] * scale[:, None]
    F = work[1][0]  # the factors in candidate order: into the first block stack, used up by then
    F[order] = _sorted_exponentials(Y, s_sorted, work)
    # the factors are not normalised: the product is, after every factor (at most e^(||Y|| 2^s) <= e^~600 each
    # after the Gershgorin decline), and a non-finite or zero factor shows as a lost product
    theta = taylor_theta(TAYLOR_DEGREE)
    renormalise = declined.reshape(-1)
    if s.size and theta * p * 2.0 ** int(s_sorted[-1]) > PRODUCT_LOG_RANGE:  # else no bound exceeds the range
        renormalise = renormalise | (theta * np.exp2(s.reshape(S * C, p)).sum(axis=1) > PRODUCT_LOG_RANGE)
    return _product(F.reshape(S * C, p, m, m), np.add.reduce(mu[..., m], axis=2).reshape(-1), renormalise)


def perron_log_rho(P: np.ndarray) -> np.ndarray:
    r""":math:`\ln\rho(P)` of non-negative matrices P (B, m, m) by the Collatz–Wielandt bounds; NaN if not certified.

    For a non-negative P and a positive vector x,
    :math:`\min_i (Px)_i / x_i \le \rho(P) \le \max_i (Px)_i / x_i`. With
    :math:`x = P^{2^j}\mathbf 1` (repeated squaring, renormalised) the bounds close in on ρ
    when P is primitive; a product of exponentials of Metzler matrices (off-diagonal ≥ 0)
    is non-negative with a positive diagonal, primitive when its graph is strongly
    connected. Accepted when the bounds agree to :data:`PERRON_TOL` relative (then ln ρ is
    known to half that); entries below zero by rounding (at most ``1e-12`` of the largest)
    are set to zero, larger ones leave the matrix uncertified, as do zeros in x (a reducible
    P) and bounds that have not met after :data:`MAX_SQUARINGS` squarings. Rounding is
    benign here: sums of non-negative terms.

    Parameters
    ----------
    P : numpy.ndarray, shape (B, m, m)
        Non-negative matrices (max-abs entry near 1).

    Examples
    --------
    >>> P = np.array([[[0.5, 0.5], [0.25, 0.75]]])             # a stochastic matrix: rho = 1
    >>> float(np.round(perron_log_rho(P)[0], 14))
    0.0
    """
    B, m, _ = P.shape
    out = np.full(B, np.nan)
    flat = P.reshape(B, m * m)
    low = np.minimum.reduce(flat, axis=1)
    top = np.maximum(np.maximum.reduce(flat, axis=1), -low)  # the max-abs entry, without an |P| temporary
    certifiable = (low >= -1e-12 * top) & np.isfinite(top) & (top > 0)
    todo = np.flatnonzero(certifiable)
    Pc = np.maximum(P if todo.size == B else P[todo], 0.0)
    Z = Pc
    ones = np.ones(m)
    for j in range(1, MAX_SQUARINGS + 1):
        if not todo.size:
            break
        Z = Z @ Z
        if j < PERRON_FIRST_CHECK:
            continue
        # Z's entries are <= m^(2^j - 1) (P's are <= 1; Z is renormalised after a check that does not accept all,
        # so later ones see <= m^(2^(j - j') - 1)): no overflow here, and the bounds do not depend on x's scale
        x = Z @ ones  # (b, m) = Z 1: the Perron vector, approximately (a matvec: faster than a short-axis sum)
        ratio = (Pc @ x[:, :, None])[:, :, 0] / x
        lo, hi = np.minimum.reduce(ratio, axis=1), np.maximum.reduce(ratio, axis=1)
        # a zero in x (reducible P) makes a ratio inf or NaN (0/0): hi not finite, or NaN bounds, so not accepted
        accepted = (hi - lo <= PERRON_TOL * hi) & (lo > 0) & np.isfinite(hi)
        if accepted.all():
            out[todo] = 0.5 * (np.log(lo) + np.log(hi))
            break
        out[todo[accepted]] = 0.5 * (np.log(lo[accepted]) + np.log(hi[accepted]))
        size = np.maximum.reduce(Z.reshape(todo.size, m * m), axis=1)
        keep = ~accepted & np.isfinite(size) & (size > 0)
        todo, Pc, Z = todo[keep], Pc[keep], Z[keep] / size[keep, None, None]
    return out
