r"""Exact synchronization speed of a periodically switched system (Theorem 1).

For a pinning :math:`W` the error dynamics hold the segment matrix

.. math::

    D_k = I_N \otimes A - (r L_k + W) \otimes \Lambda \qquad (Nn \times Nn)

for the time :math:`\tau_k = f_k T` in every period :math:`T`. The one-period
transition (monodromy) matrix is the *ordered product*

.. math::

    R = e^{\tau_p D_p} \cdots e^{\tau_2 D_2} e^{\tau_1 D_1}

(the paper's eq. (3) writes it as an integral; it is this product). The system
synchronizes iff :math:`\rho(R) < 1` (Theorem 1) and its synchronization speed is

.. math::

    b = \ln \rho(R) / T ,

smaller (more negative) being faster.

Numerics
--------
:math:`\rho(R)` under- or overflows double precision long before :math:`b` stops
being well defined (``b*T = -2000`` is a fine answer, ``exp(-2000)`` is not a
double). Every factor is therefore shifted by a scalar :math:`s_k`,
:math:`F_k = e^{\tau_k (D_k - s_k I)}`, scaled to max-abs entry 1 (factor
:math:`c_k`), the product is renormalised after every multiplication (factors
:math:`d_j`), and

.. math::

    \ln \rho(R) = \sum_k \tau_k \operatorname{Re} s_k + \sum_k \ln c_k + \sum_j \ln d_j
    + \ln \rho(\textstyle\prod_k F_k / (c\,d)),

which is exact because scalar shifts commute with everything. :math:`s_k` is the mean
of the diagonal of :math:`D_k` (Higham's trace shift: it lowers the norm the scaling and
squaring of ``scipy.linalg.expm`` sees, so it needs fewer squarings) when the Gershgorin
interval of the real parts of the eigenvalues of :math:`\tau_k D_k` is narrow
(width <= 600, so no mode of :math:`F_k` under- or overflows), and
:math:`\max \operatorname{Re} \lambda(D_k)` otherwise. No eigendecomposition of
:math:`D_k` is reused across periods: the :math:`D_k` are often nearly defective and
that shortcut is badly wrong.

Small periods: when :math:`\sum_k \|f_k T D_k\|_1 \le 1` the product is close to the
identity and forming it would cost about :math:`10^{-16}/T` of relative accuracy in b;
such candidates go through :func:`pin_env.core.near_identity.log_rho_near_identity`
(:math:`R - I` formed directly, ``log1p`` of its eigenvalues), which keeps b accurate
to about 1e-14 relative down to :data:`~pin_env.checks.MIN_PERIOD` and tends to the average system's
:math:`\bar b` as :math:`T \to 0`. Periods below :data:`~pin_env.checks.MIN_PERIOD` are refused.

The dominant eigenvalue of the (renormalised) product :math:`P` is found by repeated
squaring, :math:`Z = P^{2^j}` (renormalised), until :math:`Z` has numerical rank below
8; a Rayleigh–Ritz step with :math:`P` itself on the range of :math:`Z` then gives the
eigenvalue of largest modulus, accepted only with a certificate (relative residual of
the Ritz pair below 1e-12 and every eigenvalue outside the subspace provably smaller,
from :math:`\|Z - QQ^T Z\|` and the growth of :math:`\|P^{2^j}\|`). Products that
fail the certificate (clusters of more than 7 eigenvalues of equal modulus, tiny gaps)
fall back to ``numpy.linalg.eigvals``. It agrees with ``eigvals`` to about 1e-13 in
:math:`\ln\rho` (its cost against ``eigvals``: docs/performance.md).

Reductions to N x N
-------------------
Proposition 1 fast path: when :math:`\Lambda = c I` (the paper's case is c = 1),

.. math::

    e^{\tau D_k} = e^{-c\tau (r L_k + W)} \otimes e^{\tau A}, \quad
    b = \ln \rho(Q)/T + \max \operatorname{Re} \lambda(A), \quad
    Q = \prod_k e^{-c f_k T (r L_k + W)},

computed on N x N matrices instead of Nn x Nn. :math:`A` shifts every b by the same
amount (the paper's proof writes this as a product and a scaling; it is an additive
shift), so it never changes the ranking.

More generally, when :math:`A\Lambda = \Lambda A` and both are diagonalised by one
well-conditioned :math:`V` (:math:`V^{-1} A V = \operatorname{diag}(a_j)`,
:math:`V^{-1} \Lambda V = \operatorname{diag}(\lambda_j)`), :math:`D_k` is similar to
the direct sum of the N x N matrices :math:`a_j I - \lambda_j (r L_k + W)`, and

.. math::

    \ln\rho(R) = \max_j \bigl[T \operatorname{Re} a_j
    + \ln\rho\bigl(\textstyle\prod_k e^{-\lambda_j \tau_k (r L_k + W)}\bigr)\bigr],

one (possibly complex) N x N problem per distinct :math:`\lambda_j` (a conjugate pair
counts once). This is used when the commutator is below 1e-14 relative and
:math:`\operatorname{cond}(V) \le 10^3`. Otherwise, if one unitary Schur basis
triangularises both A and Λ (commuting but nearly defective, or both triangular), the
same formula holds with the diagonals of the triangular forms (D_k is then block
triangular and the spectrum of R is the union of the diagonal blocks'); this is exact and
keeps full accuracy for strongly non-normal, nearly defective Λ at large r T, where the
full product's nearly coalescing eigenvalues would not. Otherwise the full Nn x Nn
product is used, of the balanced system (:func:`balanced_system`: an exact diagonal
similarity on the n-dimensional factor that removes most of a strongly non-normal Λ's
non-normality).

For n = 2 and a Λ that does not commute with A the product stays 2N x 2N, but each
factor :math:`e^{\tau D_k}` is computed from N x N products only: in component-major
order every block :math:`A_{ab} I - \Lambda_{ab} M` of :math:`D_k` is a polynomial in
:math:`M = rL_k + W`, so :math:`D_k` is a 2 x 2 matrix over a commutative algebra and
:math:`e^{X} = f(M) + g(M) X` (Cayley–Hamilton there); f and g come from a Taylor
polynomial (Paterson–Stockmeyer) and scaling and squaring in that representation (see
:func:`pin_env.core.kron2.kron2_factor`). It agrees with ``scipy.linalg.expm`` to about 1e-12 in b; segments
with a Gershgorin width of :math:`\operatorname{Re}\lambda(\tau_k D_k)` above 100,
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

Where it lives
--------------
This module holds the public functions. :func:`pin_env.core.log_rho.log_spectral_radii`
is the seam behind them: one :class:`pin_env.core.plan.SpeedPlan` per call decides the
reduction (:mod:`pin_env.core.reduction`), the kernel (:mod:`pin_env.core.batched`,
:mod:`pin_env.core.kron2`, :mod:`pin_env.core.rank1`, :mod:`pin_env.core.dominant`, or the
sparse path of :mod:`pin_env.core.sparse`), the chunks and the processes; the generators come
from :mod:`pin_env.core.generators`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from pin_env.checks import check_period
from pin_env.core.generators import gain_matrix, general_generators
from pin_env.core.log_rho import log_spectral_radii
from pin_env.core.system import Pinning, SwitchedSystem

__all__ = [
    "log_spectral_radius",
    "monodromy",
    "segment_matrices",
    "spectral_radius",
    "sync_speed",
    "sync_speeds",
]


def segment_matrices(system: SwitchedSystem, pinning: Pinning | None = None) -> np.ndarray:
    r"""Return the segment matrices :math:`D_k = I_N \otimes A - (r L_k + W) \otimes \Lambda`.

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
    w = gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return general_generators(system, w)[0]


def sync_speeds(
    system: SwitchedSystem,
    pinnings: object,
    period: object,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> np.ndarray:
    r"""Compute the synchronization speeds :math:`b = \ln\rho(R)/T` of many pinnings at once.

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
        The result does not depend on it (bit for bit; to rounding, ≤ 1e-13, on the general-Λ
        Arnoldi kernel of :mod:`pin_env.core.pinned_krylov`, whose plan is per chunk).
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
    w = gain_matrix(system, pinnings)
    return log_spectral_radii(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max) / T


def log_spectral_radius(
    system: SwitchedSystem, pinning: Pinning | None, period: object, method: str = "auto", dense_max: int | None = None
) -> float:
    r""":math:`\ln \rho(R)` of the monodromy matrix, finite even where ρ(R) is not a double.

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
    w = gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return float(log_spectral_radii(system, w, T, n_jobs=1, method=method, dense_max=dense_max)[0])


def sync_speed(
    system: SwitchedSystem, pinning: Pinning | None, period: object, method: str = "auto", dense_max: int | None = None
) -> float:
    r"""Compute the synchronization speed :math:`b = \ln \rho(R) / T` (smaller is faster; b < 0 synchronizes).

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
    r""":math:`\rho(R)`; 0.0 or inf only where it truly under- or overflows a double.

    Parameters
    ----------
    system, pinning, period
        As in :func:`log_spectral_radius`.
    """
    with np.errstate(over="ignore", under="ignore"):
        return float(np.exp(log_spectral_radius(system, pinning, period)))


def monodromy(system: SwitchedSystem, pinning: Pinning | None, period: object) -> np.ndarray:
    r"""Return the monodromy matrix :math:`R = e^{f_p T D_p} \cdots e^{f_1 T D_1}`, shape (Nn, Nn).

    The plain ordered product, with no rescaling: its entries may under- or overflow
    for extreme periods or gains. Use :func:`log_spectral_radius` or
    :func:`sync_speed` for the speed.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning or None
        W (None: unpinned).
    period : float
        T; every factor is :math:`e^{f_k T D_k}` as is.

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
