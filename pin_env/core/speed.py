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
:math:`F_k = e^{\\tau_k (D_k - s_k I)}`, the product is renormalised after every
multiplication, and

.. math::

    \\ln \\rho(R) = \\sum_k \\tau_k s_k + \\sum_k \\ln c_k + \\ln \\rho(\\textstyle\\prod_k F_k / c),

which is exact because scalar shifts commute with everything. :math:`s_k` is the
upper end of the Gershgorin bound on the real parts of the eigenvalues of
:math:`D_k` when that interval is narrow (``tau_k * width <= 600``, so no mode of
:math:`F_k` under- or overflows), and :math:`\\max \\operatorname{Re} \\lambda(D_k)`
otherwise. No eigendecomposition of :math:`D_k` is reused across periods: the
:math:`D_k` are often nearly defective and that shortcut is badly wrong.

Proposition 1 fast path: when :math:`\\Lambda = c I` (the paper's case is c = 1),

.. math::

    e^{\\tau D_k} = e^{-c\\tau (r L_k + W)} \\otimes e^{\\tau A}, \\quad
    b = \\ln \\rho(Q)/T + \\max \\operatorname{Re} \\lambda(A), \\quad
    Q = \\prod_k e^{-c f_k T (r L_k + W)},

computed on N x N matrices instead of Nn x Nn. :math:`A` shifts every b by the same
amount (the paper's proof writes this as a product and a scaling; it is an additive
shift), so it never changes the ranking.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg

from pin_env.core.system import Pinning, SwitchedSystem, as_positive_real
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "log_spectral_radius",
    "monodromy",
    "segment_matrices",
    "spectral_radius",
    "sync_speed",
    "sync_speeds",
]

#: A factor is shifted by its Gershgorin upper bound when tau * (bound width) is at most this.
_GERSHGORIN_SPAN = 600.0
#: Largest |entry| of f_k T D_k for which b is computed (double precision's working range).
MAX_EXPONENT_ENTRY = 1e15
#: Bytes of segment matrices built at once; larger candidate batches are processed in chunks.
_CHUNK_BYTES = 64 * 2**20
#: Matrix size from which the batched kernels run with one BLAS thread (faster here).
_SINGLE_THREAD_FROM = 24

_controller = None


def _blas_one_thread():
    """Context manager limiting BLAS to one thread (cached threadpoolctl controller)."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


def check_period(period: object) -> float:
    """Validate a switching period :math:`T` (finite, > 0)."""
    return as_positive_real(period, "period")


def _gain_matrix(system: SwitchedSystem, gains: object) -> np.ndarray:
    """Normalise pinnings to an array of W diagonals, shape (C, N)."""
    N = system.num_nodes
    if isinstance(gains, Pinning):
        return gains.gain_vector(N)[None, :]
    if isinstance(gains, Sequence) and gains and all(isinstance(g, Pinning) for g in gains):
        return np.stack([g.gain_vector(N) for g in gains])
    try:
        w = np.array(gains, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError("gains", repr(gains)[:80],
                              "a Pinning, a list of Pinnings or an array of W diagonals") from None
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
    base = np.stack([np.kron(eye_n, system.A) - system.r * np.kron(L, system.coupling)
                     for L in system.laplacians])
    D = np.broadcast_to(base, (w.shape[0], p, N * n, N * n)).copy()
    D6 = D.reshape(w.shape[0], p, N, n, N, n)
    idx = np.arange(N)
    # advanced indices around a slice move to the front: shape (N, C, p, n, n)
    D6[:, :, idx, :, idx, :] -= w.T[:, :, None, None, None] * system.coupling
    return D


def _reduced_generators(system: SwitchedSystem, w: np.ndarray, c: float) -> np.ndarray:
    """Proposition 1 generators :math:`-c(r L_k + W)`, shape (C, p, N, N)."""
    M = -c * system.r * system.laplacians
    G = np.broadcast_to(M, (w.shape[0],) + M.shape).copy()
    idx = np.arange(system.num_nodes)
    G[:, :, idx, idx] -= c * w[:, None, :]
    return G


def _log_rho_products(G: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """ln ρ(e^{τ_p G_p} ... e^{τ_1 G_1}) for a batch of generator sequences.

    Parameters
    ----------
    G : ndarray, shape (C, p, m, m)
    taus : ndarray, shape (p,)

    Returns
    -------
    ndarray, shape (C,)
    """
    C, p, m, _ = G.shape
    diag = np.diagonal(G, axis1=2, axis2=3)
    radius = np.abs(G).sum(axis=3) - np.abs(diag)
    hi = (diag + radius).max(axis=2)            # (C, p): upper bound of Re eig
    lo = (diag - radius).min(axis=2)
    shift = hi.copy()
    wide = (hi - lo) * taus[None, :] > _GERSHGORIN_SPAN
    if np.any(wide):
        shift[wide] = np.linalg.eigvals(G[wide]).real.max(axis=1)
    X = G * taus[None, :, None, None]
    idx = np.arange(m)
    X[:, :, idx, idx] -= (shift * taus[None, :])[:, :, None]
    F = scipy.linalg.expm(X)
    log_acc = (shift * taus[None, :]).sum(axis=1)
    P = F[:, 0]
    for k in range(1, p):
        P = F[:, k] @ P
        scale = np.abs(P).max(axis=(1, 2))
        if np.any(~(scale > 0)) or not np.all(np.isfinite(scale)):
            raise PinEnvError("the transition matrix product lost all precision "
                              "(zero or non-finite); the inputs are too extreme for double precision")
        P = P / scale[:, None, None]
        log_acc = log_acc + np.log(scale)
    rho = np.abs(np.linalg.eigvals(P)).max(axis=1)
    if np.any(~(rho > 0)) or not np.all(np.isfinite(rho)):
        raise PinEnvError("the spectral radius of the transition matrix could not be resolved "
                          "in double precision (product numerically nilpotent or non-finite)")
    return log_acc + np.log(rho)


def _check_exponent_range(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> None:
    """Raise PinEnvError unless every entry of f_k T D_k is within double precision's working range."""
    with np.errstate(over="ignore", invalid="ignore"):
        lap = np.abs(system.laplacians).max(axis=(1, 2))
        gen = np.abs(system.A).max() + np.abs(system.coupling).max() * (system.r * lap + (w.max() if w.size else 0.0))
        biggest = float(np.max(taus * gen))
    if not biggest <= MAX_EXPONENT_ENTRY:
        raise PinEnvError(f"the exponents f_k T D_k have entries up to {biggest:.3g}; pin_env computes b only "
                          f"while they stay below {MAX_EXPONENT_ENTRY:.0e} (double precision): reduce T, r, "
                          "the gains or A")


def _log_rho_batch(system: SwitchedSystem, w: np.ndarray, period: float) -> np.ndarray:
    """ln ρ(R) for every candidate W diagonal in ``w`` (C, N); chunked, one BLAS thread."""
    taus = system.dwell * period
    _check_exponent_range(system, w, taus)
    c = system.coupling_scalar
    if c is not None:
        m = system.num_nodes
        build = lambda chunk: _reduced_generators(system, chunk, c)  # noqa: E731
        offset = period * float(np.linalg.eigvals(system.A).real.max())
    else:
        m = system.num_nodes * system.state_dim
        build = lambda chunk: _general_generators(system, chunk)  # noqa: E731
        offset = 0.0
    per_candidate = 3 * system.num_topologies * m * m * 8
    step = max(1, _CHUNK_BYTES // per_candidate)
    out = np.empty(w.shape[0])

    def run() -> None:
        for start in range(0, w.shape[0], step):
            chunk = w[start:start + step]
            out[start:start + step] = _log_rho_products(build(chunk), taus) + offset

    if m >= _SINGLE_THREAD_FROM:
        with _blas_one_thread():
            run()
    else:
        run()
    return out


def sync_speeds(system: SwitchedSystem, pinnings: object, period: object) -> np.ndarray:
    """Synchronization speeds :math:`b = \\ln\\rho(R)/T` of many pinnings at once.

    Parameters
    ----------
    system : SwitchedSystem
    pinnings : Pinning, list of Pinning, or array_like of shape (C, N)
        Candidates; an array gives the diagonal of :math:`W` for each candidate.
    period : float
        Switching period :math:`T > 0`.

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
    return _log_rho_batch(system, w, T) / T


def log_spectral_radius(system: SwitchedSystem, pinning: Pinning | None, period: object) -> float:
    """:math:`\\ln \\rho(R)` of the monodromy matrix, finite even where ρ(R) is not a double.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning or None
    period : float
        :math:`T > 0`.

    Returns
    -------
    float
    """
    T = check_period(period)
    w = _gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return float(_log_rho_batch(system, w, T)[0])


def sync_speed(system: SwitchedSystem, pinning: Pinning | None, period: object) -> float:
    """Synchronization speed :math:`b = \\ln \\rho(R) / T` (smaller is faster; b < 0 synchronizes).

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning or None
        Pinned nodes and gains; None is the unpinned system.
    period : float
        Switching period :math:`T > 0`.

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
    return log_spectral_radius(system, pinning, T) / T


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
    for f, Dk in zip(system.dwell, D):
        R = scipy.linalg.expm(f * T * Dk) @ R
    return R
