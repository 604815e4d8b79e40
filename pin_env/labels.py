r"""Labelled datasets: scenarios drawn from a generator spec with the exact b of every candidate.

Scenario ``i`` of ``label_scenarios(spec, count, seed)`` is
``generate_scenario(spec, numpy.random.default_rng([seed, i]))`` — the stream the
evaluation harness uses for its held-out sets (``training.evaluate``) — and its labels
are the exact speeds :math:`b = \ln\rho(R)/T` of every single-node pinning on the
spec's gain grid, the numbers :func:`pin_env.core.ranking.rank_pinnings` gives (computed
in batches, with the values of :func:`pin_env.core.ranking.rank_many`: the generator's
arrays go straight to the batched kernel where ``rank_many`` would use it).

The arrays (also the keys of the ``.npz`` file ``pin-env label`` writes; C scenarios,
``N_max`` the spec's largest N, ``p_max`` its number of topologies, G gains, n the
state dimension):

==================  ========================  =================================================
key                 shape                     meaning
==================  ========================  =================================================
``speeds``          (C, N_max, G)             b of node a pinned alone with gain g; NaN on
                                              padded nodes (a >= num_nodes)
``num_nodes``       (C,) int64                N of each scenario
``adjacency``       (C, p_max, N_max, N_max)  ``adjacency[c, k, i, j] > 0``: i listens to j in
                                              topology k; zero padding
``topology_mask``   (C, p_max) bool           only when p varies: real topologies
``dwell``           (C, p_max)                dwell fractions f_k (zero on padding)
``period``, ``r``   (C,)                      T and the coupling strength r
``A``, ``coupling`` (C, n, n)                 node dynamics A and inner coupling Λ
``gains``           (C, G)                    the gain grid of each scenario
``spec``            () str                    the normalised spec (JSON)
``seed``            () int64                  the seed
==================  ========================  =================================================

Examples
--------
>>> data = label_scenarios({"family": "ring", "num_nodes": [4, 6], "num_topologies": 2}, 3, seed=2)
>>> data["speeds"].shape, data["num_nodes"].tolist()
((3, 6, 1), [6, 4, 5])
>>> np.isnan(data["speeds"][:, :, 0]).sum(axis=1).tolist()           # padded nodes
[0, 2, 1]
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pin_env.checks import check_output_path
from pin_env.core.backends import Backend, SerialBackend, default_shards, shard_ranges, using_backend
from pin_env.core.batched import MAX_REDUCED_SIZE, stacked_single_node_log_rho
from pin_env.core.ranking import rank_many
from pin_env.errors import PinEnvError, ValidationError
from pin_env.scenarios.generate import (
    ScenarioDraw,
    generate_draws,
    generate_scenario,
    scenario_from_draw,
    validate_spec,
)
from pin_env.scenarios.io import Scenario

__all__ = ["LABEL_KEYS", "label_scenarios", "labelled_scenario", "write_labels"]

#: The keys of a labelled dataset, in the order they are written (``topology_mask`` only when p varies).
LABEL_KEYS = (
    "speeds",
    "num_nodes",
    "adjacency",
    "topology_mask",
    "dwell",
    "period",
    "r",
    "A",
    "coupling",
    "gains",
    "spec",
    "seed",
)
#: Scenarios drawn, then ranked together, per batch.
BATCH = 256
#: Largest dataset label_scenarios builds in memory (bytes of its arrays).
MAX_BYTES = 16 * 2**30


def _check_count(count: object) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValidationError("count", repr(count), "an integer ≥ 1 (scenarios to label)")
    return int(count)


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValidationError("seed", repr(seed), "an integer ≥ 0")
    return int(seed)


def labelled_scenario(spec: dict, seed: int, index: int) -> Scenario:
    """Scenario ``index`` of the labelled stream: ``generate_scenario(spec, default_rng([seed, index]))``.

    Parameters
    ----------
    spec : dict
        A generator spec (see docs/scenario-format.md).
    seed : int
        The seed.
    index : int
        The position of the scenario in the labelled set.
    """
    return generate_scenario(spec, np.random.default_rng([seed, index]))


def label_scenarios(
    spec: dict,
    count: int,
    seed: int = 0,
    *,
    progress: Callable[[int], Any] | bool = False,
    backend: str | Backend | None = None,
    shards: int | None = None,
) -> dict[str, np.ndarray]:
    """Draw ``count`` scenarios from a generator spec and label them with the exact b of every candidate.

    Parameters
    ----------
    spec : dict
        A generator spec (see :mod:`pin_env.scenarios.generate`); validated here.
    count : int
        Number of scenarios C ≥ 1.
    seed : int
        Scenario i is ``generate_scenario(spec, numpy.random.default_rng([seed, i]))``.
    progress : bool or callable
        True: a tqdm bar on stderr (if tqdm is installed); a callable is called with the
        number of scenarios finished after every batch (every task with a backend).
    backend : {"serial", "processes", "ray"} or Backend, optional
        Shard the scenarios as tasks of this :mod:`pin_env.core.backends` backend
        (default: serial, BATCH scenarios at a time); ``shards`` tasks (default: 4 per
        parallel slot). The arrays are bit-for-bit those of the serial run
        (:func:`~pin_env.core.ranking.rank_many` gives each scenario the same values
        whatever else is in its batch).
    shards : int, optional
        Number of tasks (default: 4 per parallel slot of the backend).

    Returns
    -------
    dict of str to numpy.ndarray
        The arrays of the module table (``speeds`` (C, N_max, G) with NaN on padded
        nodes, ``num_nodes``, ``adjacency``, ``dwell``, ``period``, ``r``, ``A``,
        ``coupling``, ``gains``, ``spec``, ``seed``, and ``topology_mask`` when p varies).
        ``speeds[c, a, g]`` equals ``rank_pinnings(system, period, gains).speeds[a, g]``
        of scenario c to 1e-10 relative.

    Raises
    ------
    ValidationError
        On a bad spec, count or seed.
    PinEnvError
        If a scenario cannot be drawn (see :func:`~pin_env.scenarios.generate.generate_scenario`).
    """
    full = validate_spec(spec)
    C = _check_count(count)
    s = _check_seed(seed)
    n_max, p_max, n = full["num_nodes"][1], full["num_topologies"], full["state_dim"]
    G = len(full["gains"])
    per_scenario = 8 * (n_max * G + p_max * n_max * n_max + 2 * p_max + 4 + 2 * n * n + G)
    if C * per_scenario > MAX_BYTES:
        raise ValidationError(
            "count",
            C,
            f"at most {MAX_BYTES // per_scenario} scenarios of this spec (the arrays "
            f"take {per_scenario} bytes each; label in several files)",
        )
    out = {
        "speeds": np.full((C, n_max, G), np.nan),
        "num_nodes": np.zeros(C, dtype=np.int64),
        "adjacency": np.zeros((C, p_max, n_max, n_max)),
        "topology_mask": np.zeros((C, p_max), dtype=bool),
        "dwell": np.zeros((C, p_max)),
        "period": np.zeros(C),
        "r": np.zeros(C),
        "A": np.zeros((C, n, n)),
        "coupling": np.zeros((C, n, n)),
        "gains": np.zeros((C, G)),
    }
    with using_backend(backend) as runner:
        bar, report = _progress(progress, C)
        done = [0]
        ranges = [(a, min(C, a + BATCH)) for a in range(0, C, BATCH)]
        if shards is not None or not isinstance(runner, SerialBackend):  # finer tasks for a parallel backend
            ranges = shard_ranges(C, shards or default_shards(runner, C))

        def finished() -> None:
            done[0] += 1
            report(sum(b - a for a, b in ranges[: done[0]]))  # scenarios in the tasks finished so far

        try:
            parts = runner.map(_label_range, [(full, s, a, b) for a, b in ranges], on_done=finished)
        finally:
            if bar is not None:
                bar.close()
    for (start, _), rows in zip(ranges, parts, strict=True):
        _fill(out, start, rows)
    if out["topology_mask"].all():
        del out["topology_mask"]
    out["spec"] = np.array(json.dumps(full, sort_keys=True))
    out["seed"] = np.array(s, dtype=np.int64)
    return out


def _fill(out: dict[str, np.ndarray], start: int, rows: list[tuple[ScenarioDraw, np.ndarray]]) -> None:
    """Write rows (draw, b) of scenarios start, start + 1, ... into the padded arrays, one group per (p, N)."""
    groups: dict[tuple[int, ...], list[int]] = {}
    for j, (draw, _) in enumerate(rows):
        groups.setdefault(draw.laplacians.shape, []).append(j)
    for (p, N, _), members in groups.items():
        c = start + np.array(members)
        draws = [rows[j][0] for j in members]
        out["speeds"][c, :N] = np.stack([rows[j][1] for j in members])
        out["num_nodes"][c] = N
        out["adjacency"][c, :p, :N, :N] = np.stack([draw.adjacency for draw in draws])
        out["topology_mask"][c, :p] = True
        out["dwell"][c, :p] = np.stack([draw.dwell for draw in draws])
        out["period"][c] = [draw.period for draw in draws]
        out["r"][c] = [draw.r for draw in draws]
        out["A"][c] = np.stack([draw.A for draw in draws])
        out["coupling"][c] = np.stack([draw.coupling for draw in draws])
        out["gains"][c] = [draw.gains for draw in draws]


def _label_range(full: dict, seed: int, start: int, stop: int) -> list[tuple[ScenarioDraw, np.ndarray]]:
    """(scenario draw, b of its candidates) for scenarios start..stop−1, ranked BATCH at a time (one task)."""
    rows: list[tuple[ScenarioDraw, np.ndarray]] = []
    for a in range(start, stop, BATCH):
        rngs = (np.random.default_rng([seed, i]) for i in range(a, min(stop, a + BATCH)))
        draws = generate_draws(full, rngs)  # scenario_from_draw(draws[j]) = labelled_scenario(full, seed, a + j)
        rows.extend(zip(draws, _draw_speeds(draws), strict=True))
    return rows


def _draw_speeds(draws: list[ScenarioDraw]) -> list[np.ndarray]:
    """Compute b (N, G) of every single-node candidate of each draw: ``rank_many``'s values, value for value.

    Draws of one size with Λ = cI (N up to ``MAX_REDUCED_SIZE``: the systems ``rank_many`` hands to
    the same kernel) go to :func:`~pin_env.core.batched.stacked_single_node_log_rho` straight from
    their arrays, with no SwitchedSystem built; the rest, and every scenario with a candidate that
    kernel declines, go through ``rank_many`` itself.
    """
    speeds: list[np.ndarray | None] = [None] * len(draws)
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, draw in enumerate(draws):
        groups.setdefault(draw.laplacians.shape + (len(draw.gains),), []).append(i)
    for (_, N, _, _), members in groups.items():
        group = [draws[i] for i in members]
        periods = np.array([draw.period for draw in group])
        log_rho = None
        if N <= MAX_REDUCED_SIZE:
            log_rho = stacked_single_node_log_rho(
                *(np.stack([getattr(draw, key) for draw in group]) for key in ("laplacians", "dwell")),
                periods,
                np.array([draw.r for draw in group]),
                *(np.stack([getattr(draw, key) for draw in group]) for key in ("A", "coupling", "gains")),
            )
        if log_rho is not None:
            for i, b in zip(members, log_rho / periods[:, None, None], strict=True):
                speeds[i] = None if np.isnan(b).any() else b
    rest = [i for i, b in enumerate(speeds) if b is None]
    if rest:
        scenarios = [scenario_from_draw(draws[i]) for i in rest]
        for i, b in zip(rest, rank_many([(sc.system, sc.period, sc.gains) for sc in scenarios]), strict=True):
            speeds[i] = b
    return speeds  # type: ignore[return-value]


def _progress(progress: Callable[[int], Any] | bool, total: int):
    """(tqdm bar or None, callback(done)) for :func:`label_scenarios`."""
    if callable(progress):
        return None, progress
    if not progress:
        return None, lambda done: None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is optional (the "train" extra): no bar without it
        return None, lambda done: None
    bar = tqdm(total=total, unit="scenario", desc="label")

    def report(done: int) -> None:
        bar.update(done - bar.n)

    return bar, report


def write_labels(path: str | os.PathLike, data: dict[str, np.ndarray], force: bool = False) -> Path:
    """Write a labelled dataset to ``path`` (.npz, uncompressed) atomically: a temporary file, then a rename.

    A file already at ``path`` is an error unless ``force``. Nothing is left behind if
    writing fails. Load it with ``numpy.load(path)`` (no pickles inside).

    Parameters
    ----------
    path : str or os.PathLike
        The file path.
    data : dict
        The data.
    force : bool
        Overwrite an existing file.
    """
    target = check_output_path(path, force=force)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=".tmp", dir=target.parent if str(target.parent) else "."
    )
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **{k: data[k] for k in LABEL_KEYS if k in data})
        if target.exists() and not force:  # appeared while we computed
            raise PinEnvError(f"--out: {target} appeared while labelling; not replaced (use --force)")
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
