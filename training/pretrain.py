"""Supervised pretraining of the switching-graph network on oracle labels (the whole b vector).

    python -m training.pretrain --labels outputs/labels/n10 --out runs/gnn-n10 --minutes 12 [--resume]

Loss per scenario (:func:`pin_env.policies.network.listwise_loss`): a softmax over the candidates of the
standardised b (cross-entropy, temperature 0.25) plus a regression on it, for the network's final scores and
for its node-stage head. ``--column-weight w`` adds w times a cross-entropy over the nodes of the best
gain alone (``listwise_loss(column_weight=w)``), for where the gains' spread hides the nodes' differences.
``--top-weight w --top-count m`` adds w times a sharpened cross-entropy over the m best candidates
(``listwise_loss(top_weight=w, top_count=m)``), for near-ties among the best few.
``--repeat 1,1,3`` weights a label folder up (its training scenarios appear that often in an epoch).
The last ``--val`` labelled scenarios are held out (split evenly over the folders); every ``--eval-every``
seconds their top-1 agreement, share within 1 % (b − b* ≤ 0.01 |b*|) and normalized regret go to
TensorBoard (``tb/``) and ``eval.csv``, and a checkpoint is written atomically (``checkpoint.pt``;
``--resume`` continues from it, losing only the time since). The learning rate follows a cosine over
``--minutes`` of training. The run folder gets ``model.pt`` (:func:`pin_env.policies.agent.save_model`)
and ``run.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from pin_env.evaluation.metrics import agrees, normalized_regret

EVAL_FIELDS = [
    "phase",
    "step",
    "samples",
    "seconds",
    "top1",
    "within_1pct",
    "normalized_regret",
    "median_normalized_regret",
    "loss",
]


def oracle_metrics(scores: np.ndarray, speeds: np.ndarray) -> dict[str, float]:
    """Score each row's argmax of ``scores`` (B, M, G) against the speed table ``speeds`` (NaN on padding).

    Top-1 (:func:`pin_env.evaluation.metrics.agrees`), within 1 %, mean and median normalized regret.
    """
    B = scores.shape[0]
    flat_s = scores.reshape(B, -1)
    flat_b = speeds.reshape(B, -1)
    pick = np.argmax(np.where(np.isnan(flat_b), -np.inf, flat_s), axis=1)
    b = flat_b[np.arange(B), pick]
    b_star = np.nanmin(flat_b, axis=1)
    reg = normalized_regret(b, b_star)
    return {
        "top1": float(np.mean(agrees(b, b_star))),
        "within_1pct": float(np.mean(b - b_star <= 0.01 * np.abs(b_star))),
        "normalized_regret": float(reg.mean()),
        "median_normalized_regret": float(np.median(reg)),
    }


def meta_spec(spec: dict) -> dict:
    """Return a compact form of a label folder's generator spec for ``model.pt``'s meta.

    A mixture (``{"mixture": [spec, ...]}``, hundreds of entries) is summarised by its size and the ranges of
    its nodes and topologies; the full specs stay in ``run.json`` (``label_specs``). Any other spec is kept.

    >>> meta_spec({"mixture": [{"num_nodes": 10, "num_topologies": 3}, {"num_nodes": 20, "num_topologies": 5}]})
    {'mixture': '2 specs (full list in run.json label_specs)', 'num_nodes': [10, 20], 'num_topologies': [3, 5]}
    >>> meta_spec({"mixture": [{"num_nodes": [27, 27]}, {"num_nodes": [6, 12]}]})["num_nodes"]  # normalised ranges
    [6, 27]
    >>> meta_spec({"num_nodes": 10})
    {'num_nodes': 10}
    """
    parts = spec.get("mixture") if isinstance(spec, dict) else None
    if not isinstance(parts, list):
        return spec
    out: dict = {"mixture": f"{len(parts)} specs (full list in run.json label_specs)"}
    for key in ("num_nodes", "num_topologies"):
        values = []  # a value or a normalised [low, high] range
        for part in parts:
            value = part.get(key) if isinstance(part, dict) else None
            values += value if isinstance(value, list) else [value]
        values = [v for v in values if isinstance(v, (int, float))]
        if values:
            out[key] = [min(values), max(values)]
    return out


def epoch_order(records: list[dict], batch: int, rng: np.random.Generator, chunk: int = 16) -> np.ndarray:
    """Return a shuffled order of the records in which each run of ``batch`` has similar N (less padding).

    Shuffle, sort runs of ``chunk`` batches by N, then shuffle the batches.
    """
    order = rng.permutation(len(records))
    sizes = np.array([int(records[i]["num_nodes"]) for i in order])
    for s in range(0, len(order), batch * chunk):
        part = slice(s, s + batch * chunk)
        order[part] = order[part][np.argsort(sizes[part], kind="stable")]
    batches = [order[s : s + batch] for s in range(0, len(order) - batch + 1, batch)]
    return np.concatenate([batches[i] for i in rng.permutation(len(batches))]) if batches else order


def evaluate(net, records, rotations: int = 1, batch: int = 256) -> dict[str, float]:
    """Score the network on labelled records (:func:`oracle_metrics`), with test-time rotations."""
    from pin_env.policies.batch import batch_from_records
    from pin_env.policies.network import predict_scores

    rows = []
    for s in range(0, len(records), batch):
        b = batch_from_records(records[s : s + batch])
        m = oracle_metrics(predict_scores(net, b, rotations), b.speeds)
        rows.append((m, len(b)))
    n = sum(c for _, c in rows)
    return {k: sum(m[k] * c for m, c in rows) / n for k in rows[0][0]}


def append_eval(path: Path, row: dict) -> None:
    """Append one evaluation row to ``eval.csv`` (the header first if the file is new)."""
    new = not path.exists()
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EVAL_FIELDS, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow(row)


def warm_start(net, path: str) -> None:
    """Load a model.pt's weights into ``net``: same shapes, or ``net`` adds zero-initialised parts.

    A network with the pencil input (``NetConfig.pencil``) or the per-mode stage (``NetConfig.per_mode``: its
    mode scorers) starts from one without them (with ``per_mode`` it scores the same on Λ = I); any other
    missing or unexpected parameter stops the run.

    Parameters
    ----------
    net : SwitchingGraphNet
        The network to initialise.
    path : str
        A model.pt (:func:`pin_env.policies.agent.save_model`).
    """
    from pin_env.policies.agent import load_model

    try:
        missing, unexpected = net.load_state_dict(load_model(path)[0].state_dict(), strict=False)
    except RuntimeError as exc:  # shapes differ (another --config's sizes)
        detail = next((line.strip() for line in str(exc).splitlines() if "size mismatch" in line), str(exc))
        raise ValueError(f"--init {path}: parameters do not fit ({detail})") from None
    if unexpected or any(not k.startswith(("pencil.", "mode_attn0.", "mode_attn.")) for k in missing):
        raise ValueError(f"--init {path}: parameters do not fit (missing {missing}, unexpected {unexpected})")


def load_folders(folders: list[str], repeat: str | None, n_val: int, limit: int | None = None, modes: bool = False):
    """Read label folders into (train, val, specs, distinct training scenarios, repeat counts).

    The last ``n_val // len(folders)`` scenarios of each folder are held out; the rest of folder j appear
    ``repeat[j]`` times in ``train``.

    Parameters
    ----------
    folders : list of str
        Label folders (:mod:`training.label`).
    repeat : str or None
        Comma-separated integers ≥ 1, one per folder (None: 1 each).
    n_val : int
        Held-out scenarios in all.
    limit : int, optional
        At most this many scenarios per folder.
    modes : bool
        Give records without it their ``mode_spectrum`` (:func:`training.label.attach_mode_spectrum`).
    """
    from training.label import attach_mode_spectrum, load_labels

    try:
        times = [1] * len(folders) if repeat is None else [int(x) for x in repeat.split(",")]
    except ValueError:
        times = []
    if len(times) != len(folders) or min(times) < 1:
        raise ValueError(f"--repeat: got {repeat!r}, expected {len(folders)} comma-separated integers >= 1")
    per = n_val // len(folders)
    if per < 1:
        raise ValueError(f"--val: got {n_val}, expected at least one held-out scenario per folder (>= {len(folders)})")
    train, val, specs, distinct = [], [], [], 0
    for folder, k in zip(folders, times):
        if not (Path(folder) / "spec.json").is_file():
            raise ValueError(f"--labels: got {folder!r}, expected a label folder of training.label (no spec.json)")
        recs = load_labels(folder, limit)
        if len(recs) <= per:
            raise ValueError(
                f"--val: got {n_val}, which holds out {per} of the {len(recs)} labelled scenarios of {folder}; "
                "expected fewer, so that some are left to train on"
            )
        if modes:
            attach_mode_spectrum(recs, folder)
        train += recs[:-per] * k
        distinct += len(recs[:-per])
        val += recs[-per:]
        specs.append(json.loads((Path(folder) / "spec.json").read_text()))
    return train, val, specs, distinct, times


def net_config(text: str):
    """Return the :class:`~pin_env.policies.network.NetConfig` of ``--config`` (a JSON object of its fields).

    A ``ValueError`` naming ``--config`` if the text is not JSON, not an object, names a field NetConfig does
    not have, or gives a field a value of the wrong kind (booleans for the flags, integers ≥ 1 for the sizes;
    ``train_candidates`` ≥ 0).

    Parameters
    ----------
    text : str
        The option's value, e.g. ``'{"candidate_gains": false, "max_candidates": 32}'``.

    Examples
    --------
    >>> net_config('{"hidden": 16}').hidden
    16
    >>> net_config('{"hiden": 16}')  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: --config: got field 'hiden'; expected fields of NetConfig (hidden, candidate_hidden, ...)
    """
    import dataclasses

    from pin_env.policies.network import NetConfig

    fields = {f.name: f for f in dataclasses.fields(NetConfig)}
    try:
        values = json.loads(text)
    except ValueError:
        values = None
    if not isinstance(values, dict):
        raise ValueError(f"--config: got {text!r}; expected a JSON object of NetConfig fields")
    for name, value in values.items():
        if name not in fields:
            raise ValueError(f"--config: got field {name!r}; expected fields of NetConfig ({', '.join(fields)})")
        if isinstance(fields[name].default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"--config: got {name} = {value!r}; expected true or false")
        else:
            low = 0 if name == "train_candidates" else 1  # 0: every candidate
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"--config: got {name} = {value!r}; expected an integer >= {low}")
    return NetConfig(**values)


def _check_options(args) -> None:
    """Raise a ``ValidationError`` naming the first option of ``training.pretrain`` out of its range."""
    from pin_env.checks import check_int, check_nonneg, check_positive_real

    for option in ("--minutes", "--lr", "--eval-every"):
        check_positive_real(getattr(args, option[2:].replace("-", "_")), option)
    for option in ("--column-weight", "--top-weight"):
        check_nonneg(getattr(args, option[2:].replace("-", "_")), option)
    for option in ("--batch", "--threads", "--rotations", "--val"):
        check_int(getattr(args, option[2:]), option, 1)
    if args.limit is not None:
        check_int(args.limit, "--limit", 1)


def _read_inputs(p, args):
    """Check every option and read the label folders, before any work; a bad one is ``p.error`` (one line, 2)."""
    folders = [f for f in args.labels.split(",") if f]
    try:
        _check_options(args)
        config = net_config(args.config)
        if not folders:
            raise ValueError(f"--labels: got {args.labels!r}, expected label folders, comma-separated")
        return folders, config, load_folders(folders, args.repeat, args.val, args.limit, modes=config.per_mode)
    except ValueError as exc:
        p.error(str(exc))


def _network(p, args, config):
    """Return the network of ``--config`` (seeded by ``--seed``), warm-started from ``--init`` (bad: ``p.error``)."""
    import torch as th

    from pin_env.errors import ValidationError
    from pin_env.policies.network import SwitchingGraphNet

    th.manual_seed(args.seed)
    net = SwitchingGraphNet(config)
    if args.init:
        try:
            warm_start(net, args.init)
        except (ValueError, ValidationError) as exc:
            p.error(f"--init: {exc}" if isinstance(exc, ValidationError) else str(exc))
    return net


def _top_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 2:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer >= 2")
    return value


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.pretrain``; return the exit status."""
    import torch as th
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from pin_env.cli.options import OneLineParser
    from pin_env.policies.agent import save_model
    from pin_env.policies.batch import batch_from_records
    from pin_env.policies.network import listwise_loss, to_tensors
    from training.checkpoints import atomic_write, atomic_write_text
    from training.train import package_versions

    p = OneLineParser(prog="python -m training.pretrain", name="pretrain", description=__doc__.split("\n\n")[0])
    p.add_argument("--labels", required=True, help="label folders (training.label), comma-separated")
    p.add_argument("--out", required=True)
    p.add_argument("--minutes", type=float, default=12.0, help="training time (the cosine schedule's length)")
    p.add_argument("--limit", type=int, default=None, help="use at most this many labelled scenarios per folder")
    p.add_argument("--val", type=int, default=2000, help="held-out scenarios (the last of the labels)")
    p.add_argument(
        "--repeat",
        default=None,
        help="comma-separated integers, one per label folder: how often each folder's training scenarios "
        "appear in an epoch (default 1 each; weights a small folder up)",
    )
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--config", default="{}", help="JSON of NetConfig fields")
    p.add_argument("--rotations", type=int, default=4, help="test-time rotations saved with the model")
    p.add_argument(
        "--column-weight",
        type=float,
        default=0.0,
        help="weight of the best-gain column's node term of the loss (listwise_loss's column_weight; 0: none)",
    )
    p.add_argument("--top-weight", type=float, default=0.0, help="weight of the top-set term (listwise_loss)")
    p.add_argument("--top-count", type=_top_count, default=8, help="candidates in the top-set term (>= 2)")
    p.add_argument("--eval-every", type=float, default=60.0, help="seconds between evaluations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--init",
        default=None,
        help="start from this model.pt's weights (same parameter shapes; "
        "--config may change flags such as marker_gain_from_head)",
    )
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    folders, config, (train, val, specs, distinct, repeat) = _read_inputs(p, args)
    th.set_num_threads(args.threads)
    out = Path(args.out)
    print(f"{len(train)} training and {len(val)} held-out labelled scenarios from {folders}")

    net = _network(p, args, config)
    try:  # the run folder only once every input is known to be good
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        p.error(f"--out: got {str(out)!r}, expected a folder this run can make or use ({exc.strerror})")
    opt = th.optim.Adam(net.parameters(), lr=args.lr)
    budget = args.minutes * 60.0
    state = {"step": 0, "samples": 0, "seconds": 0.0, "epoch": 0}
    ckpt = out / "checkpoint.pt"
    if args.resume and ckpt.exists():
        data = th.load(ckpt, map_location="cpu", weights_only=True)
        net.load_state_dict(data["net"])
        opt.load_state_dict(data["opt"])
        state = {k: data["state"][k] for k in state}
        print(f"resumed at step {state['step']} ({state['seconds']:.0f} s trained)")
    elif (out / "eval.csv").exists():
        (out / "eval.csv").unlink()
    writer = SummaryWriter(str(out / "tb"))
    order = epoch_order(train, args.batch, np.random.default_rng([args.seed, state["epoch"]]))
    pos = state["samples"] % max(1, len(train))

    def checkpoint() -> None:
        payload = {"net": net.state_dict(), "opt": opt.state_dict(), "state": dict(state)}
        atomic_write(ckpt, lambda tmp: th.save(payload, tmp))

    def do_eval(loss: float) -> dict:
        m = evaluate(net, val)
        net.train()
        row = {
            "phase": "pretrain",
            "step": state["step"],
            "samples": state["samples"],
            "seconds": round(state["seconds"], 1),
            "loss": round(loss, 5),
            **{k: round(v, 5) for k, v in m.items()},
        }
        append_eval(out / "eval.csv", row)
        for k, v in m.items():
            writer.add_scalar(f"pretrain/{k}", v, state["samples"])
        writer.add_scalar("pretrain/loss", loss, state["samples"])
        writer.flush()
        return row

    net.train()
    bar = tqdm(total=int(budget), initial=int(state["seconds"]), unit="s", desc="pretrain", disable=args.no_progress)
    last_eval = state["seconds"]
    losses: list[float] = []
    while state["seconds"] < budget:
        t0 = time.perf_counter()
        if pos + args.batch > len(order):
            state["epoch"] += 1
            order = epoch_order(train, args.batch, np.random.default_rng([args.seed, state["epoch"]]))
            pos = 0
        recs = [train[i] for i in order[pos : pos + args.batch]]
        pos += args.batch
        t = to_tensors(batch_from_records(recs))
        valid = t["node_mask"][:, :, None] & t["gain_mask"][:, None, :] & ~th.isnan(t["speeds"])
        for group in opt.param_groups:
            group["lr"] = float(args.lr * 0.5 * (1 + np.cos(np.pi * min(1.0, state["seconds"] / budget))))
        s, s0 = net(t)
        terms = {"column_weight": args.column_weight, "top_weight": args.top_weight, "top_count": args.top_count}
        loss = listwise_loss(s, t["speeds"], valid, **terms) + 0.5 * listwise_loss(s0, t["speeds"], valid, **terms)
        opt.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        losses.append(loss.item())
        state["step"] += 1
        state["samples"] += len(recs)
        dt = time.perf_counter() - t0
        state["seconds"] += dt
        bar.update(int(state["seconds"]) - bar.n)
        if state["seconds"] - last_eval >= args.eval_every:
            row = do_eval(float(np.mean(losses[-200:])))
            bar.set_postfix(top1=row["top1"], loss=row["loss"])
            checkpoint()
            last_eval = state["seconds"]
    bar.close()
    final = do_eval(float(np.mean(losses[-200:])) if losses else float("nan"))
    checkpoint()
    final_tta = evaluate(net, val, rotations=args.rotations)
    k = 2 if any(s.get("pairs") for s in specs) else 1  # pair labels: a greedy two-pin model
    meta = {
        "spec": meta_spec(specs[0]["spec"]) if len(specs) == 1 else [meta_spec(s["spec"]) for s in specs],
        "k": k,
        "rotations": args.rotations,
        "trained_on": "supervised oracle labels",
    }
    save_model(out / "model.pt", net, meta)
    info = {
        "command": "python -m training.pretrain " + " ".join(sys.argv[1:] if argv is None else argv),
        "phase": "pretrain",
        "labels": folders,
        "label_specs": specs,
        "train_scenarios": distinct,
        "repeat": repeat,
        "val_scenarios": len(val),
        "config": config.to_dict(),
        "batch": args.batch,
        "lr": args.lr,
        "column_weight": args.column_weight,
        "top_weight": args.top_weight,
        "top_count": args.top_count,
        "steps": state["step"],
        "samples": state["samples"],
        "epochs": round(state["samples"] / len(train), 2),  # passes over the repeated list
        "train_seconds_total": round(state["seconds"], 1),
        "threads": args.threads,
        "final_eval": final,
        "final_eval_rotations": {"rotations": args.rotations, **final_tta},
        "versions": package_versions(),
    }
    atomic_write_text(out / "run.json", json.dumps(info, indent=2) + "\n")
    print(
        f"saved {out / 'model.pt'}: held-out top-1 {final['top1']:.3f} "
        f"({final_tta['top1']:.3f} with {args.rotations} rotations)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
