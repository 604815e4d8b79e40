"""Driver-node ranking: which node(s), with what gain, give the smallest b.

The most influential driver node at gain w is the node whose pinning gives the
**smallest** synchronization speed b (the fastest decay). The paper's Definition 3
writes "largest b"; its text and figures mean the smallest, and so does pin_env.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from pin_env.checks import check_gains, check_nodes, check_period, check_positive_real, short_repr
from pin_env.core import batched
from pin_env.core import plan as core_plan
from pin_env.core.backends import Backend, map_shards, using_backend
from pin_env.core.batched import batched_size, candidate_stack, single_node_log_rho, stacked_log_rho
from pin_env.core.generators import check_exponent_range
from pin_env.core.log_rho import log_spectral_radii
from pin_env.core.parallel import resolve_n_jobs
from pin_env.core.sparse import use_dense
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError

__all__ = [
    "MAX_EXACT_SUBSETS",
    "TIE_RTOL",
    "PinningSetResult",
    "Ranking",
    "best_pinning_set",
    "optimal_gain",
    "rank_many",
    "rank_pinnings",
    "tie_tolerance",
]

#: Ties: two speeds within this relative distance count as equal (lowest index wins).
TIE_RTOL = 1e-12
#: best_pinning_set enumerates all k-subsets up to this many; beyond it, it is greedy.
MAX_EXACT_SUBSETS = 5000


def tie_tolerance(best: object, rtol: float = TIE_RTOL) -> np.ndarray:
    """How far above the smallest speed ``best`` a value still ties with it: ``rtol * |best|``.

    Relative in b (equivalently in ln ρ(R) = b T at one period), so it means the same at
    every period: an absolute floor would make every candidate tie once T b is tiny.

    Parameters
    ----------
    best : float or array_like
        The smallest value(s).
    rtol : float
        Relative tolerance.
    """
    return rtol * np.abs(np.asarray(best, dtype=float))


def argmin_lowest_index(values: np.ndarray, rtol: float = TIE_RTOL) -> int:
    """Index of the smallest value, ties (within ``rtol`` relative, :func:`tie_tolerance`) to the lowest index.

    Parameters
    ----------
    values : array_like
        The values.
    rtol : float
        Relative tolerance.
    """
    flat = np.asarray(values, dtype=float).ravel()
    best = flat.min()
    return int(np.flatnonzero(flat <= best + tie_tolerance(best, rtol))[0])


@dataclass(frozen=True)
class Ranking:
    r"""Speeds of every single-node candidate at one period.

    Parameters
    ----------
    period : float
        T.
    nodes : ndarray of int, shape (K,)
        Candidate nodes (0-based).
    gains : ndarray, shape (G,)
        Candidate gains.
    log_radius : ndarray, shape (K, G)
        :math:`\ln\rho(R)` for node ``nodes[a]`` pinned with gain ``gains[g]``.
    """

    period: float
    nodes: np.ndarray
    gains: np.ndarray
    log_radius: np.ndarray

    @property
    def speeds(self) -> np.ndarray:
        """Speeds b = ln ρ(R)/T, shape (K, G)."""
        return self.log_radius / self.period

    @property
    def spectral_radius(self) -> np.ndarray:
        """ρ(R), shape (K, G); 0.0 or inf only where a double under- or overflows."""
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(self.log_radius)

    @property
    def synchronizes(self) -> np.ndarray:
        """ρ(R) < 1 (Theorem 1), shape (K, G)."""
        return self.log_radius < 0

    @property
    def best_index(self) -> tuple[int, int]:
        """(node position, gain position) of the smallest b; ties to the lowest node, then gain."""
        k = argmin_lowest_index(self.log_radius)
        return divmod(k, self.gains.size)

    @property
    def best(self) -> Pinning:
        """The pinning with the smallest b."""
        a, g = self.best_index
        return Pinning.single(int(self.nodes[a]), float(self.gains[g]))

    @property
    def best_speed(self) -> float:
        """The speed b of :attr:`best`."""
        a, g = self.best_index
        return float(self.speeds[a, g])

    def order(self) -> list[tuple[int, int]]:
        """All (node position, gain position) pairs from fastest to slowest (stable)."""
        flat = np.argsort(self.log_radius.ravel(), kind="stable")
        return [divmod(int(k), self.gains.size) for k in flat]

    def candidates(self) -> list[dict]:
        """One dict per candidate, node-major: nodes, gains, speed, spectral_radius, synchronizes."""
        out = []
        speeds, rho, sync = self.speeds, self.spectral_radius, self.synchronizes
        for a, node in enumerate(self.nodes):
            for g, gain in enumerate(self.gains):
                out.append(
                    {
                        "nodes": [int(node)],
                        "gains": [float(gain)],
                        "speed": float(speeds[a, g]),
                        "spectral_radius": float(rho[a, g]),
                        "synchronizes": bool(sync[a, g]),
                    }
                )
        return out

    def to_dict(self) -> dict:
        """Return the JSON form printed by ``pin-env rank --json``."""
        best = self.best.to_dict()
        best["speed"] = self.best_speed
        return {"period": self.period, "candidates": self.candidates(), "best": best}


def rank_pinnings(
    system: SwitchedSystem,
    period: object,
    gains: object = (5.0,),
    nodes: Sequence[int] | None = None,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
    backend: str | Backend | None = None,
    shards: int | None = None,
    on_done=None,
) -> Ranking:
    """Exact b of every single-node pinning on a gain grid, in one batched call.

    Parameters
    ----------
    system : SwitchedSystem
    period : float
        Switching period T > 0.
    gains : float or sequence of float
        Gain grid w ≥ 0 (default ``(5.0,)``).
    nodes : sequence of int, optional
        Candidate nodes (default: all).
    n_jobs : int, optional
        Worker processes over candidates: None (default) serial for small problems and
        every core for large ones (see :mod:`pin_env.core.speed`); 1 serial; k processes.
        The speeds do not depend on it.
    method : {"auto", "dense", "sparse"}
        Dense path up to matrix size ``dense_max`` (default
        :data:`pin_env.core.sparse.DENSE_MAX_SIZE`), sparse path above (see
        :mod:`pin_env.core.sparse`; ``system`` may be a ``SparseSwitchedSystem``).
    dense_max : int, optional
        Override of that threshold.
    backend : {"serial", "processes", "ray"} or Backend, optional
        Shard the candidates as tasks of this :mod:`pin_env.core.backends` backend (a name
        is opened and closed around the call; "processes" uses ``n_jobs`` workers, "ray"
        a local Ray or ``RAY_ADDRESS``'s; pass a ``RayBackend(address)`` to join another
        cluster). Default: the ``n_jobs`` path. The speeds are bit-for-bit the same, except
        on the general-Λ Arnoldi kernel (:mod:`pin_env.core.pinned_krylov`: N n > 48, a Λ
        that does not commute with A), whose plan depends on the candidates of a shard: there they agree to
        rounding (≤ 1e-13 relative).
    shards : int, optional
        Number of tasks with ``backend`` (default: 4 per parallel slot); ``on_done()`` is
        called after each.
    on_done : callable, optional
        Called with no arguments after each task.

    Returns
    -------
    Ranking
        ``ranking.speeds[a, g]`` is b for node ``nodes[a]`` with gain ``gains[g]``;
        ``ranking.best`` is the smallest b, ties to the lowest node then lowest gain.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sc = load_scenario("paper-system-1")
    >>> ranking = rank_pinnings(sc.system, 6.0, [5.0])
    >>> ranking.best
    Pinning(nodes=(1,), gains=(5.0,))
    >>> [int(ranking.nodes[a]) for a, _ in ranking.order()]
    [1, 3, 2, 0]
    """
    T = check_period(period)
    grid = np.array(check_gains(gains))
    cand = check_nodes(nodes, system.num_nodes)
    w = np.zeros((cand.size, grid.size, system.num_nodes))
    w[np.arange(cand.size), :, cand] = grid  # row a G + g pins nodes[a] with grid[g]
    w = w.reshape(cand.size * grid.size, system.num_nodes)
    if backend is None:
        log_rho = _small_scalar_log_rho(system, w, T, n_jobs, method, dense_max)
        if log_rho is None:
            log_rho = log_spectral_radii(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max)
    else:
        with using_backend(backend, workers=n_jobs) as runner:
            parts = map_shards(
                runner,
                log_spectral_radii,
                w.shape[0],
                lambda a, b: (system, w[a:b], T, 1, method, dense_max),
                shards,
                on_done,
            )
        log_rho = np.concatenate(parts)
    log_rho = log_rho.reshape(cand.size, grid.size)
    return Ranking(period=T, nodes=cand, gains=grid, log_radius=log_rho)


def _small_scalar_log_rho(
    system: SwitchedSystem, w: np.ndarray, period: float, n_jobs: int | None, method: str, dense_max: int | None
) -> np.ndarray | None:
    """Compute ln ρ(R) of the candidates ``w`` of one small Λ = cI system straight from the batched kernel, or None.

    What :func:`log_spectral_radii`'s plan does for such a system (the batched kernel,
    :func:`pin_env.core.batched.small_system_log_rho`; the candidates it declines by the plan's dense kernel),
    with the same checks in the same order, without building the plan and without the BLAS thread limit: at
    N = 16 those cost a fifth of a ranking, and OpenBLAS runs the products and eigenvalue problems of matrices
    this small (m ≤ :data:`~pin_env.core.batched.MAX_REDUCED_SIZE` = 32) on one thread anyway. None where the
    plan could choose otherwise (another Λ, larger N, sparse input, the sparse path, several processes, the
    batched kernels switched off): the caller takes the plan's path.
    """
    if not core_plan.USE_BATCHED or not isinstance(system, SwitchedSystem) or n_jobs not in (None, 1):
        return None
    N = system.num_nodes
    c = system.coupling_scalar
    if c is None or N > batched.MAX_REDUCED_SIZE or not use_dense(system, method, dense_max, size=N):
        return None
    C = w.shape[0]  # the plan's process count: Λ = cI is one real N x N problem per candidate
    if n_jobs is None and resolve_n_jobs(None, core_plan.estimated_seconds(system, [(c, 0.0)], C), C) != 1:
        return None
    check_exponent_range(system, w, system.dwell * period)
    out = batched.small_system_log_rho(system, w, period)
    rest = np.isnan(out)
    if rest.any():  # as run_plan: the plan's dense kernel, without the batched kernel that declined them
        plan = replace(core_plan.plan_for(system, w[rest], 1, method, dense_max), batched=False)
        out[rest] = log_spectral_radii(plan, w[rest], period)
    return out


@dataclass(frozen=True)
class PinningSetResult:
    """Result of :func:`best_pinning_set`.

    Parameters
    ----------
    pinning : Pinning
        The best set found.
    speed : float
        Its b.
    exact : bool
        True if every k-subset was evaluated (the optimum); False for the greedy heuristic.
    evaluated : int
        Number of pinnings whose b was computed.
    """

    pinning: Pinning
    speed: float
    exact: bool
    evaluated: int


def best_pinning_set(
    system: SwitchedSystem,
    period: object,
    k: int,
    gain: float = 5.0,
    max_exact: int = MAX_EXACT_SUBSETS,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> PinningSetResult:
    r"""Return the k pinned nodes (each with gain ``gain``) that give the smallest b.

    If :math:`\binom{N}{k} \le` ``max_exact`` every subset is evaluated and the result
    is exact (ties to the lexicographically first subset). Otherwise a greedy search
    adds, k times, the node that most lowers b given the nodes already chosen; that is
    a heuristic with no optimality guarantee (``result.exact`` is False).
    ``n_jobs``, ``method`` and ``dense_max`` are as in :func:`rank_pinnings`.

    Parameters
    ----------
    system : SwitchedSystem
    period : float
        Switching period T > 0.
    k : int
        Number of pinned nodes, in [1, N].
    gain : float
        The pinning gain.
    max_exact : int
        Enumerate every k-subset up to this many; beyond it, greedy.
    n_jobs, method, dense_max
        Processes and the dense or sparse path, as in :func:`pin_env.core.speed.sync_speeds`.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> res = best_pinning_set(load_scenario("paper-system-1").system, 6.0, k=2)
    >>> res.exact, len(res.pinning.nodes)
    (True, 2)
    """
    T = check_period(period)
    N = system.num_nodes
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= N:
        raise ValidationError("k", short_repr(k), f"an integer number of pinned nodes in [1, {N}]")
    w_val = check_positive_real(gain, "gain", allow_zero=True)
    if math.comb(N, k) <= max_exact:
        subsets = list(itertools.combinations(range(N), k))
        w = np.zeros((len(subsets), N))
        for row, subset in enumerate(subsets):
            w[row, list(subset)] = w_val
        log_rho = log_spectral_radii(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max)
        best = argmin_lowest_index(log_rho)
        chosen = subsets[best]
        return PinningSetResult(Pinning(chosen, (w_val,) * k), float(log_rho[best] / T), True, len(subsets))
    chosen: list[int] = []
    evaluated = 0
    log_best = math.nan
    for _ in range(k):
        rest = [i for i in range(N) if i not in chosen]
        w = np.zeros((len(rest), N))
        w[:, chosen] = w_val
        w[np.arange(len(rest)), rest] = w_val
        log_rho = log_spectral_radii(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max)
        evaluated += len(rest)
        pick = argmin_lowest_index(log_rho)
        chosen.append(rest[pick])
        log_best = float(log_rho[pick])
    chosen.sort()
    return PinningSetResult(Pinning(tuple(chosen), (w_val,) * k), log_best / T, False, evaluated)


def optimal_gain(
    system: SwitchedSystem,
    node: int,
    period: object,
    w_min: float = 0.0,
    w_max: float = 50.0,
    grid: int = 41,
    xtol: float = 1e-8,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> tuple[float, float]:
    """Return the gain w in [w_min, w_max] minimizing b when ``node`` alone is pinned.

    b(w) need not be convex or even unimodal, so b is first evaluated on ``grid``
    points (log-spaced if w_min > 0, else linear), then refined by a bounded scalar
    search (Brent) between the neighbours of the best grid point. ``n_jobs`` (for the
    grid), ``method`` and ``dense_max`` are as in :func:`rank_pinnings`.

    Parameters
    ----------
    system : SwitchedSystem
    node : int
        The pinned node.
    period : float
        Switching period T > 0.
    w_min : float
        Smallest gain searched (≥ 0).
    w_max : float
        Largest gain searched.
    grid : int
        Points of the coarse grid before the bounded refinement (≥ 3).
    xtol : float
        Tolerance in w of the refinement.
    n_jobs, method, dense_max
        Processes and the dense or sparse path, as in :func:`pin_env.core.speed.sync_speeds`.

    Returns
    -------
    (w, b) : tuple of float

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> w, b = optimal_gain(load_scenario("paper-system-1").system, 1, 6.0, 0.1, 50.0)
    >>> b <= -0.1429
    True
    """
    T = check_period(period)
    N = system.num_nodes
    node_idx = int(check_nodes([node], N, "node")[0])
    lo = check_positive_real(w_min, "w_min", allow_zero=True)
    hi = check_positive_real(w_max, "w_max")
    if hi <= lo:
        raise ValidationError("w_max", hi, f"a value > w_min = {lo}")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 3:
        raise ValidationError("grid", short_repr(grid), "an integer ≥ 3")
    points = np.geomspace(lo, hi, grid) if lo > 0 else np.linspace(lo, hi, grid)
    w = np.zeros((grid, N))
    w[:, node_idx] = points
    b = log_spectral_radii(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max) / T
    i = argmin_lowest_index(b)
    left, right = points[max(i - 1, 0)], points[min(i + 1, grid - 1)]

    def speed_at(x: float) -> float:
        vec = np.zeros((1, N))
        vec[0, node_idx] = x
        return float(log_spectral_radii(system, vec, T, n_jobs=1, method=method, dense_max=dense_max)[0] / T)

    import scipy.optimize  # on first use: scipy.optimize is 40 % of `import pin_env` (benchmarks/bench_import.py)

    if right <= xtol:  # the whole bracket is below the tolerance: the grid point stands
        return float(points[i]), float(b[i])
    # searched in u = w / right (in [left/right, 1]): Brent's arithmetic overflows for gains near 1e154
    res = scipy.optimize.minimize_scalar(
        lambda u: speed_at(u * right),
        bounds=(left / right, 1.0),
        method="bounded",
        options={"xatol": xtol * max(1.0, right) / right},
    )
    if res.fun < b[i]:
        return float(res.x * right), float(res.fun)
    return float(points[i]), float(b[i])


def rank_many(problems: Sequence[tuple[SwitchedSystem, float, Sequence[float]]]) -> list[np.ndarray]:
    """Exact b of every single-node pinning of many scenarios, the small ones stacked into one batch.

    Parameters
    ----------
    problems : sequence of (system, period, gains)
        One scenario each: a :class:`SwitchedSystem`, its period T and its gain grid.

    Returns
    -------
    list of ndarray
        One (N, G) array per problem: ``out[i][a, g]`` is b of node a pinned alone with
        ``gains[g]``, as ``rank_pinnings(system, period, gains).speeds`` (to 1e-10
        relative; the same values whatever else is in the batch).

    Notes
    -----
    Small scenarios (:func:`pin_env.core.batched.batched_size`: Λ = cI or Λ not
    commuting with A, matrix size below the measured crossover) are evaluated together, every candidate of every
    scenario one slice of the stacks of :func:`pin_env.core.batched.stacked_log_rho`
    (grouped by p and matrix size); the rest, and every candidate the batched kernel
    declines, go through :func:`rank_pinnings`' own path, serially.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sc = load_scenario("paper-system-1")
    >>> b = rank_many([(sc.system, 6.0, [5.0]), (sc.system, 3.0, [1.0, 5.0])])
    >>> [x.shape for x in b], bool(np.allclose(b[0], rank_pinnings(sc.system, 6.0, [5.0]).speeds, rtol=1e-10))
    ([(4, 1), (4, 2)], True)
    """
    prepared = []
    groups: dict[tuple[int, ...], list[int]] = {}
    scalar: dict[tuple[int, ...], list[int]] = {}  # Λ = cI, by (N, p, G): single_node_log_rho for the group
    for index, (system, period, gains) in enumerate(problems):
        T = check_period(period)
        grid = np.array(check_gains(gains))
        N = system.num_nodes
        stack = None
        size = batched_size(system) if isinstance(system, SwitchedSystem) else None
        if size is not None:
            if size == N:
                scalar.setdefault((N, system.num_topologies, grid.size), []).append(index)
            else:
                stack = candidate_stack(system, _single_node_w(N, grid), T)
        prepared.append((system, T, grid, stack))
        if stack is not None:
            groups.setdefault(stack[0].shape[1:], []).append(index)
    log_rho: list[np.ndarray | None] = [None] * len(prepared)
    for members in scalar.values():
        values = single_node_log_rho(
            [prepared[i][0] for i in members],
            [prepared[i][1] for i in members],
            np.stack([prepared[i][2] for i in members]),
        )
        for i, value in zip(members, values, strict=True):
            log_rho[i] = value.reshape(-1)
    for members in groups.values():
        values = stacked_log_rho(np.concatenate([prepared[i][3][0] for i in members]))
        start = 0
        for i in members:
            X, offset = prepared[i][3]
            log_rho[i] = values[start : start + X.shape[0]] + offset
            start += X.shape[0]
    out = []
    for (system, T, grid, _), value in zip(prepared, log_rho, strict=True):
        if value is None:
            value = log_spectral_radii(system, _single_node_w(system.num_nodes, grid), T, n_jobs=1)
        else:
            rest = np.isnan(value)
            if rest.any():
                value[rest] = log_spectral_radii(system, _single_node_w(system.num_nodes, grid)[rest], T, n_jobs=1)
        out.append((value / T).reshape(system.num_nodes, grid.size))
    return out


def _single_node_w(N: int, grid: np.ndarray) -> np.ndarray:
    """W diagonals (N G, N) of every single-node pinning, node-major: row a G + g pins node a with grid[g]."""
    w = np.zeros((N * grid.size, N))
    w[np.arange(w.shape[0]), np.repeat(np.arange(N), grid.size)] = np.tile(grid, N)
    return w
