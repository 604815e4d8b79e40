"""Speed against period: b_i(T) for every candidate on a grid of periods.

The analog of the paper's Figs 2 and 4. Every (period, candidate) pair is one
ordered product :math:`R = e^{f_p T D_p} \\cdots e^{f_1 T D_1}`; since
:math:`e^{f_k T D_k} = e^{f_k (T D_k)}`, the whole grid is one batch of the core's
robust product kernel (:mod:`pin_env.core.speed`) with generators :math:`T D_k`
and times :math:`f_k`, so a sweep costs a few batched ``expm`` calls, not one call
per period.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pin_env.checks import check_positive_real, short_repr
from pin_env.core.average import single_node_gain_matrix
from pin_env.core.backends import Backend, map_shards, using_backend
from pin_env.core.ranking import tie_tolerance
from pin_env.core.speed import (
    _CHUNK_BYTES,
    _blas_one_thread,
    _check_exponent_range,
    _general_generators,
    _log_rho_products,
    _reduced_generators,
)
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError

__all__ = [
    "SpeedSweep",
    "log_radius_grid",
    "period_grid",
    "speed_sweep",
]


#: Most periods a sweep evaluates (checked before anything is allocated).
MAX_PERIODS = 100_000


def check_periods(periods: object, field: str = "periods") -> np.ndarray:
    """Validate a 1-D, non-empty array of at most :data:`MAX_PERIODS` periods T > 0."""
    try:
        arr = np.atleast_1d(np.asarray(periods, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise ValidationError(field, short_repr(periods), "a list of periods T > 0") from None
    if arr.size > MAX_PERIODS:
        raise ValidationError(field, f"{arr.size} periods", f"at most {MAX_PERIODS}")
    if arr.ndim != 1 or arr.size == 0:
        raise ValidationError(field, f"an array of shape {arr.shape}", "a non-empty 1-D list of periods T > 0")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        bad = arr[~(np.isfinite(arr) & (arr > 0))][0]
        raise ValidationError(field, f"a period {bad!r}", "finite periods T > 0")
    return arr


def period_grid(start: float, stop: float, count: int, log: bool = False) -> np.ndarray:
    """``count`` periods from ``start`` to ``stop`` (both included), linear or log-spaced.

    Examples
    --------
    >>> period_grid(0.1, 10, 3, log=True).tolist()
    [0.1, 1.0, 10.0]
    """
    lo = check_positive_real(start, "periods start")
    hi = check_positive_real(stop, "periods stop")
    if hi < lo:
        raise ValidationError("periods stop", hi, f"a value ≥ start = {lo}")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 1 <= count <= MAX_PERIODS:
        raise ValidationError(
            "periods count", count if abs(count) < 10**30 else "a huge integer", f"an integer from 1 to {MAX_PERIODS}"
        )
    if count == 1:
        return np.array([lo])
    return np.geomspace(lo, hi, count) if log else np.linspace(lo, hi, count)


class _Evaluator:
    """Batched :math:`\\ln\\rho(R)` of fixed candidates at arbitrary periods.

    Builds the generators :math:`D_k` (or, for :math:`\\Lambda = cI`, the reduced
    :math:`-c(rL_k + W)`) once; each call scales them by the periods and runs the
    core's robust product kernel on the whole batch, with one BLAS thread: the batches
    are many small products, where BLAS threads only contend (on a loaded 2-core machine
    a 400 x 4 sweep took 5-14 s instead of 0.13 s without the limit).
    """

    def __init__(self, system: SwitchedSystem, w: np.ndarray):
        c = system.coupling_scalar
        if c is not None:
            self.G = _reduced_generators(system, w, c)
            self.a_max = float(np.linalg.eigvals(system.A).real.max())
        else:
            self.G = _general_generators(system, w)
            self.a_max = 0.0
        self.system = system
        self.w = w
        self.dwell = system.dwell
        self.count = 0  # (period, candidate) pairs evaluated
        C, p, m, _ = self.G.shape
        self._step = max(1, _CHUNK_BYTES // (3 * p * m * m * 8))

    @property
    def num_candidates(self) -> int:
        return self.G.shape[0]

    def pairs(self, periods: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """ln ρ(R) of candidate ``candidates[j]`` at ``periods[j]``, shape (J,)."""
        periods = np.asarray(periods, dtype=float)
        candidates = np.asarray(candidates, dtype=int)
        if periods.size:
            _check_exponent_range(self.system, self.w, self.dwell * periods.max())
        out = np.empty(periods.size)
        _, p, m, _ = self.G.shape

        def run() -> None:
            for start in range(0, periods.size, self._step):
                Ts = periods[start : start + self._step]
                X = Ts[:, None, None, None] * self.G[candidates[start : start + self._step]]
                out[start : start + self._step] = _log_rho_products(X, self.dwell)

        with _blas_one_thread():
            run()
        self.count += periods.size
        return out + periods * self.a_max

    def grid(self, periods: np.ndarray) -> np.ndarray:
        """ln ρ(R) of every candidate at every period, shape (M, C)."""
        periods = np.asarray(periods, dtype=float)
        C = self.num_candidates
        flat = self.pairs(np.repeat(periods, C), np.tile(np.arange(C), periods.size))
        return flat.reshape(periods.size, C)


def log_radius_grid(system: SwitchedSystem, w: np.ndarray, periods: np.ndarray) -> np.ndarray:
    """:math:`\\ln\\rho(R)` for every period and candidate W diagonal, batched.

    Parameters
    ----------
    system : SwitchedSystem
    w : ndarray, shape (C, N)
        Diagonals of W, one per candidate.
    periods : ndarray, shape (M,)
        Periods T > 0 (not validated here; see :func:`speed_sweep`).

    Returns
    -------
    ndarray, shape (M, C)
        Agrees with :func:`pin_env.core.speed.log_spectral_radius` to rounding.
    """
    return _Evaluator(system, np.asarray(w, dtype=float)).grid(periods)


@dataclass(frozen=True)
class SpeedSweep:
    """b of every single-node candidate on a grid of periods.

    Attributes
    ----------
    periods : ndarray, shape (M,)
    nodes : ndarray of int, shape (K,)
    gains : ndarray, shape (G,)
    log_radius : ndarray, shape (M, K, G)
        :math:`\\ln\\rho(R)` at ``periods[t]`` with node ``nodes[a]`` pinned at gain ``gains[g]``.
    """

    periods: np.ndarray
    nodes: np.ndarray
    gains: np.ndarray
    log_radius: np.ndarray

    @property
    def speeds(self) -> np.ndarray:
        """b = ln ρ(R)/T, shape (M, K, G)."""
        return self.log_radius / self.periods[:, None, None]

    def best_indices(self) -> np.ndarray:
        """(node position, gain position) of the smallest b at each period, shape (M, 2); ties to the lowest."""
        flat = self.speeds.reshape(self.periods.size, -1)
        best = flat.min(axis=1, keepdims=True)
        k = np.argmax(flat <= best + tie_tolerance(best), axis=1)
        return np.stack(np.divmod(k, self.gains.size), axis=1)

    def best(self) -> list[Pinning]:
        """The best single-node pinning at each period."""
        return [Pinning.single(int(self.nodes[a]), float(self.gains[g])) for a, g in self.best_indices()]

    def labels(self) -> list[str]:
        """Column names of the candidates, node-major: ``b_node0_gain5``."""
        return [f"b_node{int(i)}_gain{w:g}" for i in self.nodes for w in self.gains]

    def to_csv(self) -> str:
        """CSV text: a ``period`` column, then one column of b per candidate (see :meth:`labels`)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(["period", *self.labels()])
        flat = self.speeds.reshape(self.periods.size, -1)
        for T, row in zip(self.periods, flat, strict=True):
            writer.writerow([repr(float(T)), *(repr(float(b)) for b in row)])
        return buf.getvalue()

    def to_dict(self) -> dict:
        """Plain-JSON form: periods, candidates (node-major) and speeds[t][candidate]."""
        return {
            "periods": self.periods.tolist(),
            "candidates": [{"nodes": [int(i)], "gains": [float(w)]} for i in self.nodes for w in self.gains],
            "speeds": self.speeds.reshape(self.periods.size, -1).tolist(),
        }


def speed_sweep(
    system: SwitchedSystem,
    periods: object,
    gains: object = (5.0,),
    nodes: Sequence[int] | None = None,
    backend: str | Backend | None = None,
    shards: int | None = None,
    on_done=None,
) -> SpeedSweep:
    """b_i(T) for every single-node candidate and gain on a grid of periods.

    Parameters
    ----------
    system : SwitchedSystem
    periods : array_like, shape (M,)
        Periods T > 0 (any order; see :func:`period_grid`).
    gains : float or sequence of float
        Gain grid (default ``(5.0,)``).
    nodes : sequence of int, optional
        Candidate nodes (default: all).
    backend : {"serial", "processes", "ray"} or Backend, optional
        Shard the periods as tasks of this :mod:`pin_env.core.backends` backend (default:
        in this process); ``shards`` tasks (default: 4 per parallel slot), ``on_done()``
        after each. The speeds are bit-for-bit the same.

    Returns
    -------
    SpeedSweep
        ``sweep.speeds[t, a, g]`` is b at ``periods[t]`` for node ``nodes[a]`` at gain ``gains[g]``.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sw = speed_sweep(load_scenario("paper-system-1").system, [1.0, 6.0])
    >>> np.round(sw.speeds[1, :, 0], 4)
    array([ 0.0888, -0.143 , -0.0357, -0.0541])
    >>> sw.best()[1]
    Pinning(nodes=(1,), gains=(5.0,))
    """
    T = check_periods(periods)
    w, cand, grid = single_node_gain_matrix(system, gains, nodes)
    if backend is None:
        log_rho = log_radius_grid(system, w, T)
    else:
        with using_backend(backend) as runner:
            log_rho = np.concatenate(
                map_shards(runner, log_radius_grid, T.size, lambda a, b: (system, w, T[a:b]), shards, on_done)
            )
    log_rho = log_rho.reshape(T.size, cand.size, grid.size)
    return SpeedSweep(periods=T, nodes=cand, gains=grid, log_radius=log_rho)
