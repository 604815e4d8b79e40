"""Oracle-labelled scenarios for supervised pretraining: every candidate's exact b.

    python -m training.label --spec SPEC --count 64000 --seed 100 --out outputs/labels/n10 [--workers 2]

Scenario ``i`` is ``generate_scenario(spec, numpy.random.default_rng([seed, i]))`` (the held-out sets of
:mod:`training.compare` use other seeds) and its label is the table ``b[node, gain]`` of
:func:`pin_env.core.ranking.rank_pinnings` (one process and one BLAS thread per worker: the core's own
pool is not started). The output folder holds one
``shard-XXXXX.npz`` per ``--shard`` scenarios, each written atomically, so a killed run resumes where it
stopped (complete shards are kept; a short last shard of a smaller ``--count`` is relabelled), plus
``spec.json`` (spec, seed, ``--pairs``, ``--shard``): a folder of another spec, seed, pairs or shard size is
refused, never mixed. A shard stores the scenarios compactly (ragged
arrays with offsets; the edges of every topology as (topology, i, j, weight) rows) — see
:func:`pin_env.policies.batch.ScenarioBatch` for how they are padded into a batch. Workers are a
``concurrent.futures`` process pool started with ``spawn`` (safe in any host process).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from pin_env.policies.batch import scenario_record

SHARD = 2000
#: Key of a shard's scenario range [start, stop) (a resumed run with a larger --count relabels a shorter last shard).
SHARD_RANGE = "shard_range"


def spec_of(spec: dict, i: int) -> dict:
    """Return the generator spec of scenario ``i``.

    ``spec`` itself, or for a mixture ``{"mixture": [s0, s1, ...]}`` the spec ``s_(i mod len)``.
    """
    return spec["mixture"][i % len(spec["mixture"])] if "mixture" in spec else spec


def pair_records(system, period: float, gain: float, rng: np.random.Generator) -> list[dict]:
    """Label two pins at gain w from the speed of every pair {i, j} (``sync_speeds``).

    * nothing pinned, label of node i: min_j b({i, j}) (the best pair containing i: a first pick trained on
      it aims at the best pair, not at the best single node);
    * node i pinned (i = each node of the best pair, and one random other node), label of node j:
      b({i, j}) (NaN for j = i).
    """
    from pin_env.core.speed import sync_speeds

    N = system.num_nodes
    iu, ju = np.triu_indices(N, 1)
    w = np.zeros((iu.size, N))
    w[np.arange(iu.size), iu] = gain
    w[np.arange(iu.size), ju] = gain
    pair = np.full((N, N), np.nan)
    pair[iu, ju] = pair[ju, iu] = sync_speeds(system, w, period, n_jobs=1)
    out = [scenario_record(system, period, [gain], np.nanmin(pair, axis=1))]
    best = np.unravel_index(int(np.nanargmin(pair)), pair.shape)
    others = [x for x in range(N) if x not in best]
    for i in [*best, *(rng.choice(others, 1) if others else [])]:
        rec = scenario_record(system, period, [gain], pair[i])
        rec["pinned"] = np.where(np.arange(N) == i, gain, 0.0)
        out.append(rec)
    return out


def label_shard(spec: dict, seed: int, start: int, stop: int, pair_gain: float | None = None) -> dict[str, np.ndarray]:
    """Label scenarios ``start .. stop-1``: their exact speed tables, as ragged arrays.

    With ``pair_gain``: the two-pin records of :func:`pair_records` instead.
    """
    from threadpoolctl import threadpool_limits

    from pin_env.core.ranking import rank_pinnings
    from pin_env.scenarios.generate import generate_scenario

    records = []
    with threadpool_limits(1):
        for i in range(start, stop):
            sc = generate_scenario(spec_of(spec, i), np.random.default_rng([seed, i]))
            if pair_gain is not None:
                records += pair_records(sc.system, sc.period, pair_gain, np.random.default_rng([seed, i, 1]))
                continue
            ranking = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=1)  # one process per worker
            rec = scenario_record(sc.system, sc.period, sc.gains, ranking.speeds)
            rec["pinned"] = np.zeros(sc.system.num_nodes)
            records.append(rec)
    return pack_records(records)


def pack_records(records: list[dict]) -> dict[str, np.ndarray]:
    """Concatenate per-scenario records into ragged arrays with ``<key>_offsets``."""
    out: dict[str, np.ndarray] = {}
    for key in records[0]:
        parts = [np.asarray(r[key]) for r in records]
        if parts[0].ndim == 0:
            out[key] = np.array(parts)
        else:
            out[key] = np.concatenate([p.reshape(-1, *p.shape[1:]) if p.ndim > 1 else p for p in parts])
            out[key + "_offsets"] = np.cumsum([0] + [len(p) for p in parts])
    return out


def unpack_records(data) -> list[dict]:
    """Return the inverse of :func:`pack_records`."""
    keys = [k for k in data if not k.endswith("_offsets") and k != SHARD_RANGE]
    count = len(data["num_nodes"])
    out = []
    for i in range(count):
        rec = {}
        for key in keys:
            if key + "_offsets" in data:
                o = data[key + "_offsets"]
                rec[key] = data[key][o[i] : o[i + 1]]
            else:
                rec[key] = data[key][i]
        out.append(rec)
    return out


def _complete(path: Path, start: int, stop: int, pairs: bool) -> bool:
    """Whether the shard at ``path`` holds scenarios ``start .. stop-1`` (not the short last one of a smaller count)."""
    with np.load(path) as data:
        if SHARD_RANGE in data.files:
            return data[SHARD_RANGE].tolist() == [start, stop]
        # a shard written before SHARD_RANGE: one record a scenario, except for two-pin folders (not checkable)
        return pairs or len(data["num_nodes"]) == stop - start


def _job(args):
    spec, seed, start, stop, path, pair_gain = args
    if path.exists() and _complete(path, start, stop, pair_gain is not None):
        return path, 0.0
    t = time.perf_counter()
    arrays = label_shard(spec, seed, start, stop, pair_gain)
    arrays[SHARD_RANGE] = np.array([start, stop])
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path, time.perf_counter() - t


def load_labels(folder: str | Path, limit: int | None = None) -> list[dict]:
    """Every record of a label folder's shards, in order (at most ``limit``)."""
    records: list[dict] = []
    for shard in sorted(Path(folder).glob("shard-*.npz")):
        if shard.name.endswith(".tmp.npz"):
            continue
        with np.load(shard) as data:
            records += unpack_records({k: data[k] for k in data.files})
        if limit is not None and len(records) >= limit:
            return records[:limit]
    return records


def attach_mode_spectrum(records: list[dict], folder: str | Path) -> list[dict]:
    """Give every record of a label folder without ``"mode_spectrum"`` its decoupled modes, in place.

    Records labelled before :func:`pin_env.policies.batch.decoupled_modes` existed hold neither A nor Λ; scenario
    ``i`` of the folder (its i-th record, single-pin folders only) is regenerated from ``spec.json``
    (``generate_scenario(spec_of(spec, i), default_rng([seed, i]))``) and checked against the record
    (the same N, p, T and eigenvalue summary ``modes``), so a folder whose records do not follow its spec.json fails.

    Parameters
    ----------
    records : list of dict
        :func:`load_labels` of ``folder`` (its first ``len(records)`` scenarios, in order).
    folder : str or Path
        The label folder.

    Returns
    -------
    list of dict
        ``records``.
    """
    from pin_env.policies.batch import decoupled_modes, mode_features
    from pin_env.scenarios.generate import generate_scenario

    if all("mode_spectrum" in r for r in records):
        return records
    info = json.loads((Path(folder) / "spec.json").read_text())
    if info.get("pairs") is not None:
        raise ValueError(f"{folder}: two-pin label folders have several records per scenario")
    for i, rec in enumerate(records):
        if "mode_spectrum" in rec:
            continue
        system = generate_scenario(spec_of(info["spec"], i), np.random.default_rng([info["seed"], i])).system
        same = (
            system.num_nodes == int(rec["num_nodes"])
            and system.num_topologies == int(rec["num_topologies"])
            and np.isclose(system.r, float(rec["r"]))
            and np.allclose(mode_features(system.A, system.coupling), rec["modes"], atol=1e-5)
        )
        if not same:
            raise ValueError(f"{folder}: record {i} does not match scenario {i} of its spec.json")
        rec["mode_spectrum"] = decoupled_modes(system.A, system.coupling)
    return records


def read_spec(source: str) -> dict:
    """Return the validated generator spec (or ``{"mixture": [...]}``) of ``--spec``: a JSON file or inline JSON.

    Parameters
    ----------
    source : str
        A path to a JSON file, or the JSON itself.

    Raises
    ------
    ValueError
        Naming ``--spec`` when the text is not JSON, or a :class:`~pin_env.errors.ValidationError` naming the
        spec's field that is out of range.
    """
    from pin_env.scenarios.generate import read_json_arg, validate_spec

    spec = read_json_arg(source, "--spec")
    if isinstance(spec, dict) and "mixture" in spec:
        mixture = spec["mixture"]
        if not isinstance(mixture, list) or not mixture:
            raise ValueError(f"--spec: got mixture {mixture!r}; expected a non-empty list of generator specs")
        return {"mixture": [validate_spec(s, f"spec.mixture[{i}]") for i, s in enumerate(mixture)]}
    return validate_spec(spec, "spec")


def _check_options(args) -> None:
    """Raise a ``ValidationError`` naming the first option out of its range."""
    from pin_env.checks import check_int, check_positive_real

    for option, low in (("--count", 1), ("--seed", 0), ("--workers", 1), ("--shard", 1)):
        check_int(getattr(args, option[2:]), option, low)
    if args.pairs is not None:
        check_positive_real(args.pairs, "--pairs")


def _output_folder(args, spec: dict) -> Path:
    """Make (or reuse) ``--out`` and write its spec.json; a folder of other labels is refused.

    A folder is resumed only with the same spec, seed, pairs and shard size: its existing shards are kept, so
    other labels (or another shard size, which moves the shards' boundaries) would mix silently.
    """
    out = Path(args.out)
    info = {"spec": spec, "seed": args.seed, "pairs": args.pairs, "shard": args.shard}
    old_file = out / "spec.json"
    if old_file.is_file():
        try:
            old = json.loads(old_file.read_text())
        except ValueError:
            old = None
        # folders written before the shard size was recorded have no "shard": their size cannot be checked
        if not isinstance(old, dict) or any(old.get(k, info[k]) != info[k] for k in info):
            raise ValueError(
                f"--out: got {args.out!r}, a folder of labels of another spec, seed, --pairs or --shard; "
                "expected a new folder or the same command (to resume)"
            )
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "spec.json").write_text(json.dumps(info, indent=2) + "\n")
    except OSError as exc:
        raise ValueError(
            f"--out: got {args.out!r}, expected a folder this run can make or use ({exc.strerror})"
        ) from None
    return out


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.label``; return the exit status."""
    from tqdm import tqdm

    from pin_env.cli.options import OneLineParser

    p = OneLineParser(prog="python -m training.label", name="label", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--spec", required=True, help='a generator spec or {"mixture": [spec, ...]}: a JSON file or inline JSON'
    )
    p.add_argument("--count", type=int, required=True)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--shard", type=int, default=SHARD)
    p.add_argument(
        "--pairs",
        type=float,
        default=None,
        metavar="GAIN",
        help="two-pin labels at this gain (every pair's b) instead of single-pin tables",
    )
    args = p.parse_args(argv)
    try:  # every input before any work
        spec = read_spec(args.spec)
        _check_options(args)
        out = _output_folder(args, spec)
    except ValueError as exc:  # a ValidationError too
        p.error(str(exc))
    jobs = [
        (spec, args.seed, s, min(s + args.shard, args.count), out / f"shard-{s // args.shard:05d}.npz", args.pairs)
        for s in range(0, args.count, args.shard)
    ]
    start = time.perf_counter()
    if args.workers > 1:  # not a multiprocessing.Pool: its daemonic workers may not start the core's own pool
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            for _ in tqdm(as_completed([pool.submit(_job, j) for j in jobs]), total=len(jobs), desc="label shards"):
                pass
    else:
        for job in tqdm(jobs, desc="label shards"):
            _job(job)
    print(f"{args.count} scenarios in {out} ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
