"""Recurrent networks: one LSTM per network, run over whole sequences in one call.

Inputs at step t are the features of ``o_t`` and the previous action ``a_{t-1}`` (zeros before
the first action), each embedded by a one-layer MLP (Ni et al. 2022). The head sees the LSTM
output and, as a shortcut, the current observation embedding, so what ``p_hat`` says now need
not travel through the recurrence. Heads output one value per action (discrete SAC).

:class:`ThresholdActor` is an actor whose P(LOCALIZE) rises with the current ``p_hat`` by
construction: the network sees everything but the current ``p_hat`` and says where the
threshold lies and how sharp it is. A fixed threshold on ``p_hat`` is one of its policies.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from uwloc.errors import UwlocError
from uwloc.rl.config import BUDGET_INPUTS, FeatureConfig, NetConfig
from uwloc.rl.features import budget_input

N_ACTIONS = 2
Hidden = tuple[torch.Tensor, torch.Tensor]


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class RecurrentNet(nn.Module):
    """Embeddings, an LSTM and ``heads`` output heads of ``N_ACTIONS`` values each."""

    def __init__(self, feature_dim: int, net: NetConfig, layers: tuple[int, ...],
                 heads: int = 1) -> None:
        super().__init__()
        self.obs_embed = nn.Sequential(nn.Linear(feature_dim, net.obs_embed), nn.ReLU())
        self.action_embed = nn.Sequential(nn.Linear(N_ACTIONS, net.action_embed), nn.ReLU())
        self.lstm = nn.LSTM(net.obs_embed + net.action_embed, net.lstm_hidden, batch_first=True)
        head_in = net.lstm_hidden + net.obs_embed
        self.heads = nn.ModuleList(
            mlp([head_in, *layers, N_ACTIONS]) for _ in range(heads)
        )

    def forward(self, features: torch.Tensor, prev_actions: torch.Tensor,
                hidden: Hidden | None = None, lengths: torch.Tensor | None = None,
                ) -> tuple[torch.Tensor, Hidden | None]:
        """``features`` (B, T, F), ``prev_actions`` (B, T, 2) one-hot -> values
        (heads, B, T, 2) and the final hidden state.

        ``lengths`` (B,): the real steps of each sequence (an update's padded batch, started
        from a zero state; no hidden state comes back). The sequences then run in groups of
        similar length (:func:`length_groups`), each cut to its own longest: the same values
        on the real steps for a fraction of the work (padding every episode to the longest
        of 16 tripled it, BENCHMARKS.md); past a sequence's end they mean nothing (0 past
        its group's longest), and the update masks them."""
        if lengths is None:
            return self._run(features, prev_actions, hidden)
        if hidden is not None:
            raise ValueError("RecurrentNet: lengths run from a zero state; pass no hidden")
        groups = length_groups(lengths)
        if len(groups) == 1 and groups[0][1] == features.shape[1]:
            return self._run(features, prev_actions, None)[0], None
        out = features.new_zeros((len(self.heads), *features.shape[:2], N_ACTIONS))
        for rows, t in groups:
            values, _ = self._run(features[rows, :t], prev_actions[rows, :t], None)
            out[:, rows, :t] = values
        return out, None

    def _run(self, features: torch.Tensor, prev_actions: torch.Tensor,
             hidden: Hidden | None) -> tuple[torch.Tensor, Hidden]:
        e = self.obs_embed(features)
        x = torch.cat([e, self.action_embed(prev_actions)], dim=-1)
        if hidden is not None and x.shape[1] == 1 and not torch.is_grad_enabled():
            out, hidden = self._lstm_step(x, hidden)  # acting: one step, no gradient
        else:
            out, hidden = self.lstm(x, hidden)
        z = torch.cat([out, e], dim=-1)
        return torch.stack([head(z) for head in self.heads]), hidden

    def _lstm_step(self, x: torch.Tensor, hidden: Hidden) -> tuple[torch.Tensor, Hidden]:
        """One step of ``self.lstm`` from ``hidden`` for inputs (B, 1, I), in plain tensor
        operations: what the LSTM computes (gates i, f, g, o), for a third of the time its
        module takes on a single step (decision latency, BENCHMARKS.md issue 16)."""
        lstm = self.lstm
        h, c = hidden[0][0], hidden[1][0]  # (B, H)
        gates = torch.addmm(lstm.bias_ih_l0, x[:, 0], lstm.weight_ih_l0.t())
        gates = torch.addmm(gates, h, lstm.weight_hh_l0.t()).add_(lstm.bias_hh_l0)
        i, f, g, o = gates.chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h[:, None], (h[None], c[None])


# A group's fixed cost in padded steps: one more pass of every layer costs about this many
# steps of work (measured on an update's shapes, BENCHMARKS.md issue 16)
GROUP_COST = 192


def length_groups(lengths: torch.Tensor, group_cost: float | None = None
                  ) -> list[tuple[torch.Tensor, int]]:
    """The sequences split into groups of similar length, each as (rows, its longest), so
    that the padded steps summed over the groups plus ``group_cost`` (default
    :data:`GROUP_COST`) per group is least: contiguous runs of the sequences sorted by
    length, by dynamic programming (B**2 / 2 steps for a batch of B)."""
    if group_cost is None:
        group_cost = GROUP_COST
    order = torch.argsort(lengths, descending=True, stable=True)
    sorted_lengths = lengths[order].tolist()
    b = len(sorted_lengths)
    best = [0.0] * (b + 1)  # best[j]: the least cost of the first j sequences
    cut = [0] * (b + 1)
    for j in range(1, b + 1):
        best[j], cut[j] = min((best[i] + (j - i) * sorted_lengths[i] + group_cost, i)
                              for i in range(j))
    groups = []
    j = b
    while j > 0:
        i = cut[j]
        groups.append((order[i:j], int(sorted_lengths[i])))
        j = i
    return groups[::-1]


# log(p_hat + P_FLOOR): a p_hat of 0 reads as this much, so no finite threshold below it
P_FLOOR = 1e-3
INIT_THRESHOLD = 0.02  # tp:0.02, the fixed threshold the free actor is measured against
PACE_FACTOR = 2.0  # the paced actor starts at bp:2: LOCALIZE where p_hat > 2 left / d_hat
# the columns the paced actor's network does not see: it cannot undo pacing's budget term
PACED_BLIND = [BUDGET_INPUTS.index(k) for k in ("c_hat", "budget_left", "slack")]
# the column of the p_hat summed since the last fix, current one included (the history inputs
# have it at the same place: p_hat, d_hat, moves since the fix, risk since the fix)
RISK_SINCE_FIX = BUDGET_INPUTS.index("risk_since_fix")


class ThresholdActor(RecurrentNet):
    """An actor monotone in the current ``p_hat``: LOCALIZE's logit over MOVE's is
    ``softplus(s) * (log(p_hat + P_FLOOR) - m)`` with ``m`` (a log threshold) and ``s`` (its
    sharpness) from a :class:`RecurrentNet` that is blind to the current ``p_hat``.

    Why: the free actor spends its fixes where a fixed threshold would not (54 % of them at
    ``p_hat`` 0 on a validation map, BENCHMARKS.md issue 16); here the greedy policy
    localizes exactly when ``p_hat`` passes a threshold that the budget, the route and the
    history may move. The blind inputs: the current ``p_hat`` (column 0) zeroed, and with the
    history or budget inputs the risk since the last fix (column 3) without it.

    ``paced``: the threshold is ``m`` plus budget pacing's, ``log(budget left / d_hat)``, and
    the network does not see the budget (c_hat, budget left, slack), so the threshold follows
    the budget by construction and the network learns where along a route to deviate.
    Measured on validation maps in BENCHMARKS.md (issue 16, "An actor that is a threshold on
    ``p_hat``"); opt-in, not the shipped policy's.
    """

    def __init__(self, features: FeatureConfig, net: NetConfig, paced: bool = False) -> None:
        super().__init__(features.dim, net, net.actor_layers, heads=1)
        self.feature_config = features
        self.p_scale = float(features.p_scale)
        self.has_history = bool(features.history or features.budget)
        self.paced = paced

    def forward(self, features: torch.Tensor, prev_actions: torch.Tensor,
                hidden: Hidden | None = None, lengths: torch.Tensor | None = None,
                ) -> tuple[torch.Tensor, Hidden | None]:
        p_col = features[..., 0]
        blind = features.clone()
        blind[..., 0] = 0.0
        if self.has_history:
            blind[..., RISK_SINCE_FIX] = (features[..., RISK_SINCE_FIX] - p_col).clamp_min(0.0)
        if self.paced:  # the budget reaches the threshold through pacing's term alone
            blind[..., PACED_BLIND] = 0.0
        out, hidden = super().forward(blind, prev_actions, hidden, lengths)  # (1, B, T, 2)
        log_threshold, sharpness = out[0].unbind(-1)
        if self.paced:  # the network's threshold is relative to budget pacing's
            log_threshold = log_threshold + self._log_pace(features)
        log_p = torch.log(p_col / self.p_scale + P_FLOOR)
        delta = nn.functional.softplus(sharpness) * (log_p - log_threshold)
        return torch.stack([torch.zeros_like(delta), delta], dim=-1)[None], hidden

    def _log_pace(self, features: torch.Tensor) -> torch.Tensor:
        """log(budget left / steps to go): budget pacing's threshold on ``p_hat``, less its
        factor (``bp:2`` localizes where ``p_hat`` exceeds twice this), from the budget
        inputs (neither reads the current ``p_hat``)."""
        left = budget_input(features, self.feature_config, "budget_left")
        d_hat = budget_input(features, self.feature_config, "d_hat")
        return torch.log(left.clamp_min(P_FLOOR)) - torch.log(d_hat.clamp_min(1.0))

    def init_threshold(self, threshold: float | None = None) -> None:
        """Start near a fixed threshold on ``p_hat`` (``INIT_THRESHOLD``), or with pacing
        near ``bp:2``'s rule (twice the budget left per step to go), with sharpness 1:
        P(LOCALIZE) = (p_hat + P_FLOOR) / (p_hat + P_FLOOR + threshold)."""
        if threshold is None:
            threshold = PACE_FACTOR if self.paced else INIT_THRESHOLD
        last = self.heads[0][-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.copy_(torch.tensor([math.log(threshold), math.log(math.e - 1.0)]))


def make_actor(feature_dim: int, net: NetConfig,
               features: FeatureConfig | None = None) -> RecurrentNet:
    """The actor ``net.actor`` names on ``feature_dim`` inputs (``features``: their config,
    which the threshold actor needs to find ``p_hat`` among them)."""
    if net.actor == "free":
        return RecurrentNet(feature_dim, net, net.actor_layers, heads=1)
    if features is None or features.dim != feature_dim:
        raise UwlocError(f"net.actor = {net.actor!r} needs the feature config of its inputs")
    if net.actor == "paced" and not features.budget:
        raise UwlocError('net.actor = "paced" needs the budget inputs (features.budget)')
    return ThresholdActor(features, net, paced=net.actor == "paced")
