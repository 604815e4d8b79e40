r"""The one seam of the core: :math:`\ln\rho(R)` of many candidates, whatever the kernel.

:func:`log_spectral_radii` is the package-internal function behind every speed of
pin_env: :func:`~pin_env.core.speed.sync_speeds`, the rankings of
:mod:`pin_env.core.ranking`, the sweeps of :mod:`pin_env.core.sweep`, the thresholds of
:mod:`pin_env.core.threshold` and the screening of :mod:`pin_env.core.screening` all call
it. It makes one :class:`~pin_env.core.plan.SpeedPlan` (reduction, kernel, chunks,
processes: :func:`~pin_env.core.plan.plan_for`) and runs it: the sparse path
(:mod:`pin_env.core.sparse`), or the dense kernels (:mod:`pin_env.core.batched`,
:mod:`pin_env.core.pinned_krylov`, :mod:`pin_env.core.kron2`, :mod:`pin_env.core.rank1`,
:mod:`pin_env.core.dominant`) in this process or over the worker processes of
:mod:`pin_env.core.parallel`.

With an array of periods (one per candidate row) it evaluates (period, candidate) pairs in
one batch of the plain product kernel: the batched form of the sweeps and thresholds.

Examples
--------
>>> from pin_env.scenarios import load_scenario
>>> import numpy as np
>>> system = load_scenario("paper-system-1").system
>>> np.round(log_spectral_radii(system, np.eye(4) * 5.0, 6.0) / 6.0, 4)
array([ 0.0888, -0.143 , -0.0357, -0.0541])
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pin_env.checks import check_period
from pin_env.core import batched
from pin_env.core.dominant import log_rho_products
from pin_env.core.generators import check_exponent_range, general_generators, reduced_generators
from pin_env.core.kron2 import log_rho_kron2
from pin_env.core.parallel import map_tasks, one_blas_thread
from pin_env.core.pinned_krylov import log_rho_single_node_krylov
from pin_env.core.plan import CHUNK_BYTES, SpeedPlan, plan_for
from pin_env.core.rank1 import log_rho_reduced_rank1, single_node_candidates
from pin_env.core.sparse import SPARSE_TOL, SparseSwitchedSystem, sparse_log_rho_batch
from pin_env.core.system import SwitchedSystem

__all__ = ["log_spectral_radii", "run_plan"]


def _generators(plan: SpeedPlan, w: np.ndarray, lam: complex | None) -> np.ndarray:
    """Return the m x m generators of one problem of ``plan`` for the candidates ``w``: (C, p, m, m)."""
    if lam is None:
        return general_generators(plan.system, w)
    return reduced_generators(plan.system, w, lam)


def _dense_chunk(plan: SpeedPlan, w: np.ndarray, taus: np.ndarray, period: float) -> np.ndarray:
    """Compute ln ρ(R) of one chunk of candidates by the plan's dense kernel."""
    if plan.kernel == "krylov":  # NaN where declined: those go to the kernel it replaces
        out = log_rho_single_node_krylov(plan.system, w, taus)
        rest = np.isnan(out)
        if rest.any():
            out[rest] = _dense_chunk(replace(plan, kernel=plan.fallback), w[rest], taus, period)
        return out
    if plan.kernel == "kron2":
        return log_rho_kron2(plan.system, w, taus)
    out = np.full(w.shape[0], -np.inf)
    single = single_node_candidates(w) if plan.kernel == "rank1" else None
    for lam, alpha in plan.problems:
        if single is not None:
            value = log_rho_reduced_rank1(plan.system, w, taus, lam, single[0], single[1])
        else:
            value = log_rho_products(_generators(plan, w, lam), taus)
        np.maximum(out, value + period * alpha, out=out)
    return out


def _dense(plan: SpeedPlan, w: np.ndarray, period: float) -> np.ndarray:
    """Compute ln ρ(R) of the candidates ``w`` by the plan's dense kernel, chunk by chunk."""
    taus = plan.system.dwell * period
    out = np.empty(w.shape[0])
    for start in range(0, w.shape[0], plan.chunk):
        out[start : start + plan.chunk] = _dense_chunk(plan, w[start : start + plan.chunk], taus, period)
    return out


def run_plan(plan: SpeedPlan, w: np.ndarray, period: float) -> np.ndarray:
    """Compute ln ρ(R) of the candidates ``w`` in this process, one BLAS thread (the body of every worker task).

    The batched kernels first where the plan says so; the candidates they decline, and
    everything else, go to the plan's dense kernel.

    Parameters
    ----------
    plan : SpeedPlan
        From :func:`~pin_env.core.plan.plan_for` (a dense kernel).
    w : numpy.ndarray, shape (C, N)
        W diagonals.
    period : float
        T, already validated.

    Returns
    -------
    numpy.ndarray, shape (C,)
    """
    with one_blas_thread():  # always: a second BLAS thread only adds latency at these sizes
        if not plan.batched:
            return _dense(plan, w, period)
        out = batched.small_system_log_rho(plan.source, w, period)
        rest = np.isnan(out)
        if rest.any():
            out[rest] = _dense(plan, w[rest], period)
        return out


def _pairs(plan: SpeedPlan, w: np.ndarray, periods: np.ndarray) -> np.ndarray:
    """Compute ln ρ(R) of candidate ``w[j]`` at ``periods[j]`` by the plain product kernel, batched over j."""
    if not periods.size:
        return np.empty(0)
    check_exponent_range(plan.source, w, plan.source.dwell * periods.max())
    p, m = plan.system.num_topologies, plan.size
    step = max(1, CHUNK_BYTES // (3 * p * m * m * 8))
    out = np.full(periods.size, -np.inf)
    with one_blas_thread():  # the batches are many small products, where BLAS threads only contend
        for lam, alpha in plan.problems:
            for start in range(0, periods.size, step):
                Ts = periods[start : start + step]
                X = Ts[:, None, None, None] * _generators(plan, w[start : start + step], lam)
                value = log_rho_products(X, plan.system.dwell) + Ts * alpha
                np.maximum(out[start : start + step], value, out=out[start : start + step])
    return out


def log_spectral_radii(
    system: SwitchedSystem | SparseSwitchedSystem | SpeedPlan,
    w: np.ndarray,
    period: float | np.ndarray,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> np.ndarray:
    r""":math:`\ln\rho(R)` for the W diagonals ``w``, by the dense or the sparse path.

    Parameters
    ----------
    system : SwitchedSystem, SparseSwitchedSystem or SpeedPlan
        The system, or a plan made for it by :func:`~pin_env.core.plan.plan_for` (reused
        across calls, e.g. the bisections of :mod:`pin_env.core.threshold`).
    w : numpy.ndarray, shape (C, N)
        W diagonals, one per candidate (validated: :func:`pin_env.core.generators.gain_matrix`).
    period : float or numpy.ndarray of shape (C,)
        T > 0; an array gives each row of ``w`` its own period (validated by the caller),
        evaluated as (period, candidate) pairs by the plain product kernel of the dense path.
    n_jobs : int, optional
        Worker processes (None: by the plan's cost model). The result does not depend on it, bit for
        bit, except on the general-Λ Arnoldi kernel (:mod:`pin_env.core.pinned_krylov`), whose
        batch plan depends on the candidates of a chunk: there it agrees to rounding (≤ 1e-13).
    method, dense_max
        The path ("auto", "dense" or "sparse") and the size threshold of "auto", as in
        :func:`pin_env.core.speed.sync_speeds`.

    Returns
    -------
    numpy.ndarray, shape (C,)
        ln ρ(R) of each candidate; finite.
    """
    w = np.asarray(w, dtype=float)
    if np.ndim(period) == 1:
        plan = system if isinstance(system, SpeedPlan) else plan_for(system, w, 1, "dense")
        return _pairs(plan, w, np.asarray(period, dtype=float))
    period = check_period(period)
    plan = system if isinstance(system, SpeedPlan) else plan_for(system, w, n_jobs, method, dense_max)
    if plan.kernel == "sparse":
        return sparse_log_rho_batch(plan.system, w, period, SPARSE_TOL, n_jobs=n_jobs, groups=plan.groups)
    check_exponent_range(plan.source, w, plan.source.dwell * period)
    if plan.jobs == 1:
        return run_plan(plan, w, period)
    pieces = np.array_split(np.arange(w.shape[0]), min(w.shape[0], 4 * plan.jobs))
    return np.concatenate(map_tasks(run_plan, [(plan, w[rows], period) for rows in pieces], plan.jobs))
