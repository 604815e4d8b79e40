"""A saved :class:`~pin_env.policies.network.SwitchingGraphNet` as an agent, and its file format.

A model file (``model.pt``) is ``torch.save`` of a dict of plain types and tensors:
``{"format": "pin_env.switching-graph-net/1", "config": {...}, "state_dict": {...}, "meta": {...}}``,
read back with ``torch.load(..., weights_only=True)`` (no pickled code is run). ``meta`` records the
training distribution (``"spec"``), ``"k"`` (pins per scenario) and ``"rotations"`` (test-time
augmentation: scores averaged over that many cyclic rotations of the topology order).

The agent needs no environment: it reads any (system, period, gains): any N, any p, any n, any gain grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th

from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.policies.batch import batch_from_systems
from pin_env.policies.network import NetConfig, SwitchingGraphNet, predict_scores

__all__ = ["FORMAT", "GraphPolicyAgent", "load_model", "save_model"]

FORMAT = "pin_env.switching-graph-net/1"


def save_model(path: str | Path, net: SwitchingGraphNet, meta: dict | None = None) -> None:
    """Write ``net`` (config, weights) and ``meta`` to ``path`` atomically."""
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"format": FORMAT, "config": net.config.to_dict(),
            "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()}, "meta": dict(meta or {})}
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    try:
        th.save(data, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_model(path: str | Path) -> tuple[SwitchingGraphNet, dict]:
    """(network, meta) of a model file; a ``ValidationError`` naming the file if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValidationError("model", str(path), "an existing model.pt file of a switching-graph network")
    try:
        data = th.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ValidationError("model", str(path), f"a model.pt file written by save_model ({exc.__class__.__name__})") \
            from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValidationError("model", str(path), f"a model file of format {FORMAT!r}")
    net = SwitchingGraphNet(NetConfig(**data["config"]))
    net.load_state_dict(data["state_dict"])
    net.eval()
    return net, dict(data.get("meta", {}))


class GraphPolicyAgent:
    """Pick pinnings with a switching-graph network.

    Parameters
    ----------
    net : SwitchingGraphNet
    rotations : int
        Average the scores over this many cyclic rotations of the topology order (≤ p).
    name : str
    """

    def __init__(self, net: SwitchingGraphNet, rotations: int = 1, name: str = "policy"):
        self.net = net
        self.rotations = int(rotations)
        self.name = name

    @classmethod
    def load(cls, path: str | Path, rotations: int | None = None, name: str = "policy") -> GraphPolicyAgent:
        net, meta = load_model(path)
        return cls(net, rotations=meta.get("rotations", 1) if rotations is None else rotations, name=name)

    def candidate_scores(self, system: SwitchedSystem, period: float, gains: Sequence[float],
                         pinned: np.ndarray | None = None) -> np.ndarray:
        """Scores (N, G), larger is better; ``pinned``: gains already on the nodes."""
        batch = batch_from_systems([system], [period], [gains], None if pinned is None else [pinned])
        return predict_scores(self.net, batch, self.rotations)[0, :system.num_nodes, :len(gains)]

    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        """The best (node, gain) by the network (ties: lowest node, then lowest gain index)."""
        s = self.candidate_scores(system, period, gains)
        i, g = np.unravel_index(int(np.argmax(s)), s.shape)
        return Pinning.single(int(i), float(gains[g]))

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int) -> Pinning:
        """k distinct nodes at gain ``gain``, greedily: each pick scored with the earlier picks pinned."""
        w = np.zeros(system.num_nodes)
        nodes: list[int] = []
        for _ in range(min(k, system.num_nodes)):
            s = self.candidate_scores(system, period, [gain], pinned=w)[:, 0]
            s[nodes] = -np.inf
            node = int(np.argmax(s))
            nodes.append(node)
            w[node] = gain
        return Pinning(tuple(nodes), (float(gain),) * len(nodes))

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reset."""

    def __repr__(self) -> str:
        return f"GraphPolicyAgent(rotations={self.rotations})"
