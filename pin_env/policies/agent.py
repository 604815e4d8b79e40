"""A saved :class:`~pin_env.policies.network.SwitchingGraphNet` as an agent, and its file format.

A model file (``model.pt``) is ``torch.save`` of a dict of plain types and tensors:
``{"format": "pin_env.switching-graph-net/1", "config": {...}, "state_dict": {...}, "meta": {...}}``,
read back with ``torch.load(..., weights_only=True)`` (no pickled code is run). ``meta`` records the
training distribution (``"spec"``), ``"k"`` (pins per scenario), ``"rotations"`` (test-time
augmentation: scores averaged over that many cyclic rotations of the topology order) and, for the k
controllers of ``pin_env/multi_pinning-v0``, ``"controllers"`` (k) and ``"rounds"`` (see
:mod:`pin_env.policies.controllers`).

The agent needs no environment: it reads any (system, period, gains): any N, any p, any n, any gain grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th

from pin_env.checks import check_int
from pin_env.core.ranking import tie_tolerance
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.models import resolve_model
from pin_env.policies.batch import batch_from_systems
from pin_env.policies.controllers import controller_scores
from pin_env.policies.network import NetConfig, SwitchingGraphNet, predict_scores, rotate_topologies, to_tensors

__all__ = ["FORMAT", "GraphPolicyAgent", "load_model", "save_model"]

FORMAT = "pin_env.switching-graph-net/1"


def save_model(path: str | Path, net: SwitchingGraphNet, meta: dict | None = None) -> None:
    """Write ``net`` (config, weights) and ``meta`` to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        Where to write the model.pt.
    net : SwitchingGraphNet
        The network.
    meta : dict, optional
        Metadata saved with it (training set, seed, ...).
    """
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        "format": FORMAT,
        "config": net.config.to_dict(),
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "meta": dict(meta or {}),
    }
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
    """(network, meta) of a model file or a shipped model's name; a ``ValidationError`` naming the file if not one.

    Parameters
    ----------
    path : str or Path
        A model.pt of :func:`save_model`, or the name of a shipped model (``pin-env models``).
    """
    path = resolve_model(path)
    if not path.is_file():
        raise ValidationError("model", str(path), "an existing model.pt file of a switching-graph network")
    try:
        data = th.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ValidationError(
            "model", str(path), f"a model.pt file written by save_model ({exc.__class__.__name__})"
        ) from None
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
    controllers : int
        k > 0: :meth:`select_set` plays the k controllers of ``pin_env/multi_pinning-v0``
        (:meth:`select_controllers`) instead of the greedy picks.
    rounds : int
        The controllers' rounds.
    verify_top : int
        0 (default): :meth:`select` returns the network's best (node, gain). K > 0: the *verified
        shortlist*: :meth:`select` computes the exact b (:func:`pin_env.core.speed.sync_speeds`, one
        process, one BLAS thread) of the network's K best candidates and returns the one with the
        smallest b (ties within :func:`pin_env.core.ranking.tie_tolerance`: the network's order). A
        learned screening step checked by the exact oracle, not the network alone: it costs K exact
        evaluations per decision. K ≥ N G checks every candidate (the oracle's choice up to ties).
        Single pins only: :meth:`select_set` and :meth:`select_controllers` refuse K > 0.

    Examples
    --------
    >>> from pin_env.policies.network import NetConfig, SwitchingGraphNet
    >>> from pin_env.scenarios import load_scenario
    >>> sc = load_scenario("paper-system-1")
    >>> agent = GraphPolicyAgent(SwitchingGraphNet(NetConfig()), verify_top=4)
    >>> agent.select(sc.system, 6.0, [5.0])  # 4 candidates: every node, so the oracle's pick
    Pinning(nodes=(1,), gains=(5.0,))
    """

    def __init__(
        self,
        net: SwitchingGraphNet,
        rotations: int = 1,
        name: str = "policy",
        controllers: int = 0,
        rounds: int = 1,
        verify_top: int = 0,
    ):
        self.net = net
        self.rotations = int(rotations)
        self.name = name
        self.controllers = int(controllers)
        self.rounds = int(rounds)
        self.verify_top = check_int(verify_top, "verify_top", 0)

    @classmethod
    def load(
        cls, path: str | Path, rotations: int | None = None, name: str = "policy", verify_top: int = 0
    ) -> GraphPolicyAgent:
        """Load a saved network (:func:`load_model`) as an agent.

        Parameters
        ----------
        path : str or Path
            A model.pt or a shipped model's name.
        rotations : int, optional
            Test-time rotations (default: the model's ``meta["rotations"]``).
        name : str
            The agent's name.
        verify_top : int
            The verified shortlist's size K (0: the network alone; see :class:`GraphPolicyAgent`).

        Returns
        -------
        GraphPolicyAgent
        """
        net, meta = load_model(path)
        return cls(
            net,
            rotations=meta.get("rotations", 1) if rotations is None else rotations,
            name=name,
            controllers=int(meta.get("controllers", 0)),
            rounds=int(meta.get("rounds", 1)),
            verify_top=verify_top,
        )

    def candidate_scores(
        self, system: SwitchedSystem, period: float, gains: Sequence[float], pinned: np.ndarray | None = None
    ) -> np.ndarray:
        """Scores (N, G), larger is better; ``pinned``: gains already on the nodes.

        Parameters
        ----------
        system, period : SwitchedSystem, float
            The scenario to score (any N and p) and its switching period T.
        gains : sequence of float
            The candidate gains.
        pinned : sequence of float, optional
            Gains already on the nodes (length N).
        """
        batch = batch_from_systems([system], [period], [gains], None if pinned is None else [pinned])
        return predict_scores(self.net, batch, self.rotations)[0, : system.num_nodes, : len(gains)]

    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        """Return the best (node, gain) by the network (ties: lowest node, then lowest gain index).

        With ``verify_top = K > 0``: the smallest exact b among the network's K best candidates
        (:meth:`verified_choice`).

        Parameters
        ----------
        system : SwitchedSystem
            The system to pin (any N).
        period : float
            Its period T.
        gains : sequence of float
            The gains to choose from.

        Returns
        -------
        Pinning
        """
        s = self.candidate_scores(system, period, gains)
        if self.verify_top:
            return self.verified_choice(system, period, gains, s)
        i, g = np.unravel_index(int(np.argmax(s)), s.shape)
        return Pinning.single(int(i), float(gains[g]))

    def verified_choice(
        self, system: SwitchedSystem, period: float, gains: Sequence[float], scores: np.ndarray
    ) -> Pinning:
        r"""Return the smallest exact b among the ``verify_top`` best candidates of ``scores``.

        The shortlist is the K = min(``verify_top``, N G) largest scores (ties: lowest node, then
        gain, as in :meth:`select`); their :math:`b = \ln\rho(R)/T` come from
        :func:`pin_env.core.speed.sync_speeds` (``n_jobs=1``, one BLAS thread), evaluated in
        node-major order as :func:`pin_env.core.ranking.rank_pinnings` does; the smallest wins, ties
        within :func:`pin_env.core.ranking.tie_tolerance` to the network's order. K = 1 is the
        network's pick (its b is computed all the same).

        Parameters
        ----------
        system, period : SwitchedSystem, float
            The scenario and its period T.
        gains : sequence of float
            The candidate gains (G of them).
        scores : numpy.ndarray, shape (N, G)
            The network's scores (:meth:`candidate_scores`), larger is better.

        Returns
        -------
        Pinning
        """
        grid = np.asarray(gains, dtype=float)
        flat = np.asarray(scores, dtype=float).ravel()
        order = np.argsort(-flat, kind="stable")[: max(1, min(self.verify_top, flat.size))]  # the network's order
        rows = np.sort(order)  # node-major, as rank_pinnings evaluates them
        w = np.zeros((rows.size, system.num_nodes))
        w[np.arange(rows.size), rows // grid.size] = grid[rows % grid.size]
        b = sync_speeds(system, w, period, n_jobs=1)[np.searchsorted(rows, order)]
        best = b.min()
        pick = int(order[np.flatnonzero(b <= best + tie_tolerance(best))[0]])
        return Pinning.single(pick // grid.size, float(grid[pick % grid.size]))

    def _score(self, t: dict[str, th.Tensor]) -> th.Tensor:
        """ŝ (B, M, G) averaged over the agent's rotations (smaller is better)."""
        p_min = int(t["topology_mask"].sum(1).min())
        shifts = range(max(1, min(self.rotations, p_min)))
        return sum(self.net(rotate_topologies(t, s))[0] for s in shifts) / len(shifts)

    @th.no_grad()
    def select_controllers(
        self, system: SwitchedSystem, period: float, gains: Sequence[float], k: int, rounds: int = 1
    ) -> tuple[Pinning, list[list[tuple[int, int]]]]:
        """Return the joint pinning of k controllers of ``pin_env/multi_pinning-v0``.

        The joint pinning of k controllers of ``pin_env/multi_pinning-v0`` after ``rounds`` rounds
        (:mod:`pin_env.policies.controllers`: the rule of
        :class:`~pin_env.policies.sb3.MultiControllerGraphPolicy`, deterministic), and every round's
        (node, gain index) per controller. Nodes pinned twice would add their gains (never happens: the
        rule masks the others' nodes).

        Parameters
        ----------
        system, period : SwitchedSystem, float
            The scenario the controllers act on.
        gains : sequence of float
            Their shared gain grid.
        k : int
            The number of controllers.
        rounds : int
            The environment's rounds.

        Raises
        ------
        ValidationError
            If ``verify_top`` > 0 (the verified shortlist is for single pins only).
        """
        self._single_pins_only()
        self.net.eval()
        t = to_tensors(batch_from_systems([system], [period], [gains]))
        N, M = system.num_nodes, t["node_mask"].shape[1]
        G = len(gains)
        pins: list[tuple[int, int]] = []
        history = []
        for done in range(rounds):
            own = th.zeros(k, M)
            total = th.zeros(M)
            for node, g in pins:
                total[node] += float(gains[g])
            for j, (node, g) in enumerate(pins):
                own[j, node] = float(gains[g])
            tk = {key: v.expand(k, *v.shape[1:]) for key, v in t.items()}
            s = controller_scores(
                self._score, tk, th.arange(k), own, total[None, :] - own, th.full((k,), done, dtype=th.long), k
            )
            flat = s[:, :N, :G].reshape(k, N * G).argmin(1)
            pins = [divmod(int(a), G) for a in flat]
            history.append(list(pins))
        return Pinning(tuple(n for n, _ in pins), tuple(float(gains[g]) for _, g in pins)), history

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int) -> Pinning:
        """Pin k nodes at gain ``gain``.

        K nodes at gain ``gain``: the k controllers' joint pinning if this is a multi-controller model
        (``controllers == k``), else greedily: each pick scored with the earlier picks pinned.

        Parameters
        ----------
        system : SwitchedSystem
            The system.
        period : float
            T.
        gain : float
            The gain of every pinned node.
        k : int
            The number of nodes.

        Raises
        ------
        ValidationError
            If ``verify_top`` > 0 (the verified shortlist is for single pins only).
        """
        self._single_pins_only()
        if self.controllers:
            if k != self.controllers:
                raise ValidationError("k", k, f"{self.controllers} (this model plays {self.controllers} controllers)")
            return self.select_controllers(system, period, [gain], k, self.rounds)[0]
        w = np.zeros(system.num_nodes)
        nodes: list[int] = []
        for _ in range(min(k, system.num_nodes)):
            s = self.candidate_scores(system, period, [gain], pinned=w)[:, 0]
            s[nodes] = -np.inf
            node = int(np.argmax(s))
            nodes.append(node)
            w[node] = gain
        return Pinning(tuple(nodes), (float(gain),) * len(nodes))

    def _single_pins_only(self) -> None:
        """Refuse the verified shortlist for k-pin picks (not implemented)."""
        if self.verify_top:
            raise ValidationError(
                "verify_top", self.verify_top, "0 for k-pin picks (the verified shortlist checks single pins only)"
            )

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reset.

        Parameters
        ----------
        seed : int, optional
            Ignored: the agent is deterministic.
        """

    def __repr__(self) -> str:
        extra = f", controllers={self.controllers}, rounds={self.rounds}" if self.controllers else ""
        extra += f", verify_top={self.verify_top}" if self.verify_top else ""
        return f"GraphPolicyAgent(rotations={self.rotations}{extra})"
