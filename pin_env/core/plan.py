r"""One plan per call: which reduction, which kernel, what chunks and how many processes.

:func:`plan_for` decides, once for a batch of candidates, everything the evaluation of
:math:`\ln\rho(R)` needs (:func:`pin_env.core.log_rho.log_spectral_radii` runs it):

* the **reduction**: the commuting split of (A, Λ) (:func:`pin_env.core.reduction.commuting_split`:
  N x N problems, one per distinct eigenvalue λ of Λ) or the full Nn x Nn product of the
  balanced system (:func:`pin_env.core.generators.balanced_system`);
* the **path**: dense, or sparse (:func:`pin_env.core.sparse.use_dense` on the size just found);
* the **kernel** of the dense path: the batched small-system kernels of
  :mod:`pin_env.core.batched` (first, where they pay; the candidates they decline go on to the
  next kernel), the n = 2 Cayley–Hamilton exponential (:mod:`pin_env.core.kron2`), the
  shared-Padé rank-1 updates for single-node candidates (:mod:`pin_env.core.rank1`), Arnoldi on
  the period map for single-node candidates of the full Nn x Nn problem
  (:mod:`pin_env.core.pinned_krylov`; what it declines goes to the kernel it replaces), or the
  plain product kernel (:func:`pin_env.core.dominant.log_rho_products`);
* the **chunks** (candidates per block of segment matrices) and the **processes**
  (:func:`pin_env.core.parallel.resolve_n_jobs` on a rough cost model).

The switches below (``USE_*`` and the size thresholds) are module attributes read at
planning time; the benchmarks and tests turn paths off through them.

Examples
--------
>>> from pin_env.scenarios import load_scenario
>>> import numpy as np
>>> plan = plan_for(load_scenario("paper-system-1").system, np.eye(4) * 5.0, n_jobs=1)
>>> plan.kernel, plan.size, plan.jobs
('products', 4, 1)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pin_env.core import batched, pinned_krylov
from pin_env.core.generators import balanced_system
from pin_env.core.parallel import resolve_n_jobs
from pin_env.core.rank1 import single_node_candidates
from pin_env.core.reduction import Groups, commuting_split
from pin_env.core.sparse import SparseSwitchedSystem, use_dense
from pin_env.core.system import SwitchedSystem

__all__ = [
    "CHUNK_BYTES",
    "KERNELS",
    "KRON2_FROM",
    "KRYLOV_FROM",
    "RANK1_FROM",
    "SpeedPlan",
    "estimated_seconds",
    "plan_for",
]

#: Bytes of segment matrices built at once; larger candidate batches are processed in chunks.
CHUNK_BYTES = 64 * 2**20
#: N x N problems with single-node candidates: one shared Padé per segment + rank-13 updates ...
USE_RANK1 = True
#: ... in chunks of this many bytes ...
RANK1_CHUNK_BYTES = 256 * 2**20
#: ... from this many nodes on (below it the plain batch is as fast).
RANK1_FROM = 32
#: Small systems: the batched kernels of pin_env.core.batched.
USE_BATCHED = True
#: n = 2 with a Λ that does not commute with A: exponentials by Cayley–Hamilton on N x N blocks ...
USE_KRON2 = True
#: ... from this many nodes on (measured crossover: below it the fixed costs dominate).
KRON2_FROM = 32
#: Single-node candidates of the full Nn x Nn problem: Arnoldi on the period map (pin_env.core.pinned_krylov) ...
USE_KRYLOV = True
#: ... from this many nodes on (at Nn <= 48 the batched kernels run first; measured against the old dense kernels
#: with issue 17f's factors: faster from N = 25 for n = 2, N = 17-18 for n = 3 and 4, not at n = 5, N = 12) ...
KRYLOV_FROM = 17
#: ... in chunks of this many bytes of factors (pin_env.core.pinned_krylov.candidate_bytes) ...
KRYLOV_CHUNK_BYTES = 512 * 2**20
#: ... and "auto" keeps such problems (dense SwitchedSystem input) on the dense path up to size m = this.
KRYLOV_DENSE_MAX = 512
#: Rough single-core rate (flop/s) of the dense kernels and overhead per exponential (s), for the cost model only.
FLOP_RATE = 3e10
EXPM_OVERHEAD = 2e-4
#: The kernels a plan may choose.
KERNELS = ("sparse", "krylov", "kron2", "rank1", "products")


@dataclass(frozen=True)
class SpeedPlan:
    """The decisions of one call (see the module notes).

    Parameters
    ----------
    system : SwitchedSystem or SparseSwitchedSystem
        What the kernel works on: the balanced system for the full Nn x Nn product, the
        sparse system on the sparse path, else the caller's system.
    source : SwitchedSystem or SparseSwitchedSystem
        The caller's system (dense where the path is dense): the batched kernels' input.
    groups : list of (λ, max Re a) or None
        The commuting split; None: the full Nn x Nn product.
    kernel : {"sparse", "krylov", "kron2", "rank1", "products"}
        The kernel of every candidate (after the batched kernels, where ``batched``).
    batched : bool
        Whether the batched small-system kernels run first.
    size : int
        m, the size of the matrices of the dense path (N or N n).
    chunk : int
        Candidates per block of segment matrices.
    jobs : int
        Processes (1: this one).
    fallback : str
        For ``kernel == "krylov"``: the kernel of the candidates it declines.
    """

    system: SwitchedSystem | SparseSwitchedSystem
    source: SwitchedSystem | SparseSwitchedSystem
    groups: Groups | None
    kernel: str
    batched: bool
    size: int
    chunk: int
    jobs: int
    fallback: str = "products"

    @property
    def problems(self) -> list[tuple[complex | None, float]]:
        """(λ, max Re a) of each m x m problem per candidate; ``[(None, 0.0)]`` for the full product."""
        return list(self.groups) if self.groups is not None else [(None, 0.0)]


def _dense_size(system: SwitchedSystem | SparseSwitchedSystem, groups: Groups | None) -> int:
    return system.num_nodes if groups is not None else system.num_nodes * system.state_dim


def estimated_seconds(system: SwitchedSystem, groups: Groups | None, candidates: int) -> float:
    """Rough single-core seconds of the dense path (for the automatic ``n_jobs`` only).

    Flops at :data:`FLOP_RATE` plus a fixed cost per matrix exponential (scipy's expm has a
    fixed overhead per call at small sizes, :data:`EXPM_OVERHEAD`).

    Parameters
    ----------
    system : SwitchedSystem
    groups : list of (λ, max Re a) or None
        Its commuting split.
    candidates : int
        Number of candidates.

    Returns
    -------
    float
    """
    m = _dense_size(system, groups)
    problems = 1 if groups is None else len(groups)
    is_complex = groups is not None and any(isinstance(lam, complex) for lam, _ in groups)
    p = system.num_topologies
    if groups is None and system.state_dim == 2 and USE_KRON2 and system.num_nodes >= KRON2_FROM:
        flops = candidates * (p * 60 * system.num_nodes**3 + 20 * m**3)
    else:
        flops = candidates * problems * (4.0 if is_complex else 1.0) * (30 * p + 20) * m**3
    return flops / FLOP_RATE + candidates * problems * p * EXPM_OVERHEAD


def _dense_kernel(system: SwitchedSystem, groups: Groups | None, w: np.ndarray) -> tuple[str, int]:
    """(kernel, chunk) of the dense path."""
    m = _dense_size(system, groups)
    p = system.num_topologies
    if groups is None and system.state_dim == 2 and USE_KRON2 and system.num_nodes >= KRON2_FROM:
        return "kron2", max(1, CHUNK_BYTES // (3 * p * m * m * 16))
    if groups is not None and m >= RANK1_FROM and USE_RANK1 and single_node_candidates(w) is not None:
        # shared Padé per segment: larger chunks amortise it better
        return "rank1", max(1, RANK1_CHUNK_BYTES // ((p + 3) * m * m * 16))
    return "products", max(1, CHUNK_BYTES // (3 * p * m * m * 16))


def plan_for(
    system: SwitchedSystem | SparseSwitchedSystem,
    w: np.ndarray,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> SpeedPlan:
    """Return the plan for the candidates ``w`` of ``system`` (see the module notes).

    Parameters
    ----------
    system : SwitchedSystem or SparseSwitchedSystem
    w : numpy.ndarray, shape (C, N)
        W diagonals, one per candidate (already validated).
    n_jobs : int, optional
        Worker processes, as in :func:`pin_env.core.speed.sync_speeds` (None: by the cost model).
    method : {"auto", "dense", "sparse"}
        Dense or sparse path, as in :func:`pin_env.core.speed.sync_speeds`.
    dense_max : int, optional
        Size threshold of "auto" (:func:`pin_env.core.sparse.use_dense`).

    Returns
    -------
    SpeedPlan
    """
    groups = commuting_split(system.A, system.coupling)
    m = _dense_size(system, groups)
    krylov = USE_KRYLOV and groups is None and system.num_nodes >= KRYLOV_FROM and single_node_candidates(w) is not None
    auto_krylov = krylov and method == "auto" and dense_max is None and m <= KRYLOV_DENSE_MAX
    auto_krylov = auto_krylov and not isinstance(system, SparseSwitchedSystem)  # sparse input: sparse path
    if not auto_krylov and not use_dense(system, method, dense_max, size=m):
        return SpeedPlan(system, system, groups, "sparse", False, m, w.shape[0], 1)
    if isinstance(system, SparseSwitchedSystem):
        system = system.to_dense()
    kernel_system = balanced_system(system) if groups is None and system.state_dim > 1 else system
    kernel, chunk = _dense_kernel(kernel_system, groups, w)
    C = w.shape[0]
    jobs = 1 if n_jobs == 1 else resolve_n_jobs(n_jobs, estimated_seconds(system, groups, C), C)
    use_batched = USE_BATCHED and batched.batched_pays(system)
    if krylov:  # a chunk shares each segment's expm: large ones; serial unless n_jobs asks
        jobs = 1 if n_jobs is None else jobs
        chunk_k = max(1, KRYLOV_CHUNK_BYTES // pinned_krylov.candidate_bytes(kernel_system))
        return SpeedPlan(kernel_system, system, groups, "krylov", use_batched, m, chunk_k, jobs, kernel)
    return SpeedPlan(kernel_system, system, groups, kernel, use_batched, m, chunk, jobs)
