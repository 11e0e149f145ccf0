"""The networks' two fast paths give what the plain modules give: an update's padded batch run
in groups of similar length (the same values on every real step as one padded pass, the same
gradients of a masked loss), and acting's single LSTM step in plain tensor operations."""

from __future__ import annotations

import pytest
import torch

from uwloc.rl.config import FeatureConfig, NetConfig
from uwloc.rl.networks import RecurrentNet, length_groups, make_actor

FEATURES = FeatureConfig(d_periods=(), budget=True)
NET = NetConfig(obs_embed=8, action_embed=4, lstm_hidden=8, actor_layers=(16,),
                critic_layers=(16,))
# a batch like training's: most episodes short, one several times longer
LENGTHS = torch.tensor([67, 12, 214, 58, 70, 3, 111, 64, 66, 1, 90, 45, 67, 70, 150, 33])


def batch(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    b, t = len(LENGTHS), int(LENGTHS.max())
    mask = (torch.arange(t)[None, :] < LENGTHS[:, None]).float()
    feats = torch.rand(b, t, FEATURES.dim, generator=g) * mask[..., None]
    actions = (torch.rand(b, t, generator=g) < 0.3).long()
    prev = torch.nn.functional.one_hot(actions, 2).float() * mask[..., None]
    return feats, prev, mask


@pytest.mark.parametrize("actor", ["free", "threshold", "paced"])
def test_grouped_values_and_gradients_are_the_padded_ones(actor: str) -> None:
    torch.manual_seed(0)
    nets = [make_actor(FEATURES.dim, NetConfig(**{**NET.__dict__, "actor": actor}), FEATURES),
            RecurrentNet(FEATURES.dim, NET, NET.critic_layers, heads=2)]
    feats, prev, mask = batch()
    assert len(length_groups(LENGTHS)) > 1  # the batch does run in groups
    for net in nets:
        padded, _ = net(feats, prev)
        grouped, hidden = net(feats, prev, lengths=LENGTHS)
        assert hidden is None and grouped.shape == padded.shape
        real = mask.bool()
        assert torch.allclose(grouped[:, real], padded[:, real], atol=1e-5)
        grads = []
        for out in (padded, grouped):  # a masked loss, as the update's
            net.zero_grad()
            ((out ** 2).sum((0, -1)) * mask).sum().backward(retain_graph=True)
            grads.append([p.grad.clone() for p in net.parameters()])
        for a, b in zip(*grads, strict=True):
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-5)


def test_groups_cover_every_sequence_once_each_cut_to_its_longest() -> None:
    for cost in (0, 16, 192, 10_000):
        groups = length_groups(LENGTHS, cost)
        rows = torch.cat([r for r, _ in groups])
        assert sorted(rows.tolist()) == list(range(len(LENGTHS)))
        for r, t in groups:
            assert t == int(LENGTHS[r].max())
        work = sum(len(r) * t + cost for r, t in groups)
        assert work <= len(LENGTHS) * int(LENGTHS.max()) + cost  # never worse than one pass
    assert len(length_groups(LENGTHS, 10_000)) == 1  # a group costs more than any padding
    assert len(length_groups(LENGTHS, 0)) == len(set(LENGTHS.tolist()))  # no padding at all


def test_lengths_start_from_a_zero_state() -> None:
    net = RecurrentNet(FEATURES.dim, NET, NET.critic_layers)
    feats, prev, _ = batch()
    _, hidden = net(feats[:, :1], prev[:, :1])
    with pytest.raises(ValueError, match="zero state"):
        net(feats, prev, hidden, lengths=LENGTHS)


def test_acting_single_step_is_the_lstm_module_step() -> None:
    torch.manual_seed(1)
    net = RecurrentNet(FEATURES.dim, NET, NET.critic_layers, heads=2)
    feats, prev, _ = batch(1)
    hidden = (torch.randn(1, len(LENGTHS), NET.lstm_hidden),
              torch.randn(1, len(LENGTHS), NET.lstm_hidden))
    for t in range(3):  # a few steps, each from the last one's state
        x, a = feats[:, t : t + 1], prev[:, t : t + 1]
        with torch.inference_mode():
            fast, fast_hidden = net(x, a, hidden)
        plain, plain_hidden = net(x, a, hidden)  # with gradients: the module's own step
        assert torch.allclose(fast, plain, atol=1e-6)
        for f, p in zip(fast_hidden, plain_hidden, strict=True):
            assert torch.allclose(f, p, atol=1e-6)
        hidden = (plain_hidden[0].detach(), plain_hidden[1].detach())
