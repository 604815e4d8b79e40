"""k controllers of ``pin_env/multi_pinning-v0`` played by one switching-graph network (torch).

Every controller scores the (node, gain) candidates with the *same* network; what tells the controllers
apart is the pinned context each one feeds it (the network's input "gains already pinned",
:class:`~pin_env.policies.batch.ScenarioBatch` ``pinned``), chosen by the controller id j and the round:

* **First round** (nothing pinned yet; all controllers move at once): controller j plays step j of the
  network's greedy chain, i.e. its scores are those of the candidates given the chain's first j picks
  pinned (pick 0 = the best single pin, pick 1 = the best pin given pick 0, ...). Every controller computes
  the same chain, so k controllers land on k distinct nodes without talking.
* **Later round** r ≥ 2 (``rounds > 1``; every controller sees where all pins are): one controller moves,
  the *mover* m = (r − 2) mod k: it best-responds to the other controllers' pins (its scores given their
  gains pinned; nodes they hold are masked). The others keep their pin. A round is then one step of
  coordinate descent on the network's estimate of b, never a simultaneous move that could pile pins.

:func:`controller_scores` returns the scores of a batch of (observation, controller) rows; the SB3 policy
(:class:`pin_env.policies.sb3.MultiControllerGraphPolicy`) turns them into logits and the agent
(:meth:`pin_env.policies.agent.GraphPolicyAgent.select_controllers`) plays the rounds on a system directly;
both call this one function, so the agent's joint pinning is the env's.
"""

from __future__ import annotations

from collections.abc import Callable

import torch as th

__all__ = ["KEEP", "controller_scores", "greedy_chain"]

#: Score ŝ of a masked candidate (ŝ: predicted standardised b, smaller is better).
_MASKED = 1e6
#: Score of the kept pin of a controller that does not move (every other candidate gets ``_MASKED``).
KEEP = -1e6

Scorer = Callable[[dict[str, th.Tensor]], th.Tensor]


def _valid(t: dict[str, th.Tensor]) -> th.Tensor:
    return t["node_mask"][:, :, None] & t["gain_mask"][:, None, :]


def _masked(s: th.Tensor, t: dict[str, th.Tensor], taken: th.Tensor) -> th.Tensor:
    """``s`` with padding and the nodes in ``taken`` (B, M) set to the masked score."""
    ok = _valid(t) & ~taken[:, :, None]
    return th.where(ok, s, th.full_like(s, _MASKED))


def greedy_chain(score: Scorer, t: dict[str, th.Tensor], base: th.Tensor, steps: int) -> list[th.Tensor]:
    """Score ``steps`` greedy picks.

    Scores (B, M, G) of ``steps`` greedy picks: step i given ``base`` (B, M) plus picks 0 … i−1 pinned
    (each pick: the best-scored candidate not pinned yet; its gain joins ``pinned``).

    Parameters
    ----------
    score : callable
        ``score(t, pinned)``: scores (B, M, G) with the gains ``pinned`` (B, M) on the nodes.
    t : dict of Tensor
        The network's inputs.
    base : Tensor, shape (B, M)
        Gains pinned before the first pick.
    steps : int
        The number of picks.
    """
    pinned = base.clone()
    out = []
    for i in range(steps):
        s = _masked(score(dict(t, pinned=pinned)), t, pinned > 0)
        out.append(s)
        if i + 1 < steps:
            B, M, G = s.shape
            flat = s.detach().reshape(B, M * G).argmin(1)
            node, g = flat // G, flat % G
            pinned = pinned.clone()
            pinned[th.arange(B), node] += th.gather(t["gains"], 1, g[:, None])[:, 0]
    return out


def controller_scores(
    score: Scorer,
    t: dict[str, th.Tensor],
    controller: th.Tensor,
    own: th.Tensor,
    others: th.Tensor,
    rounds_done: th.Tensor,
    k: int,
) -> th.Tensor:
    """Scores ŝ (B, M, G), smaller is better, of controller ``controller[b]`` in each row b.

    Parameters
    ----------
    score : callable
        Network inputs (with ``pinned``) → ŝ (B, M, G).
    t : dict of tensors
        The network's inputs (:func:`pin_env.policies.network.to_tensors`); ``t["pinned"]`` is ignored.
    controller : (B,) long
        The controller id j.
    own : (B, M)
        The gain of this controller's pin on its node (0 elsewhere; all 0 before its first pin).
    others : (B, M)
        The other controllers' gains on every node.
    rounds_done : (B,) long
        Rounds played before this decision (0: the first round).
    k : int
        The number of controllers.

    A kept pin (a controller that does not move in a later round) gets ``KEEP`` on its own (node, gain) and
    ``_MASKED`` elsewhere (the gain: the grid's entry closest to its own gain).
    """
    B = controller.shape[0]
    first = rounds_done <= 0
    out = th.zeros(B, *_valid(t).shape[1:], dtype=t["adjacency"].dtype)
    if bool(first.any()):
        rows = th.nonzero(first)[:, 0]
        sub = {key: v[rows] for key, v in t.items()}
        steps = int(controller[rows].max()) + 1
        chain = th.stack(greedy_chain(score, sub, th.zeros_like(own[rows]), steps))  # (steps, b, M, G)
        out = out.index_copy(0, rows, chain[controller[rows], th.arange(len(rows))])
    later = ~first
    if bool(later.any()):
        rows = th.nonzero(later)[:, 0]
        sub = {key: v[rows] for key, v in t.items()}
        mover = (rounds_done[rows] - 1) % k == controller[rows]
        s = _masked(score(dict(sub, pinned=others[rows])), sub, others[rows] > 0)
        # a controller that keeps its pin: its node, at the grid gain closest to its own gain
        node = own[rows].argmax(1)
        w = own[rows].amax(1)
        g = (sub["gains"] - w[:, None]).abs().masked_fill(~sub["gain_mask"], float("inf")).argmin(1)
        keep = th.full_like(s, _MASKED)
        keep[th.arange(len(rows)), node, g] = KEEP
        out = out.index_copy(0, rows, th.where(mover[:, None, None], s, keep))
    return out
