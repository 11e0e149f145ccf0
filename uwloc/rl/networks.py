"""Recurrent networks: one LSTM per network, run over whole sequences in one call.

Inputs at step t are the features of ``o_t`` and the previous action ``a_{t-1}`` (zeros before
the first action), each embedded by a one-layer MLP (Ni et al. 2022). The head sees the LSTM
output and, as a shortcut, the current observation embedding, so what ``p_hat`` says now need
not travel through the recurrence. Heads output one value per action (discrete SAC).
"""

from __future__ import annotations

import torch
from torch import nn

from uwloc.rl.config import NetConfig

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
                hidden: Hidden | None = None) -> tuple[torch.Tensor, Hidden]:
        """``features`` (B, T, F), ``prev_actions`` (B, T, 2) one-hot -> values
        (heads, B, T, 2) and the final hidden state."""
        e = self.obs_embed(features)
        x = torch.cat([e, self.action_embed(prev_actions)], dim=-1)
        out, hidden = self.lstm(x, hidden)
        z = torch.cat([out, e], dim=-1)
        return torch.stack([head(z) for head in self.heads]), hidden
