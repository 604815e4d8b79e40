r"""ln ρ(R) with full relative accuracy when the period map is close to the identity (small T).

For a small period every factor :math:`e^{\tau_k G_k}` is close to :math:`I`, so is
:math:`R`, and :math:`\ln\rho(R) \approx T\,\bar b` is a tiny number; forming
:math:`R` and taking :math:`\ln\rho(R)` loses about :math:`10^{-16}/T` of relative
accuracy in :math:`b = \ln\rho(R)/T` (the rounding of :math:`1 + T\bar b`). Here
:math:`R - I` is formed directly instead, scaled by :math:`1/s` with
:math:`s = \sum_k \tau_k` (= T):

.. math::

    Y_k = \frac{e^{\tau_k G_k} - I}{s} = \frac{\tau_k}{s} G_k\,\varphi_1(\tau_k G_k),
    \qquad \varphi_1(X) = \sum_{j \ge 0} \frac{X^j}{(j+1)!},

(a Taylor polynomial of :math:`\varphi_1` after scaling :math:`X` down by
:math:`2^{j}`, then j doublings :math:`E \leftarrow E^2 + 2E` of
:math:`E = e^X - I`, which never forms :math:`I + E`), and the product by

.. math::

    \Sigma \leftarrow Y_k + \Sigma + s\,Y_k \Sigma ,
    \qquad \Sigma = (R - I)/s .

The eigenvalues of :math:`R` are :math:`1 + s\nu` for the eigenvalues :math:`\nu` of
:math:`\Sigma`, so

.. math::

    \ln\rho(R) = \max_\nu \tfrac12 \operatorname{log1p}\bigl(2 s \operatorname{Re}\nu
    + s^2 |\nu|^2\bigr),

which keeps the relative accuracy of :math:`\nu` (backward-stable eigenvalues of
:math:`\Sigma`: about :math:`10^{-16}\,\kappa\,\|\Sigma\|` absolute) for every
:math:`T`. As :math:`T \to 0`, :math:`\Sigma \to \sum_k f_k G_k` and
:math:`b \to \bar b`, the speed of the average system (:mod:`pin_env.core.average`).

:mod:`pin_env.core.speed` uses this for every candidate whose total exponent
:math:`\sum_k \|\tau_k G_k\|_1` is at most :data:`NEAR_IDENTITY_NORM`, where it is at
least as accurate as the scaled product (which has an absolute error of a few ulps in
:math:`\ln\rho`, i.e. about :math:`10^{-16}/T` in b); above it :math:`R` is far enough
from :math:`I` for the scaled product, except in stiff cases (a huge gain, a slow dominant
mode: :func:`stiff`), which are recomputed here when no factor grows by more than
:math:`e^{2}` (:data:`STIFF_MAX_GROWTH`; decaying modes, however fast, are harmless here).
"""

from __future__ import annotations

import numpy as np

from pin_env.core.taylor import scaling_squarings
from pin_env.errors import PinEnvError

__all__ = ["NEAR_IDENTITY_NORM", "STIFF_MAX_GROWTH", "STIFF_RATIO", "log_rho_near_identity", "near_identity", "stiff"]

#: Candidates with sum_k ||tau_k G_k||_1 at most this use :func:`log_rho_near_identity`.
NEAR_IDENTITY_NORM = 1.0
#: ... and so do those whose exponents exceed |ln rho(R)| by more than this factor (:func:`stiff`).
STIFF_RATIO = 1e4
#: The Taylor polynomial of phi_1 is used on matrices of 1-norm at most this (then doublings) ...
_PHI_THETA = 0.25
#: ... with this degree: the remainder 0.25^12/13! is below 2^-53 relative.
_PHI_DEGREE = 11
#: A stiff candidate is recomputed only if sum_k max(mu_inf(tau_k G_k), 0) is at most this (no factor grows much).
STIFF_MAX_GROWTH = 2.0


def near_identity(G: np.ndarray, taus: np.ndarray) -> np.ndarray:
    r"""Which candidates of ``G`` (C, p, m, m) have :math:`\sum_k \|\tau_k G_k\|_1` ≤ :data:`NEAR_IDENTITY_NORM`.

    Parameters
    ----------
    G : numpy.ndarray
        Generators, shape (C, p, m, m) (a sparse matrix for the sparse path).
    taus : numpy.ndarray, shape (p,)
        Segment durations :math:`\tau_k = f_k T`.
    """
    norms = np.abs(G).sum(axis=2).max(axis=2)  # (C, p): 1-norms of G_k
    return (norms * np.asarray(taus)[None, :]).sum(axis=1) <= NEAR_IDENTITY_NORM


def stiff(norm_total: np.ndarray, log_rho: np.ndarray) -> np.ndarray:
    r"""Where a scaled-product result ``log_rho`` is too close to 0 for the size of the exponents.

    The scaled product has an absolute error of about :math:`10^{-16}\sum_k\|\tau_k G_k\|`
    (times a modest factor) in :math:`\ln\rho(R)`: with a huge gain and a slow dominant
    mode (:math:`|\ln\rho(R)| \ll \|\tau G\|`) that costs relative accuracy although
    R is near the identity in the dominant direction. True where ``norm_total`` exceeds
    :data:`STIFF_RATIO` ``* |log_rho|`` and :math:`|\ln\rho| \le 1`; such candidates are
    recomputed with :func:`log_rho_near_identity` when no factor can grow much (see
    :func:`pin_env.core.speed` notes).

    Parameters
    ----------
    norm_total : numpy.ndarray, shape (C,)
        :math:`\sum_k \|\tau_k G_k\|_1` per candidate.
    log_rho : numpy.ndarray, shape (C,)
        ln ρ(R) per candidate.
    """
    log_rho = np.asarray(log_rho)
    return (np.asarray(norm_total) > STIFF_RATIO * np.abs(log_rho)) & (np.abs(log_rho) <= 1.0)


def _scaled_expm1(G: np.ndarray, tau: float, scale: float) -> np.ndarray:
    r""":math:`(e^{\tau G} - I)/s` for a stack G (C, m, m), s = ``scale``, never forming :math:`e^{\tau G}`.

    The number of squarings is chosen per matrix (by its own norm), so each slice of the
    result is the same whatever else is in the stack (sharded and batched runs agree bit for bit).
    """
    C, m, _ = G.shape
    norms = tau * np.abs(G).sum(axis=1).max(axis=1) if G.size else np.zeros(C)
    doublings = np.zeros(C, dtype=int)
    big = norms > _PHI_THETA
    doublings[big] = scaling_squarings(norms[big], _PHI_THETA)
    if not big.any():
        return _scaled_expm1_squarings(G, tau, scale, 0)
    out = np.empty(G.shape, dtype=np.result_type(G.dtype, float))
    for d in np.unique(doublings):
        rows = doublings == d
        out[rows] = _scaled_expm1_squarings(G[rows], tau, scale, int(d))
    return out


def _scaled_expm1_squarings(G: np.ndarray, tau: float, scale: float, doublings: int) -> np.ndarray:
    """:func:`_scaled_expm1` of a stack with a fixed number of squarings."""
    m = G.shape[-1]
    h = tau / 2.0**doublings
    X = h * G
    eye = np.eye(m, dtype=G.dtype)
    phi = eye + X / (_PHI_DEGREE + 1)  # Horner: phi_1(X) = I + X/2 (I + X/3 (...))
    for j in range(_PHI_DEGREE, 1, -1):
        phi = eye + (X @ phi) / j
    Y = (h / scale) * (G @ phi)  # (e^X - I)/s
    for _ in range(doublings):  # E(2X) = E^2 + 2E, in units of s
        Y = (scale * Y) @ Y + 2.0 * Y  # scale first: Y alone may be huge
    return Y


def log_rho_near_identity(G: np.ndarray, taus: np.ndarray) -> np.ndarray:
    r""":math:`\ln\rho(e^{\tau_p G_p} \cdots e^{\tau_1 G_1})` through :math:`R - I` (module notes).

    Accurate to about :math:`10^{-16}\kappa\|\bar G\|/|\bar b|` relative in
    :math:`\ln\rho(R)/T` however small T is; meant for
    :math:`\sum_k\|\tau_k G_k\|_1 \lesssim 1` (see :func:`near_identity`), where it
    costs about as much as the exponentials.

    Parameters
    ----------
    G : ndarray, shape (C, p, m, m), real or complex
        Generators :math:`G_k` of every candidate.
    taus : ndarray, shape (p,)
        Dwell times :math:`\tau_k = f_k T > 0`.

    Returns
    -------
    ndarray, shape (C,)

    Examples
    --------
    >>> G = np.array([[[[-1.0, 1.0], [0.0, -2.0]]]])
    >>> float(log_rho_near_identity(G, np.array([1e-12]))[0] / 1e-12)   # tends to max Re eig = -1
    -1.0
    """
    G = np.asarray(G)
    taus = np.asarray(taus, dtype=float)
    C, p, m, _ = G.shape
    scale = float(taus.sum())
    if not scale > 0:
        raise PinEnvError("the dwell times sum to zero: ln rho(R) of a zero period is not defined")
    sigma = _scaled_expm1(G[:, 0], float(taus[0]), scale)
    for k in range(1, p):
        Y = _scaled_expm1(G[:, k], float(taus[k]), scale)
        sigma = Y + sigma + (scale * Y) @ sigma  # scale first: Y @ sigma may overflow
    if not np.all(np.isfinite(sigma)):
        raise PinEnvError("R - I of the period map is not finite in double precision; the inputs are too extreme")
    nu = np.linalg.eigvals(sigma)  # eigenvalues of R are 1 + s nu
    with np.errstate(divide="ignore", invalid="ignore"):
        x = 2.0 * scale * nu.real + (scale * np.abs(nu)) ** 2
        values = 0.5 * np.log1p(x)
    out = values.max(axis=1)
    if not np.all(np.isfinite(out)):
        raise PinEnvError(
            "the period map R is numerically singular near the identity; "
            "the inputs are too extreme for double precision"
        )
    return out
