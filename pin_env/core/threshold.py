"""When does the best driver node change with the period? Theorem 3's T0 and the exact switch periods.

Two answers to one question:

* :func:`switch_period_threshold` is the paper's *estimate* (Theorem 3): a period
  :math:`T_0` below which the average system's best node :math:`i_0` is guaranteed to
  stay best. It needs only eigenvalues and norms, no transition matrix.
* :func:`switch_periods` is the *exact* answer: every period in
  :math:`[T_{min}, T_{max}]` at which :math:`\\arg\\min b` changes (the bifurcation
  points of the paper's Fig. 4), and every period at which a candidate's b crosses 0
  (synchronization won or lost), computed from the exact b(T).

Theorem 3
---------
With :math:`\\bar b_i` the average speed (:mod:`pin_env.core.average`) and
:math:`d_i \\ge \\|D_{k,i}\\|` for every topology k, the proof bounds, for the average
winner :math:`i_0` and every rival :math:`j \\ne i_0`,

.. math::

    \\|e_{T,i_0}(T)\\| \\le \\bigl(e^{\\bar b_{i_0} T} + 2(e^{d_{i_0} T} - 1 - d_{i_0} T)\\bigr)\\|e(0)\\|,
    \\qquad
    \\|e_{T,j}(T)\\| \\ge \\bigl(e^{\\bar b_j T} - 2(e^{d_j T} - 1 - d_j T)\\bigr)\\|e(0)\\|,

and :math:`T_0` is the first positive root of

.. math::

    e^{\\bar b_{i_0} T} + 2(e^{d_{i_0} T} - 1 - d_{i_0} T)
    = \\min_{j \\ne i_0} \\bigl[e^{\\bar b_j T} - 2(e^{d_j T} - 1 - d_j T)\\bigr] .

The paper leaves the norm unspecified; pin_env uses the spectral norm,
:math:`d_i = \\max_k \\|D_{k,i}\\|_2` with
:math:`D_{k,i} = I_N \\otimes A - (r L_k + W_i) \\otimes \\Lambda`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pin_env.checks import check_positive_real, short_repr
from pin_env.core.average import _average_log_speeds, single_node_gain_matrix
from pin_env.core.ranking import argmin_lowest_index, tie_tolerance
from pin_env.core.speed import _general_generators
from pin_env.core.sweep import _Evaluator
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError

__all__ = [
    "SpeedZero",
    "Switch",
    "SwitchPeriods",
    "ThresholdEstimate",
    "switch_period_threshold",
    "switch_periods",
]

#: Relative tolerance under which two speeds count as tied in the switch scan (lowest index wins).
SWITCH_TIE_RTOL = 1e-9
#: The scan subdivides an interval no narrower than this (relative width); bisection takes over below.
MIN_SCAN_RWIDTH = 1e-4


def _phi(x: np.ndarray) -> np.ndarray:
    """:math:`e^x - 1 - x` without cancellation (series for |x| < 0.1)."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 0.1
    out = np.empty_like(x)
    xs = x[small]
    term = np.zeros_like(xs)
    for k in range(14, 1, -1):  # Horner: x^2/2! (1 + x/3 (1 + x/4 (...)))
        term = (1.0 + term) * xs / k
    out[small] = term * xs  # x * (x/2 (1 + x/3 ...)) = x^2/2 + x^3/6 + ...
    xl = x[~small]
    with np.errstate(over="ignore"):
        out[~small] = np.expm1(xl) - xl
    return out


@dataclass(frozen=True)
class ThresholdEstimate:
    """Theorem 3's threshold :math:`T_0` and the quantities it is built from.

    Attributes
    ----------
    variant : {"theorem", "remark"}
        Which definition of :math:`\\bar b_i` and :math:`d_i` was used.
    nodes : ndarray of int, shape (K,)
    gains : ndarray, shape (G,)
    average_speeds : ndarray, shape (K, G)
        :math:`\\bar b` of each candidate, as used in the inequality.
    norm_bounds : ndarray, shape (K, G)
        :math:`d` of each candidate.
    winner : Pinning
        :math:`i_0`, the smallest :math:`\\bar b` (ties to the lowest node, then gain).
    threshold : float
        :math:`T_0` (0.0 if the average winner is tied, within a relative 1e-12; inf if the
        bounds never meet).
    rival : Pinning or None
        The j attaining the minimum at :math:`T_0` (None with a single candidate).
    """

    variant: str
    nodes: np.ndarray
    gains: np.ndarray
    average_speeds: np.ndarray
    norm_bounds: np.ndarray
    winner: Pinning
    threshold: float
    rival: Pinning | None

    def candidates(self) -> list[Pinning]:
        """The candidates, node-major (the order of ``average_speeds.ravel()``)."""
        return [Pinning.single(int(i), float(w)) for i in self.nodes for w in self.gains]


def _norm_bounds(system: SwitchedSystem, w: np.ndarray, variant: str) -> tuple[np.ndarray, np.ndarray]:
    """(:math:`\\bar b`, d) for the candidates ``w`` (C, N)."""
    if variant == "theorem":
        D = _general_generators(system, w)  # (C, p, Nn, Nn)
        d = np.linalg.norm(D, ord=2, axis=(-2, -1)).max(axis=1)
        return _average_log_speeds(system, w), d
    c = system.coupling_scalar
    if c is None or c <= 0:
        raise ValidationError(
            "coupling", "a coupling matrix that is not c I with c > 0", "Λ = I (or c I, c > 0) for the Remark's variant"
        )
    idx = np.arange(system.num_nodes)
    M_av = np.broadcast_to(system.r * system.average_laplacian, (w.shape[0], system.num_nodes, system.num_nodes)).copy()
    M_av[:, idx, idx] += w
    bbar = -c * np.linalg.eigvals(M_av).real.min(axis=1)
    M = np.broadcast_to(system.r * system.laplacians, (w.shape[0],) + system.laplacians.shape).copy()
    M[:, :, idx, idx] += w[:, None, :]
    d = c * np.linalg.norm(M, ord=2, axis=(-2, -1)).max(axis=1)
    return bbar, d


def _first_root(bbar: np.ndarray, d: np.ndarray, i0: int) -> tuple[float, int | None]:
    """First T > 0 where the winner's upper bound meets the rivals' lower envelope."""
    rivals = np.array([j for j in range(bbar.size) if j != i0], dtype=int)
    if rivals.size == 0:
        return math.inf, None
    b0, d0, bj, dj = bbar[i0], d[i0], bbar[rivals], d[rivals]

    def lower_envelope(T: float) -> np.ndarray:
        with np.errstate(over="ignore"):
            return np.expm1(bj * T) - 2.0 * _phi(dj * T)

    def gap(T: float) -> float:  # upper bound of i0 minus the lowest rival's lower bound (the 1s cancel)
        with np.errstate(over="ignore", invalid="ignore"):
            return float(np.expm1(b0 * T) + 2.0 * _phi(np.array([d0 * T]))[0] - lower_envelope(T).min())

    if bj.min() - b0 <= tie_tolerance(b0):  # tied average winner: no interval is guaranteed
        return 0.0, int(rivals[argmin_lowest_index(bj)])
    scale = float(max(np.abs(bbar).max(), d.max(), 1e-300))
    T = 1e-9 / scale
    while gap(T) >= 0.0 and T > 1e-300:  # a near-tie: the root is closer to 0
        T /= 16.0
    if not gap(T) < 0.0:  # tied average winner: the bounds separate at once
        return 0.0, int(rivals[int(np.argmin(bj))])
    limit = 700.0 / scale
    prev = T
    while T < limit:
        T = min(T * 1.25, limit)
        value = gap(T)
        if value >= 0.0 or not np.isfinite(value):
            if not np.isfinite(value):  # overflow: back off to the last finite point
                hi = T
                while not np.isfinite(gap(hi)) and hi > prev:
                    hi = prev + 0.5 * (hi - prev)
                T = hi
                if gap(T) < 0.0:
                    prev = T
                    continue
            import scipy.optimize  # on first use: it is slow to import (benchmarks/bench_import.py)

            root = scipy.optimize.brentq(gap, prev, T, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)
            rival = int(rivals[argmin_lowest_index(lower_envelope(root))])
            return float(root), rival
        prev = T
    return math.inf, int(rivals[argmin_lowest_index(lower_envelope(prev))])


def switch_period_threshold(
    system: SwitchedSystem, gains: object = (5.0,), nodes: Sequence[int] | None = None, variant: str = "theorem"
) -> ThresholdEstimate:
    """Theorem 3's estimate :math:`T_0`: below it the average system's best pinning stays best.

    Solves, for the average winner :math:`i_0` and all rivals :math:`j \\ne i_0`,

    .. math::

        e^{\\bar b_{i_0} T} + 2(e^{d_{i_0} T} - 1 - d_{i_0} T)
        = \\min_{j \\ne i_0} \\bigl[e^{\\bar b_j T} - 2(e^{d_j T} - 1 - d_j T)\\bigr]

    for its first positive root (a geometric scan brackets it, then Brent's method).
    The left side minus the right is negative just above 0 because
    :math:`\\bar b_{i_0} < \\bar b_j`, and its :math:`2(\\cdot)` terms make it grow.

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        Gain grid; the candidates are every (node, gain) pair (default ``(5.0,)``).
    nodes : sequence of int, optional
        Candidate nodes (default: all).
    variant : {"theorem", "remark"}
        ``"theorem"`` (default): :math:`\\bar b_i = \\max\\operatorname{Re}\\lambda(\\bar D_i)`
        and :math:`d_i = \\max_k \\|D_{k,i}\\|_2`, the **spectral** norm of
        :math:`D_{k,i} = I_N \\otimes A - (r L_k + W_i) \\otimes \\Lambda` (the paper does not
        name the norm).
        ``"remark"``: the Remark after Theorem 3, for :math:`\\Lambda = I` (the A-free
        system): :math:`\\bar b_i = -\\min\\operatorname{Re}\\lambda(r L_{av} + W_i)` and
        :math:`d_i = \\max_k \\|r L_k + W_i\\|_2`. The paper's Remark writes
        :math:`\\bar b_i = \\rho(r L_{av} + W_i)`, a slip: a spectral radius is ≥ 0 and
        would rank the nodes backwards; the speed of :math:`\\dot e = -(r L_{av} + W_i) e`
        is minus the smallest real part. For :math:`\\Lambda = cI` with c > 0 both are
        scaled by c (c = 1 is the Remark).

    Returns
    -------
    ThresholdEstimate
        ``.threshold`` is :math:`T_0`; ``.winner`` is :math:`i_0`.

    Raises
    ------
    ValidationError
        Bad gains or nodes, an unknown variant, or ``"remark"`` with Λ not c I.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> est = switch_period_threshold(load_scenario("paper-threshold-example").system)
    >>> est.winner, f"{est.threshold:.3e}"
    (Pinning(nodes=(2,), gains=(5.0,)), '3.865e-04')
    """
    if variant not in ("theorem", "remark"):
        raise ValidationError("variant", short_repr(variant), '"theorem" or "remark"')
    w, cand, grid = single_node_gain_matrix(system, gains, nodes)
    bbar, d = _norm_bounds(system, w, variant)
    i0 = argmin_lowest_index(bbar)
    root, rival = _first_root(bbar, d, i0)

    def pin(k: int) -> Pinning:
        a, g = divmod(k, grid.size)
        return Pinning.single(int(cand[a]), float(grid[g]))

    return ThresholdEstimate(
        variant=variant,
        nodes=cand,
        gains=grid,
        average_speeds=bbar.reshape(cand.size, grid.size),
        norm_bounds=d.reshape(cand.size, grid.size),
        winner=pin(i0),
        threshold=root,
        rival=None if rival is None else pin(rival),
    )


@dataclass(frozen=True)
class Switch:
    """The best pinning changes at ``period``: ``before`` is best just below it, ``after`` just above."""

    period: float
    before: Pinning
    after: Pinning

    def to_dict(self) -> dict:
        """``{"period": T, "from": {...}, "to": {...}}``."""
        return {"period": self.period, "from": self.before.to_dict(), "to": self.after.to_dict()}


@dataclass(frozen=True)
class SpeedZero:
    """b of ``pinning`` crosses 0 at ``period``; ``synchronizes_above`` says whether b < 0 just above it."""

    period: float
    pinning: Pinning
    synchronizes_above: bool

    def to_dict(self) -> dict:
        out = self.pinning.to_dict()
        out.update(period=self.period, synchronizes_above=self.synchronizes_above)
        return out


@dataclass(frozen=True)
class SwitchPeriods:
    """Result of :func:`switch_periods`.

    Attributes
    ----------
    t_min, t_max : float
        The scanned range.
    best_at_t_min : Pinning
        The best pinning at ``t_min``.
    switches : tuple of Switch
        Every change of the best pinning, in increasing period.
    zero_crossings : tuple of SpeedZero
        Every period where some candidate's b changes sign, in increasing period.
    evaluations : int
        Number of (period, candidate) speeds computed.
    """

    t_min: float
    t_max: float
    best_at_t_min: Pinning
    switches: tuple[Switch, ...]
    zero_crossings: tuple[SpeedZero, ...]
    evaluations: int


def _argmin_rows(values: np.ndarray) -> np.ndarray:
    """Row-wise argmin with ties (relative :data:`SWITCH_TIE_RTOL`) to the lowest index."""
    best = values.min(axis=1, keepdims=True)
    return np.argmax(values <= best + tie_tolerance(best, SWITCH_TIE_RTOL), axis=1)


def _hidden(f0: np.ndarray, f1: np.ndarray, atol: float) -> np.ndarray:
    """Where f, same-signed at both ends of an interval, could still reach 0 inside it.

    True when both ends are within the largest change of f over this interval and
    its two neighbours: a closing value, or a dip between the ends, could cross 0
    unseen. ``f0``, ``f1``: values at the left and right ends, shape (M-1, C).
    """
    change = np.abs(f1 - f0)
    window = change.copy()
    window[1:] = np.maximum(window[1:], change[:-1])
    window[:-1] = np.maximum(window[:-1], change[1:])
    ends = np.minimum(np.abs(f0), np.abs(f1))
    return ((f0 < 0) == (f1 < 0)) & (window > atol) & (ends < window)


def _needs_refinement(T: np.ndarray, B: np.ndarray, min_rwidth: float) -> np.ndarray:
    """Intervals of the scan (T, b) that could hide a crossing (boolean, shape (M-1,)).

    An interval with the same best pinning at both ends is split if some rival's gap
    to the best could close inside it (:func:`_hidden`); any interval is split if some
    candidate's b could cross 0 and back inside it. Intervals narrower than
    ``min_rwidth`` (relative) are left alone.
    """
    best = _argmin_rows(B)
    left = best[:-1]
    rows = np.arange(B.shape[0] - 1)
    atol = 1e3 * np.finfo(float).eps * (1.0 + np.abs(B).max())
    g0 = B[:-1] - B[rows, left][:, None]  # every candidate's gap to the left end's best
    g1 = B[1:] - B[rows + 1, left][:, None]
    rival = np.ones(g0.shape, dtype=bool)
    rival[rows, left] = False
    gap_close = (best[:-1] == best[1:]) & np.any(rival & _hidden(g0, g1, atol), axis=1)
    zero_close = np.any(_hidden(B[:-1], B[1:], atol), axis=1)
    wide = T[1:] > T[:-1] * (1.0 + min_rwidth)
    return wide & (gap_close | zero_close)


def switch_periods(
    system: SwitchedSystem,
    gains: object = (5.0,),
    t_min: float = 1e-3,
    t_max: float = 10.0,
    nodes: Sequence[int] | None = None,
    rtol: float = 1e-6,
    points_per_decade: int = 40,
    max_evaluations: int = 2_000_000,
) -> SwitchPeriods:
    """Every period in [t_min, t_max] where the best pinning changes, and where any b crosses 0.

    The best pinning is :math:`\\arg\\min b(T)` over the single-node candidates (ties
    within a relative 1e-9 to the lowest node, then gain). The exact b(T)
    (:mod:`pin_env.core.speed`, batched) is scanned on a log grid, refined where the
    gap between the best and a rival (or a candidate's |b|) becomes small compared
    with how fast it changes nearby, down to a relative width of 1e-4; every
    interval whose ends disagree is then bisected (batched) to relative width
    ``rtol``. A crossing is reported at the geometric midpoint of its final bracket.

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        Gain grid (default ``(5.0,)``); candidates are all (node, gain) pairs.
    t_min, t_max : float
        The period range, 0 < t_min < t_max.
    nodes : sequence of int, optional
        Candidate nodes (default: all).
    rtol : float
        Relative width of the final brackets (default 1e-6).
    points_per_decade : int
        Density of the initial log grid (default 40).
    max_evaluations : int
        Safety cap on (period, candidate) evaluations.

    Returns
    -------
    SwitchPeriods

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> res = switch_periods(load_scenario("paper-threshold-example").system, t_max=2.0)
    >>> first = res.switches[0]
    >>> round(first.period, 3), first.before.nodes, first.after.nodes
    (1.557, (2,), (1,))
    """
    lo = check_positive_real(t_min, "t_min")
    hi = check_positive_real(t_max, "t_max")
    if hi <= lo:
        raise ValidationError("t_max", hi, f"a period > t_min = {lo}")
    rtol = check_positive_real(rtol, "rtol")
    if (
        isinstance(points_per_decade, bool)
        or not isinstance(points_per_decade, (int, np.integer))
        or points_per_decade < 2
    ):
        raise ValidationError("points_per_decade", short_repr(points_per_decade), "an integer ≥ 2")
    w, cand, grid = single_node_gain_matrix(system, gains, nodes)
    ev = _Evaluator(system, w)

    def pin(k: int) -> Pinning:
        a, g = divmod(int(k), grid.size)
        return Pinning.single(int(cand[a]), float(grid[g]))

    count = max(3, math.ceil(points_per_decade * math.log10(hi / lo)) + 1)
    T = np.geomspace(lo, hi, count)
    B = ev.grid(T) / T[:, None]
    min_rwidth = max(MIN_SCAN_RWIDTH, rtol)
    while ev.count < max_evaluations:
        refine = _needs_refinement(T, B, min_rwidth)
        if not np.any(refine):
            break
        mids = np.sqrt(T[:-1][refine] * T[1:][refine])
        Bm = ev.grid(mids) / mids[:, None]
        order = np.argsort(np.concatenate([T, mids]), kind="stable")
        T = np.concatenate([T, mids])[order]
        B = np.concatenate([B, Bm])[order]

    best = _argmin_rows(B)
    switches: list[Switch] = []
    # brackets: (lo, hi, from-candidate, hi-end candidate)
    brackets = [(T[i], T[i + 1], int(best[i]), int(best[i + 1])) for i in np.flatnonzero(best[:-1] != best[1:])]
    while brackets:
        los = np.array([b[0] for b in brackets])
        his = np.array([b[1] for b in brackets])
        froms = np.array([b[2] for b in brackets])
        ends = [(b[1], b[3]) for b in brackets]
        his_best = np.array([b[3] for b in brackets])
        while True:
            active = his > los * (1.0 + rtol)
            if not np.any(active):
                break
            mids = np.sqrt(los[active] * his[active])
            winner = _argmin_rows(ev.grid(mids) / mids[:, None])
            keep = winner == froms[active]
            idx = np.flatnonzero(active)
            los[idx[keep]] = mids[keep]
            his[idx[~keep]] = mids[~keep]
            his_best[idx[~keep]] = winner[~keep]
        brackets = []
        for k in range(los.size):
            switches.append(Switch(float(np.sqrt(los[k] * his[k])), pin(froms[k]), pin(his_best[k])))
            end_T, end_best = ends[k]
            if his_best[k] != end_best:  # another change between this one and the scan point
                brackets.append((his[k], end_T, int(his_best[k]), end_best))
    switches.sort(key=lambda s: s.period)

    zeros: list[SpeedZero] = []
    rows, cols = np.nonzero((B[:-1] < 0) != (B[1:] < 0))
    if rows.size:
        zlo, zhi = T[rows].copy(), T[rows + 1].copy()
        neg_lo = B[rows, cols] < 0
        while True:
            active = zhi > zlo * (1.0 + rtol)
            if not np.any(active):
                break
            mids = np.sqrt(zlo[active] * zhi[active])
            neg = ev.pairs(mids, cols[active]) < 0
            idx = np.flatnonzero(active)
            like_lo = neg == neg_lo[active]
            zlo[idx[like_lo]] = mids[like_lo]
            zhi[idx[~like_lo]] = mids[~like_lo]
        for k in range(rows.size):
            zeros.append(SpeedZero(float(np.sqrt(zlo[k] * zhi[k])), pin(cols[k]), bool(not neg_lo[k])))
        zeros.sort(key=lambda z: (z.period, z.pinning.nodes, z.pinning.gains))
    return SwitchPeriods(
        t_min=lo,
        t_max=hi,
        best_at_t_min=pin(best[0]),
        switches=tuple(switches),
        zero_crossings=tuple(zeros),
        evaluations=ev.count,
    )
