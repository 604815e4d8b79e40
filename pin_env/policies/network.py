r"""The switching-graph network: a score for every (node, gain) candidate of a scenario (torch).

:class:`SwitchingGraphNet` reads a :class:`~pin_env.policies.batch.ScenarioBatch` (as tensors,
:func:`to_tensors`) and returns, for every scenario b, node i and gain g, a predicted *standardised*
speed ŝ[b, i, g] ≈ (b_ig − mean) / std over the scenario's candidates; the policy's score is −ŝ
(smaller b is better). Padded nodes and gains get +inf.

Architecture (no weight depends on N, p or G):

1. **Node stage.** A state h_i ∈ R^d per node, seeded from the node's degrees, is run through the
   topologies *in switching order*, ``rounds`` times: at topology k (held for τ_k = f_k T)

   .. math:: h_i \leftarrow h_i + \phi\big(h_i,\ \textstyle\sum_j \tfrac{Adj_k[i,j]}{d^{in}_{k,i}} h_j,\
             \sum_j \tfrac{Adj_k[j,i]}{d^{out}_{k,i}} h_j,\ x_{k,i},\ s_k,\ c\big)

   with one MLP φ shared by all topologies; x_{k,i}: degrees of i in topology k (also scaled by r τ_k),
   s_k: f_k, ln τ_k, ln rτ_k; c: ln T, ln r and the eigenvalue summary of A and Λ (with
   ``pencil``: plus a linear image of the growth rate of A − μΛ along μ). A padded topology
   is skipped; padded nodes stay 0 and send nothing.
2. **Candidate stage.** For every candidate (i, g), a state z ∈ R^{M×d₂} seeded from h and a marker on
   node i carrying gain g (w, ln(1 + w τ_k), w · min Re λ(Λ)) runs through the same ordered steps with
   its own shared MLP ψ. With more than ``max_candidates`` candidates only the best ``max_candidates``
   by a node-stage head get this stage (large N); the others rank after them, by that head.
3. **Readout.** ŝ[i, g] = χ(z_i, mean_j z_j, h_i, gain features, c) (the node-stage head ŝ⁰ uses h_i only).

With ``per_mode`` (Λ-aware), stages 1–2 run once per distinct eigenmode λ_j of Λ
(:func:`~pin_env.policies.batch.decoupled_modes`) with the period scaled by s_j = max(|Re λ_j|, 0.05), so
τ_k → s_j τ_k, rτ_k → s_j rτ_k, wτ_k → s_j wτ_k: the Λ = I problem that mode j would be if A and Λ commuted
(b = max_j [a_j + λ_j g(λ_j T)]). The node-stage heads are pooled per node, and the readout's inputs per
candidate, by a softmax over the modes of a learned score of (Re λ_j, |Im λ_j|, a_j, ln s_j, sign Re λ_j) and
that mode's state (permutation-invariant in the modes; padded modes weigh 0). The candidates are chosen once,
from the pooled node-stage head. With one mode (Λ = I) the weights are exactly 1 and the network is the plain
one; the scorers' last layers start at zero (uniform weights), so it warm-starts from a plain network.

Permuting the nodes permutes the outputs (every operation is a per-node map or a sum over
neighbours); a cyclic rotation of the topology order leaves the monodromy's spectrum unchanged, so
:func:`predict_scores` may average over rotations (test-time augmentation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch as th
from torch import nn

from pin_env.errors import ValidationError
from pin_env.policies.batch import NUM_MODE_FEATURES, NUM_PENCIL_FEATURES, ScenarioBatch

__all__ = ["NetConfig", "SwitchingGraphNet", "listwise_loss", "predict_scores", "rotate_topologies", "to_tensors"]

_BIG = 1e6


@dataclass(frozen=True)
class NetConfig:
    """Sizes of :class:`SwitchingGraphNet`.

    Parameters
    ----------
    hidden : int
        Width of the node stage.
    candidate_hidden : int
        Width of the candidate stage.
    rounds : int
        Message-passing rounds of the node stage.
    candidate_rounds : int
        Rounds of the candidate stage.
    max_candidates : int
        Most candidates in the candidate stage.
    candidate_gains : bool
        Candidates are (node, gain) pairs (True) or nodes, the gain entering at the readout (False, G× cheaper).
    train_candidates : int
        Candidates in the candidate stage while training (0: all; else the best by the node-stage head).
    marker_gain_from_head : bool
        With node candidates: the marker carries each node's best gain by the node-stage head (True) or
        the grid's largest gain (False); True matters where a smaller gain can be faster (Λ with Re λ < 0).
    pencil : bool
        Also read the growth rate of A − μΛ along μ (:func:`~pin_env.policies.batch.pencil_features`),
        through a linear map added to the eigenvalue summary (initialised to zero, so a network without it
        warm-starts unchanged).
    per_mode : bool
        Run the node and candidate stages once per distinct eigenmode of Λ with the period scaled by it, and
        pool them with learned weights (see the module docstring; needs ``mode_spectrum`` in the inputs).
    """

    hidden: int = 32
    candidate_hidden: int = 16
    rounds: int = 2
    candidate_rounds: int = 1
    max_candidates: int = 64
    candidate_gains: bool = True
    train_candidates: int = 0
    marker_gain_from_head: bool = False
    pencil: bool = False
    per_mode: bool = False

    def to_dict(self) -> dict:
        """Return the configuration as a plain dict (saved with the weights)."""
        return asdict(self)


def to_tensors(batch: ScenarioBatch) -> dict[str, th.Tensor]:
    """Return the batch's arrays as float32 / bool tensors.

    Parameters
    ----------
    batch : ScenarioBatch
        A padded batch.
    """
    return {k: th.as_tensor(np.ascontiguousarray(v)) for k, v in vars(batch).items()}


def rotate_topologies(t: dict[str, th.Tensor], shift: int) -> dict[str, th.Tensor]:
    """Return the same scenarios with the topology order rotated by ``shift`` (each within its own p).

    Parameters
    ----------
    t : dict of Tensor
        The network's inputs.
    shift : int
        Rotate the switching order by this many topologies.
    """
    mask = t["topology_mask"]
    B, P = mask.shape
    p = mask.sum(1, keepdim=True).clamp(min=1)
    k = th.arange(P).expand(B, P)
    idx = th.where(k < p, (k + shift) % p, k)
    out = dict(t)
    out["adjacency"] = th.gather(t["adjacency"], 1, idx[:, :, None, None].expand_as(t["adjacency"]))
    out["dwell"] = th.gather(t["dwell"], 1, idx)
    return out


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.LayerNorm(i), nn.Linear(i, h), nn.SiLU(), nn.Linear(h, o))


def _zero_last(m: nn.Sequential) -> nn.Sequential:
    nn.init.zeros_(m[-1].weight)
    nn.init.zeros_(m[-1].bias)
    return m


def _mode_pool(x: th.Tensor, logits: th.Tensor, mmask: th.Tensor) -> th.Tensor:
    """Σ_k softmax_k(logits)[k] x[:, k] over the real modes (x: (B, K, ...), logits: (B, K, ...) or fewer axes)."""
    neg = th.full_like(logits, -float("inf"))
    mask = mmask.reshape(mmask.shape + (1,) * (logits.dim() - 2))
    alpha = th.softmax(th.where(mask, logits, neg), 1)
    alpha = alpha.reshape(alpha.shape + (1,) * (x.dim() - alpha.dim()))
    return (alpha * x).sum(1)


class SwitchingGraphNet(nn.Module):
    """See the module docstring. ``forward(t)`` → (ŝ (B, M, G), ŝ⁰ (B, M, G)).

    Parameters
    ----------
    config : NetConfig, optional
        The sizes (default :class:`NetConfig()`).
    """

    NODE_FEATURES = 6
    STEP_FEATURES = 4
    GLOBAL_FEATURES = 2 + NUM_MODE_FEATURES
    GAIN_FEATURES = 4
    MODE_FEATURES = 5
    MIN_MODE_SCALE = 0.05

    def __init__(self, config: NetConfig | None = None):
        super().__init__()
        self.config = config or NetConfig()
        d, d2 = self.config.hidden, self.config.candidate_hidden
        nf, sf, gf, wf = self.NODE_FEATURES, self.STEP_FEATURES, self.GLOBAL_FEATURES, self.GAIN_FEATURES
        self.seed = _mlp(nf + gf, d, d)
        self.step = _mlp(3 * d + nf + sf + gf, 2 * d, d)
        self.head0 = _mlp(d + wf + gf, d, 1)
        self.cand_seed = nn.Linear(d, d2)
        self.marker = nn.Linear(wf, d2)
        self.cand_step = _mlp(3 * d2 + 2 + nf + sf + gf, 2 * d2, d2)
        self.head = _mlp(2 * d2 + d + wf + gf, d, 1)
        if self.config.pencil:
            self.pencil = nn.Linear(NUM_PENCIL_FEATURES, NUM_MODE_FEATURES)
            nn.init.zeros_(self.pencil.weight)
            nn.init.zeros_(self.pencil.bias)
        if self.config.per_mode:
            mf = self.MODE_FEATURES
            self.mode_attn0 = _zero_last(_mlp(mf + d, d, 1))
            head_in = 2 * d2 + d + wf + gf
            self.mode_attn = _zero_last(_mlp(mf + head_in, d, 1))

    def _mode_copies(self, t: dict[str, th.Tensor]):
        """Return the inputs repeated once per mode (period scaled), K, the mode features and the mode mask."""
        spec = t.get("mode_spectrum")
        if spec is None or bool(th.isnan(spec[:, 0, 0]).any()):
            expected = "decoupled_modes(A, Λ) of every scenario (records labelled before it)"
            raise ValidationError("mode_spectrum", "missing or NaN", expected)
        B, K, _ = spec.shape
        mmask = ~th.isnan(spec[..., 0])
        spec = th.nan_to_num(spec.float())
        re, im, growth = spec.unbind(-1)
        scale = th.where(mmask, re.abs().clamp(min=self.MIN_MODE_SCALE), th.ones_like(re))
        mfeat = th.stack([re, im, growth, th.log(scale), th.sign(re)], -1) * mmask[..., None]
        rep = {k: v.repeat_interleave(K, 0) for k, v in t.items() if k != "mode_spectrum"}
        rep["period"] = rep["period"] * scale.reshape(-1)
        return rep, K, mfeat, mmask

    def _modes(self, t: dict[str, th.Tensor]) -> th.Tensor:
        """Return the eigenvalue summary of A and Λ (plus the pencil map's image with ``config.pencil``)."""
        if not self.config.pencil:
            return t["modes"]
        pencil = t.get("pencil")
        if pencil is None or bool(th.isnan(pencil).any()):
            raise ValidationError(
                "pencil", "missing or NaN", "pencil_features(A, Λ) of every scenario (records labelled before it)"
            )
        return t["modes"] + self.pencil(pencil)

    # --- features ------------------------------------------------------------------------------
    def _features(self, t: dict[str, th.Tensor]):
        adj = t["adjacency"]
        B, P, M, _ = adj.shape
        nmask = t["node_mask"].float()
        tau = (t["dwell"] * t["period"][:, None]).clamp(min=1e-6)  # (B, P)
        rt = t["r"][:, None] * tau
        d_in, d_out = adj.sum(-1), adj.sum(-2)  # (B, P, M)
        a_in = adj / d_in.clamp(min=1e-6)[..., None]
        a_out = adj.transpose(-1, -2) / d_out.clamp(min=1e-6)[..., None]
        pinned = t["pinned"][:, None, :].expand(B, P, M)
        node = th.stack(
            [
                th.log1p(d_in),
                th.log1p(d_out),
                (d_in <= 0).float(),
                th.log1p(rt[..., None] * d_in),
                th.log1p(rt[..., None] * d_out),
                th.log1p(pinned * tau[..., None]),
            ],
            -1,
        )
        node = node * (nmask[:, None, :, None] * t["topology_mask"].float()[:, :, None, None])
        step = th.stack([t["dwell"], th.log(tau), th.log(rt.clamp(min=1e-6)), tau / (1 + tau)], -1)
        glob = th.cat([th.log(t["period"])[:, None], th.log(t["r"].clamp(min=1e-6))[:, None], self._modes(t)], -1)
        w = t["gains"]  # (B, G)
        wmax = w.max(1, keepdim=True).values.clamp(min=1e-6)
        lam_min = t["modes"][:, 3:4]
        gain = th.stack([w / wmax, th.log1p(w), th.log1p(w * t["period"][:, None]), w * th.clamp(lam_min, max=0.0)], -1)
        return a_in, a_out, node, step, glob, gain, tau

    def _marker_gain(self, gain: th.Tensor, gains: th.Tensor, cg: th.Tensor, g_best: th.Tensor):
        """Return the gain features (BK, C, wf) and gain (BK, C) that each candidate's marker carries."""
        cfg = self.config
        BK, C = cg.shape
        if cfg.candidate_gains:
            return th.gather(gain, 1, cg[..., None].expand(BK, C, gain.shape[-1])), th.gather(gains, 1, cg)
        if cfg.marker_gain_from_head:  # the node's best gain by the node-stage head
            return th.gather(gain, 1, g_best[..., None].expand(BK, C, gain.shape[-1])), th.gather(gains, 1, g_best)
        return gain.amax(1, keepdim=True).expand(BK, C, -1), gains.amax(1, keepdim=True).expand(BK, C)  # largest

    # --- forward -------------------------------------------------------------------------------
    def forward(self, t: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """Return the scores and the per-scenario summary of a batch (torch's ``forward``)."""
        cfg = self.config
        K = 1
        if cfg.per_mode:  # one copy per mode of Λ: batch index b * K + k
            t, K, mfeat, mmask = self._mode_copies(t)
        a_in, a_out, node, step, glob, gain, tau = self._features(t)
        BK, P, M, _ = a_in.shape
        B = BK // K
        G = gain.shape[1]
        nmask = t["node_mask"].float()[..., None]  # (BK, M, 1)
        tmask = t["topology_mask"]
        p_real = tmask.sum(1).clamp(min=1).float()
        mean_node = node.sum(1) / p_real[:, None, None]
        gb = glob[:, None, :].expand(BK, M, glob.shape[-1])
        h = self.seed(th.cat([mean_node, gb], -1)) * nmask
        for _ in range(cfg.rounds):
            for k in range(P):
                x = th.cat(
                    [h, a_in[:, k] @ h, a_out[:, k] @ h, node[:, k], step[:, k, None, :].expand(BK, M, -1), gb], -1
                )
                h_new = (h + self.step(x)) * nmask
                h = th.where(tmask[:, k, None, None], h_new, h)
        # node-stage head
        hg = th.cat(
            [
                h[:, :, None, :].expand(BK, M, G, -1),
                gain[:, None].expand(BK, M, G, -1),
                glob[:, None, None, :].expand(BK, M, G, -1),
            ],
            -1,
        )
        s0 = self.head0(hg).squeeze(-1)
        invalid = ~(t["node_mask"][:, :, None] & t["gain_mask"][:, None, :])
        s0 = s0.masked_fill(invalid, _BIG)
        if cfg.per_mode:  # pool the node-stage heads per node; the candidates are chosen once, from the pool
            invalid = invalid[::K]
            mf = mfeat[:, :, None, :].expand(B, K, M, -1)
            logit0 = self.mode_attn0(th.cat([mf, h.reshape(B, K, M, -1)], -1)).squeeze(-1)  # (B, K, M)
            s0 = _mode_pool(s0.reshape(B, K, M, G), logit0, mmask).masked_fill(invalid, _BIG)
        # candidates: all (i, g) (or all nodes i), or the best max_candidates by s0
        Gc = G if cfg.candidate_gains else 1
        flat0 = s0.reshape(B, M, G // Gc, Gc).amin(2).reshape(B, M * Gc)
        limit = (cfg.train_candidates or M * Gc) if self.training else cfg.max_candidates
        C = min(M * Gc, limit)
        cand = th.topk(-flat0.detach(), C, dim=1).indices if C < M * Gc else th.arange(M * Gc).expand(B, M * Gc)
        ci, cg = cand // Gc, cand % Gc  # (B, C)
        g_best = th.gather(s0.detach().argmin(2), 1, ci)  # (B, C): the node's best gain by the node-stage head
        if K > 1:  # the same candidates in every mode's copy
            cand, ci, cg, g_best = (x.repeat_interleave(K, 0) for x in (cand, ci, cg, g_best))
        onehot = nn.functional.one_hot(ci, M).float()  # (BK, C, M)
        gfeat, w_c = self._marker_gain(gain, t["gains"], cg, g_best)
        z = self.cand_seed(h)[:, None] + onehot[..., None] * self.marker(gfeat)[:, :, None, :]
        z = z * nmask[:, None]
        gc = glob[:, None, None, :].expand(BK, C, M, glob.shape[-1])
        for _ in range(cfg.candidate_rounds):
            for k in range(P):
                mark = th.stack([onehot, onehot * th.log1p(w_c[..., None] * tau[:, k, None, None])], -1)
                x = th.cat(
                    [
                        z,
                        a_in[:, k, None] @ z,
                        a_out[:, k, None] @ z,
                        mark,
                        node[:, k, None].expand(BK, C, M, -1),
                        step[:, k, None, None, :].expand(BK, C, M, -1),
                        gc,
                    ],
                    -1,
                )
                z_new = (z + self.cand_step(x)) * nmask[:, None]
                z = th.where(tmask[:, k, None, None, None], z_new, z)
        z_at = (onehot[..., None] * z).sum(2)  # (BK, C, d2)
        z_mean = (z * nmask[:, None]).sum(2) / nmask.sum(1)[:, None].clamp(min=1)
        h_at = th.gather(h, 1, ci[..., None].expand(BK, C, h.shape[-1]))
        if cfg.candidate_gains:
            feats = th.cat([z_at, z_mean, h_at, gfeat, glob[:, None, :].expand(BK, C, -1)], -1)
        else:  # one readout per gain of each node candidate
            feats = th.cat(
                [
                    z_at[:, :, None].expand(BK, C, G, -1),
                    z_mean[:, :, None].expand(BK, C, G, -1),
                    h_at[:, :, None].expand(BK, C, G, -1),
                    gain[:, None].expand(BK, C, G, -1),
                    glob[:, None, None, :].expand(BK, C, G, -1),
                ],
                -1,
            )
        if cfg.per_mode:  # pool the readout's inputs per candidate (per (node, gain) without candidate gains)
            feats = feats.reshape(B, K, *feats.shape[1:])
            mf = mfeat.reshape(B, K, *(1,) * (feats.dim() - 3), -1).expand(*feats.shape[:-1], -1)
            logit = self.mode_attn(th.cat([mf, feats], -1)).squeeze(-1)  # (B, K, C[, G])
            feats = _mode_pool(feats, logit, mmask)
            cand, ci = cand[::K], ci[::K]
        if cfg.candidate_gains:
            s_c = self.head(feats).squeeze(-1)  # (B, C)
            idx = cand
        else:
            s_c = self.head(feats).squeeze(-1).reshape(B, C * G)
            idx = (ci[..., None] * G + th.arange(G)).reshape(B, C * G)
        s = th.full((B, M * G), _BIG, dtype=s_c.dtype).scatter(1, idx, s_c).reshape(B, M, G)
        s = th.where(invalid, th.full_like(s, _BIG), s)
        if idx.shape[1] < M * G:  # candidates without the candidate stage rank after those with it, by s0
            done = th.zeros(B, M * G, dtype=th.bool).scatter(1, idx, True).reshape(B, M, G)
            s = th.where(done | invalid, s, s0 + s_c.detach().amax(1)[:, None, None] + 1.0)
        return s, s0


def standardise(speeds: th.Tensor, valid: th.Tensor) -> th.Tensor:
    """(b − mean) / std over each scenario's valid candidates (0 where invalid).

    Parameters
    ----------
    speeds : Tensor, shape (B, M, G)
        Exact b of every candidate.
    valid : Tensor of bool, shape (B, M, G)
        The real candidates.
    """
    x = th.where(valid, speeds, th.zeros_like(speeds))
    n = valid.flatten(1).sum(1).clamp(min=1).float()
    mean = x.flatten(1).sum(1) / n
    var = (th.where(valid, speeds - mean[:, None, None], th.zeros_like(speeds)) ** 2).flatten(1).sum(1) / n
    std = var.sqrt().clamp(min=1e-9)
    return th.where(valid, (speeds - mean[:, None, None]) / std[:, None, None], th.zeros_like(speeds))


def listwise_loss(
    pred: th.Tensor,
    speeds: th.Tensor,
    valid: th.Tensor,
    temperature: float = 0.25,
    column_weight: float = 0.0,
    max_column_scale: float = 50.0,
    top_weight: float = 0.0,
    top_count: int = 8,
) -> th.Tensor:
    """Return the listwise loss of predicted scores against the speeds.

    Cross-entropy between softmax(−target/τ) and softmax(−pred/τ) over each scenario's candidates,
    plus the mean squared error of pred against the standardised speeds (the target).

    With ``column_weight`` > 0, plus that weight times a cross-entropy over the nodes of the best gain's
    column g* alone, at the sharper temperature τ / ρ with ρ = clip(σ / σ_g*, 1, ``max_column_scale``)
    (σ: the std of b over all candidates, σ_g*: over the nodes at g*), divided by ρ (so its gradient is
    no larger than the first term's). Where the gains' spread dwarfs the nodes' (Λ with an eigenvalue of
    negative real part: the best and second-best node differ by about 1 % of σ) the first term carries
    almost no signal about the node; this one does.

    With ``top_weight`` > 0, plus that weight times the same kind of cross-entropy over each scenario's
    ``top_count`` best candidates by the label, sharpened by ρ = clip(σ / σ_top, 1, ``max_column_scale``)
    (σ_top: the std of b over those candidates) and divided by ρ: where the best few are near-ties (large N,
    Λ = I) it resolves their order, which the whole-vector softmax sees only at a few % of σ.

    Parameters
    ----------
    pred : Tensor, shape (B, M, G)
        Predicted standardised b.
    speeds : Tensor, shape (B, M, G)
        Exact b.
    valid : Tensor of bool, shape (B, M, G)
        The real candidates.
    temperature : float
        τ of the softmaxes.
    column_weight : float
        Weight of the best-gain column's node cross-entropy (0: none).
    max_column_scale : float
        Largest sharpening ρ of that term (and of the top-set term).
    top_weight : float
        Weight of the top-set term (0: none).
    top_count : int
        Candidates in the top set.
    """
    target = standardise(speeds, valid)
    neg = th.finfo(pred.dtype).min / 4
    logits = th.where(valid, -pred / temperature, th.full_like(pred, neg)).flatten(1)
    goal = th.where(valid, -target / temperature, th.full_like(pred, neg)).flatten(1)
    ce = -(th.softmax(goal, 1) * th.log_softmax(logits, 1)).sum(1).mean()
    mse = (th.where(valid, pred - target, th.zeros_like(pred)) ** 2).flatten(1).sum(1) / valid.flatten(1).sum(1)
    loss = ce + mse.mean()
    if column_weight > 0:
        loss = loss + column_weight * _best_column_loss(pred, target, valid, temperature, max_column_scale)
    if top_weight > 0:
        loss = loss + top_weight * _top_set_loss(pred, target, valid, temperature, max_column_scale, top_count)
    return loss


def _sharpened_ce(p: th.Tensor, t: th.Tensor, v: th.Tensor, temperature: float, max_scale: float) -> th.Tensor:
    """Cross-entropy over the entries v of each row at temperature τ / ρ, ρ = clip(1 / std(t), 1, max), over ρ."""
    n = v.sum(1).clamp(min=1).float()
    mean = th.where(v, t, th.zeros_like(t)).sum(1) / n
    std = ((th.where(v, t - mean[:, None], th.zeros_like(t)) ** 2).sum(1) / n).sqrt()
    rho = (1.0 / std.clamp(min=1e-9)).clamp(1.0, max_scale).detach()[:, None]  # t is in units of σ
    neg = th.finfo(p.dtype).min / 4
    logits = th.where(v, -p * rho / temperature, th.full_like(p, neg))
    goal = th.where(v, -t * rho / temperature, th.full_like(t, neg))
    ce = -(th.softmax(goal, 1) * th.log_softmax(logits, 1)).sum(1)
    return (ce / rho[:, 0]).mean()


def _top_set_loss(
    pred: th.Tensor, target: th.Tensor, valid: th.Tensor, temperature: float, max_scale: float, count: int
) -> th.Tensor:
    """:func:`_sharpened_ce` over each scenario's ``count`` best candidates by the label."""
    B = target.shape[0]
    flat_t = th.where(valid, target, th.full_like(target, float("inf"))).reshape(B, -1)
    k = min(count, flat_t.shape[1])
    idx = th.topk(-flat_t, k, dim=1).indices
    v = th.gather(valid.reshape(B, -1), 1, idx)
    t = th.where(v, th.gather(target.reshape(B, -1), 1, idx), th.zeros(B, k, dtype=target.dtype))
    return _sharpened_ce(th.gather(pred.reshape(B, -1), 1, idx), t, v, temperature, max_scale)


def _best_column_loss(
    pred: th.Tensor, target: th.Tensor, valid: th.Tensor, temperature: float, max_scale: float
) -> th.Tensor:
    """Cross-entropy over the nodes of each scenario's best gain at temperature τ / ρ, divided by ρ."""
    B, M, G = target.shape
    best = th.where(valid, target, th.full_like(target, float("inf"))).flatten(1).argmin(1) % G  # (B,)
    idx = best[:, None, None].expand(B, M, 1)
    t_col, p_col = th.gather(target, 2, idx)[..., 0], th.gather(pred, 2, idx)[..., 0]
    v_col = th.gather(valid, 2, idx)[..., 0]
    return _sharpened_ce(p_col, t_col, v_col, temperature, max_scale)


@th.no_grad()
def predict_scores(net: SwitchingGraphNet, batch: ScenarioBatch, rotations: int = 1) -> np.ndarray:
    """Return the network's scores of every candidate.

    Scores (B, M, G), larger is better (−ŝ averaged over ``rotations`` cyclic rotations of the
    topology order); −inf on padding.

    Parameters
    ----------
    net : SwitchingGraphNet
        The network.
    batch : ScenarioBatch
        The scenarios.
    rotations : int
        Average over this many cyclic rotations of the topology order.
    """
    net.eval()
    t = to_tensors(batch)
    p_min = int(t["topology_mask"].sum(1).min())
    shifts = range(max(1, min(rotations, p_min)))
    total = sum(net(rotate_topologies(t, s))[0] for s in shifts) / len(shifts)
    valid = t["node_mask"][:, :, None] & t["gain_mask"][:, None, :]
    return th.where(valid, -total, th.full_like(total, -np.inf)).numpy()
