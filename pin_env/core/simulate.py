"""Error trajectories e(t) of the pinned, periodically switched system (the paper's Fig. 3).

The error :math:`e = x - c` of every agent against the reference :math:`\\dot c = A c`
obeys the piecewise-constant linear system

.. math::

    \\dot e = D_k e, \\qquad D_k = I_N \\otimes A - (r L_k + W) \\otimes \\Lambda

while topology k holds, so it is computed *exactly* (up to rounding) by matrix
exponentials: with :math:`E_k = e^{\\tau_k D_k}` and the monodromy
:math:`R = E_p \\cdots E_1`, the error at time :math:`t = mT + s`, s in segment k
starting at :math:`s_k`, is

.. math::

    e(t) = e^{(s - s_k) D_k}\\, E_{k-1} \\cdots E_1\\, R^m\\, e(0).

An ODE solver (``method="ode"``, :func:`scipy.integrate.solve_ivp`, restarted at
every switch) is available as an independent check.

The paper's simulation starts from :math:`x_1(0) = [-2, 5]`, :math:`x_2(0) = [-2, 1]`,
:math:`x_3(0) = [-4, 1]`, :math:`x_4(0) = [-3, 2]` and :math:`c(0) = [1, 1]`
(:data:`PAPER_INITIAL_STATES`, :data:`PAPER_REFERENCE_STATE`); they are the default
for any system with N = 4 agents in :math:`\\mathbb R^2` (the packaged paper examples).
"""

from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pin_env.checks import check_positive_real, short_repr
from pin_env.core.speed import check_period, segment_matrices
from pin_env.core.system import Pinning, SwitchedSystem, as_real_matrix
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "PAPER_INITIAL_STATES",
    "PAPER_REFERENCE_STATE",
    "ErrorTrajectory",
    "decay_rate",
    "initial_error",
    "simulate_errors",
]

#: The paper's initial agent states x_i(0) (rows; paper nodes 1-4 are rows 0-3).
PAPER_INITIAL_STATES = ((-2.0, 5.0), (-2.0, 1.0), (-4.0, 1.0), (-3.0, 2.0))
#: The paper's reference initial state c(0).
PAPER_REFERENCE_STATE = (1.0, 1.0)


def initial_error(system: SwitchedSystem, initial_states: object = None, reference_state: object = None) -> np.ndarray:
    """:math:`e_i(0) = x_i(0) - c(0)`, shape (N, n).

    Parameters
    ----------
    system : SwitchedSystem
    initial_states : array_like, shape (N, n), optional
        :math:`x_i(0)`, one row per agent. Default: the paper's, if N = 4 and n = 2.
    reference_state : array_like, shape (n,), optional
        :math:`c(0)`. Default: the paper's [1, 1] if n = 2, else 0.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> initial_error(load_scenario("paper-system-1").system).tolist()
    [[-3.0, 4.0], [-3.0, 0.0], [-5.0, 0.0], [-4.0, 1.0]]
    """
    N, n = system.num_nodes, system.state_dim
    if initial_states is None:
        if (N, n) != (4, 2):
            raise ValidationError(
                "initial_states", "nothing", f"x(0) of shape ({N}, {n}) (the paper's defaults fit only N = 4, n = 2)"
            )
        x0 = np.array(PAPER_INITIAL_STATES)
    else:
        x0 = as_real_matrix(initial_states, "initial_states", shape=(N, n), square=False)
    if reference_state is None:
        c0 = np.array(PAPER_REFERENCE_STATE) if n == 2 else np.zeros(n)
    else:
        try:
            c0 = np.asarray(reference_state, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ValidationError("reference_state", short_repr(reference_state), f"c(0), {n} real numbers") from None
        if c0.shape != (n,) or not np.all(np.isfinite(c0)):
            raise ValidationError("reference_state", f"an array of shape {c0.shape}", f"c(0), {n} finite reals")
    return x0 - c0[None, :]


#: Memory the per-sample matrices of one simulation may take (bytes); see :func:`max_samples`.
MAX_SAMPLE_BYTES = 2**30


def max_samples(system: SwitchedSystem) -> int:
    """Most sample times :func:`simulate_errors` takes for ``system`` (an (Nn)^2 matrix per sample)."""
    m = system.num_nodes * system.state_dim
    return max(2, MAX_SAMPLE_BYTES // (8 * (m * m + 2 * m)))


def _check_times(times: object, limit: int | None = None) -> np.ndarray:
    if limit is not None and isinstance(times, np.ndarray | list | tuple) and len(times) > limit:
        raise ValidationError("times", f"{len(times)} sample times", f"at most {limit} for this system")
    try:
        t = np.atleast_1d(np.asarray(times, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise ValidationError("times", short_repr(times), "a list of sample times ≥ 0") from None
    if limit is not None and t.size > limit:
        raise ValidationError("times", f"{t.size} sample times", f"at most {limit} for this system")
    if t.ndim != 1 or t.size == 0:
        raise ValidationError("times", f"an array of shape {t.shape}", "a non-empty 1-D list of sample times")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValidationError("times", "a negative, NaN or infinite time", "finite sample times ≥ 0")
    if np.any(np.diff(t) < 0):
        raise ValidationError("times", "unsorted sample times", "non-decreasing sample times")
    return t


@dataclass(frozen=True)
class ErrorTrajectory:
    """Sampled error :math:`e(t)` of one pinning.

    Attributes
    ----------
    times : ndarray, shape (S,)
    errors : ndarray, shape (S, N, n)
        ``errors[s, i]`` is :math:`e_i(t_s) = x_i(t_s) - c(t_s)`.
    pinning : Pinning
    period : float
    method : {"expm", "ode"}
    """

    times: np.ndarray
    errors: np.ndarray
    pinning: Pinning
    period: float
    method: str = "expm"

    @property
    def node_norms(self) -> np.ndarray:
        """:math:`\\|e_i(t)\\|_2` per agent, shape (S, N)."""
        return np.linalg.norm(self.errors, axis=2)

    @property
    def total_norm(self) -> np.ndarray:
        """:math:`\\|e(t)\\|_2` of the stacked error, shape (S,)."""
        return np.linalg.norm(self.errors.reshape(self.times.size, -1), axis=1)

    def decay_rate(self, start_fraction: float = 0.5) -> float:
        """Late-time decay rate of :math:`\\|e(t)\\|` (see :func:`decay_rate`); ≈ b."""
        return decay_rate(self.times, self.total_norm, period=self.period, start_fraction=start_fraction)

    def to_csv(self) -> str:
        """CSV: ``t``, ``norm_node{i}``, ``norm_total``, then ``e{i}_{k}`` (component k of agent i)."""
        S, N, n = self.errors.shape
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(
            [
                "t",
                *(f"norm_node{i}" for i in range(N)),
                "norm_total",
                *(f"e{i}_{k}" for i in range(N) for k in range(n)),
            ]
        )
        for t, norms, total, e in zip(
            self.times, self.node_norms, self.total_norm, self.errors.reshape(S, -1), strict=True
        ):
            writer.writerow(
                [repr(float(t)), *(repr(float(v)) for v in norms), repr(float(total)), *(repr(float(v)) for v in e)]
            )
        return buf.getvalue()


def _simulate_expm(D: np.ndarray, taus: np.ndarray, period: float, times: np.ndarray, e0: np.ndarray) -> np.ndarray:
    p, m, _ = D.shape
    E = scipy.linalg.expm(D * taus[:, None, None])
    prefix = [np.eye(m)]  # E_{k-1} ... E_1 for k = 0..p-1
    for k in range(p - 1):
        prefix.append(E[k] @ prefix[-1])
    R = E[p - 1] @ prefix[-1]
    starts = np.concatenate([[0.0], np.cumsum(taus)[:-1]])
    periods_done = np.floor(times / period).astype(np.int64)
    offsets = times - periods_done * period
    over = offsets >= period  # rounding at a period boundary
    periods_done[over] += 1
    offsets[over] -= period
    offsets = np.maximum(offsets, 0.0)
    seg = np.clip(np.searchsorted(starts, offsets, side="right") - 1, 0, p - 1)
    # error at the start of every period that holds a sample
    unique_m, inverse = np.unique(periods_done, return_inverse=True)
    at_period = np.empty((unique_m.size, m))
    state, done = e0.copy(), 0
    for j, target in enumerate(unique_m):
        if target > done:
            state = np.linalg.matrix_power(R, int(target - done)) @ state
            done = int(target)
        at_period[j] = state
    partial = scipy.linalg.expm(D[seg] * (offsets - starts[seg])[:, None, None])  # (S, m, m)
    within = np.einsum("sij,sj->si", np.stack(prefix)[seg], at_period[inverse])
    return np.einsum("sij,sj->si", partial, within)


def _simulate_ode(
    D: np.ndarray, taus: np.ndarray, period: float, times: np.ndarray, e0: np.ndarray, rtol: float, atol: float
) -> np.ndarray:
    p = taus.size
    starts = np.concatenate([[0.0], np.cumsum(taus)])
    starts[-1] = period
    out = np.empty((times.size, e0.size))
    state = e0.copy()
    j = int(np.searchsorted(times, 0.0, side="right"))  # samples at t = 0
    out[:j] = state
    m = k = 0
    while j < times.size:
        t0, t1 = m * period + starts[k], m * period + starts[k + 1]
        count = int(np.searchsorted(times, t1, side="right")) - j
        t_eval = times[j : j + count]
        if count == 0 or t_eval[-1] < t1:
            t_eval = np.append(t_eval, t1)
        Dk = D[k]
        import scipy.integrate  # on first use: it is slow to import (benchmarks/bench_import.py)

        sol = scipy.integrate.solve_ivp(
            lambda _t, y, M=Dk: M @ y, (t0, t1), state, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol
        )
        if not sol.success:  # pragma: no cover - DOP853 on a linear system
            raise PinEnvError(f"the ODE solver failed on [{t0}, {t1}]: {sol.message}")
        out[j : j + count] = sol.y[:, :count].T
        state = sol.y[:, -1]
        j += count
        k += 1
        if k == p:
            k, m = 0, m + 1
    return out


def simulate_errors(
    system: SwitchedSystem,
    pinning: Pinning,
    period: object,
    times: object,
    initial_states: object = None,
    reference_state: object = None,
    error0: object = None,
    method: str = "expm",
    rtol: float = 1e-10,
    atol: float = 1e-13,
) -> ErrorTrajectory:
    """The error :math:`e(t)` of the pinned switched system at the requested sample times.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning
    period : float
        Switching period T > 0; topology k holds on :math:`[mT + s_k, mT + s_k + f_k T)`.
    times : array_like, shape (S,)
        Non-decreasing sample times ≥ 0 (see :func:`numpy.linspace`).
    initial_states, reference_state : array_like, optional
        :math:`x(0)` (N, n) and :math:`c(0)` (n,); default the paper's (N = 4, n = 2 only),
        see :func:`initial_error`.
    error0 : array_like, shape (N, n), optional
        :math:`e(0)` directly (overrides the two above).
    method : {"expm", "ode"}
        ``"expm"`` (default): exact piecewise matrix exponentials. ``"ode"``:
        :func:`scipy.integrate.solve_ivp` (DOP853, ``rtol``/``atol``), restarted at every
        switch; much slower, for cross-checks.

    Returns
    -------
    ErrorTrajectory
        ``.node_norms`` (S, N), ``.total_norm`` (S,), ``.decay_rate()``.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-system-1").system
    >>> traj = simulate_errors(sys, Pinning.single(1, 5.0), 6.0, np.arange(0, 61, 6.0))
    >>> traj.errors.shape, round(float(traj.total_norm[0]), 4)
    ((11, 4, 2), 8.7178)
    """
    T = check_period(period)
    if not isinstance(pinning, Pinning):
        raise ValidationError("pinning", type(pinning).__name__, "a Pinning")
    t = _check_times(times, max_samples(system))
    if method not in ("expm", "ode"):
        raise ValidationError("method", short_repr(method), '"expm" or "ode"')
    N, n = system.num_nodes, system.state_dim
    if error0 is not None:
        e0 = as_real_matrix(error0, "error0", shape=(N, n), square=False)
    else:
        e0 = initial_error(system, initial_states, reference_state)
    D = segment_matrices(system, pinning)
    taus = system.dwell * T
    with np.errstate(over="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow is reported below, as an error
        try:
            if method == "expm":
                flat = _simulate_expm(D, taus, T, t, e0.reshape(-1))
            else:
                flat = _simulate_ode(
                    D, taus, T, t, e0.reshape(-1), check_positive_real(rtol, "rtol"), check_positive_real(atol, "atol")
                )
        except ValueError as exc:  # scipy's solver refusing a non-finite state
            if isinstance(exc, ValidationError):
                raise
            flat = np.full((t.size, N * n), np.nan)
        norms = np.linalg.norm(flat, axis=1)
    if not np.all(np.isfinite(norms)):
        first = float(t[np.flatnonzero(~np.isfinite(norms))[0]])
        raise PinEnvError(
            f"t_end: the error norm |e(t)| overflows double precision by t = {first:.4g} "
            f"(it grows like exp(b t) with b = ln rho(R)/T > 0); simulate a shorter time span"
        )
    return ErrorTrajectory(times=t, errors=flat.reshape(t.size, N, n), pinning=pinning, period=T, method=method)


def decay_rate(times: object, norms: object, period: float | None = None, start_fraction: float = 0.5) -> float:
    """Least-squares slope of :math:`\\ln\\|e(t)\\|` against t over the late samples.

    For a trajectory of the switched system this tends to the synchronization speed
    :math:`b = \\ln\\rho(R)/T` (the paper's Definition 2) as the window moves out.

    Parameters
    ----------
    times, norms : array_like, shape (S,)
        Sample times (non-decreasing) and positive norms.
    period : float, optional
        If given, the window is shortened to a whole number of periods ending at the
        last sample, which keeps the in-period ripple from biasing the slope.
    start_fraction : float
        The window starts this fraction of the way from the first to the last sample
        (default 0.5: the second half).

    Returns
    -------
    float

    Examples
    --------
    >>> t = np.linspace(0, 10, 11)
    >>> round(decay_rate(t, 3 * np.exp(-0.25 * t)), 12)
    -0.25
    """
    t = _check_times(times)
    y = np.asarray(norms, dtype=float)
    if y.shape != t.shape:
        raise ValidationError("norms", f"an array of shape {y.shape}", f"shape {t.shape}, one per sample time")
    if not np.all(np.isfinite(y)) or np.any(y <= 0):
        raise ValidationError("norms", "a zero, negative or non-finite norm", "positive finite norms")
    frac = float(start_fraction)
    if not 0.0 <= frac < 1.0:
        raise ValidationError("start_fraction", frac, "a fraction in [0, 1)")
    start = t[0] + frac * (t[-1] - t[0])
    if period is not None:
        T = check_period(period)
        whole = np.floor((t[-1] - start) / T + 1e-9)
        if whole >= 1:
            start = t[-1] - whole * T - 1e-9 * T
    sel = t >= start
    if np.count_nonzero(sel) < 2 or np.ptp(t[sel]) == 0:
        raise ValidationError("times", "fewer than two distinct late sample times", "a longer sampled window")
    slope, _ = np.polyfit(t[sel], np.log(y[sel]), 1)
    return float(slope)
