"""The threshold actors (``net.actor="threshold"`` and ``"paced"``): monotone in the current
p_hat, blind to it otherwise, saved and loaded like the free actor; the paced one follows the
budget through pacing's term alone."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.checkpoint import load_policy
from uwloc.rl.config import FeatureConfig, NetConfig
from uwloc.rl.features import FeatureTracker
from uwloc.rl.networks import P_FLOOR, ThresholdActor, make_actor
from uwloc.rl.policy import init_actor_bias
from uwloc.rl.trainer import Trainer

NET = NetConfig(obs_embed=8, action_embed=4, lstm_hidden=8, actor_layers=(16,),
                critic_layers=(16,), actor="threshold")
LAYOUTS = {"history": FeatureConfig(d_periods=()), "budget": FeatureConfig(d_periods=(),
                                                                           budget=True)}


def random_actor(features: FeatureConfig, seed: int = 0) -> ThresholdActor:
    torch.manual_seed(seed)
    actor = make_actor(features.dim, NET, features)
    assert isinstance(actor, ThresholdActor)
    with torch.no_grad():  # far from the initial threshold: every weight matters
        for p in actor.parameters():
            p.add_(0.5 * torch.randn_like(p))
    return actor


def with_p_hat(features: torch.Tensor, p: float, k: float) -> torch.Tensor:
    """The same inputs with the current p_hat replaced by ``p`` (column 0, and its share of
    the risk since the last fix, column 3), as the tracker computes them."""
    out = features.clone()
    out[..., 3] = features[..., 3] - features[..., 0] + p * k
    out[..., 0] = p * k
    return out


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_localizing_rises_with_the_current_p_hat_and_nothing_else_reads_it(layout: str) -> None:
    features = LAYOUTS[layout]
    actor = random_actor(features)
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(6, 20, features.dim, generator=gen) * 2
    x[..., 3] += x[..., 0]  # the risk since the fix includes the current p_hat
    prev = torch.nn.functional.one_hot(torch.randint(0, 2, (6, 20), generator=gen), 2).float()
    grid = np.linspace(0.0, 0.5, 26)
    probs = torch.stack([torch.softmax(actor(with_p_hat(x, p, features.p_scale), prev)[0][0],
                                       -1)[..., 1] for p in grid])  # (p, B, T)
    assert (probs[1:] >= probs[:-1]).all()
    assert (probs[-1] - probs[0]).min() > 0  # strictly: no input can switch p_hat off
    # the recurrence never sees the current p_hat: the state after a step is the same for
    # any p_hat (up to float rounding), so later steps read it only through the tracker
    _, h_low = actor(with_p_hat(x, 0.0, features.p_scale)[:, :1], prev[:, :1])
    _, h_high = actor(with_p_hat(x, 0.4, features.p_scale)[:, :1], prev[:, :1])
    for low, high in zip(h_low, h_high, strict=True):  # (equal up to the rounding of col 3)
        assert torch.allclose(low, high, rtol=0, atol=1e-6)


def test_the_untrained_actor_is_a_fixed_threshold_of_two_percent() -> None:
    features = LAYOUTS["budget"]
    torch.manual_seed(0)
    actor = make_actor(features.dim, NET, features)
    init_actor_bias(actor, 0.15)
    p = torch.tensor([0.0, 0.01, 0.02 - P_FLOOR, 0.1])
    x = torch.zeros(4, 1, features.dim)
    x[..., 0] = x[..., 3] = p[:, None] * features.p_scale
    localize = torch.softmax(actor(x, torch.zeros(4, 1, 2))[0][0, :, 0], -1)[:, 1]
    expected = (p + P_FLOOR) / (p + P_FLOOR + 0.02)
    assert localize.detach().numpy() == pytest.approx(expected.numpy(), abs=0.02)
    assert localize[2].item() == pytest.approx(0.5, abs=0.02)


def test_a_trained_threshold_actor_saves_and_loads_as_itself(tmp_path: Path) -> None:
    config = toy_config(**{"net.actor": "threshold", "train.steps": 400})
    trainer = Trainer(config, Corridor, tmp_path, progress=False)
    trainer.train()
    loaded, saved, _ = load_policy(tmp_path / "final.pt")
    assert saved.net.actor == "threshold" and isinstance(loaded.actor, ThresholdActor)
    obs = np.stack([np.linspace(0, 0.3, 12), np.arange(12, 0, -1)], 1).astype(np.float32)
    s1, s2 = trainer.policy.initial_state(1), loaded.initial_state(1)
    for o in obs:
        p1, s1 = trainer.policy.probabilities(o, s1)
        p2, s2 = loaded.probabilities(o, s2)
        assert p1 == pytest.approx(p2, abs=0)
        s1 = trainer.policy.commit(o[None], np.array([0]), s1)
        s2 = loaded.commit(o[None], np.array([0]), s2)


def test_the_paced_threshold_follows_the_budget_and_its_network_never_sees_it() -> None:
    """More budget left per step to go: a higher threshold (LOCALIZE less likely), by the
    pacing term alone; the recurrence's state is the same whatever the budget inputs say."""
    features = LAYOUTS["budget"]
    torch.manual_seed(0)
    actor = make_actor(features.dim, replace(NET, actor="paced"), features)
    init_actor_bias(actor, 0.15)  # bp:2: LOCALIZE where p_hat > 2 * left / d_hat
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    tracker = FeatureTracker(features, 3)
    tracker.set_budget(slice(None), np.array([0.1, 0.2, 0.4]))
    obs = np.array([[0.004, 80.0, 0.05]] * 3, dtype=np.float32)
    x = torch.from_numpy(tracker.features(obs))[:, None]
    logits, hidden = actor(x, torch.zeros(3, 1, 2))
    localize = torch.softmax(logits[0, :, 0], -1)[:, 1]
    assert localize[0] > localize[1] > localize[2]
    assert torch.allclose(hidden[0][:, 0], hidden[0][:, 2]) and torch.allclose(hidden[1][:, 0],
                                                                               hidden[1][:, 2])
    with pytest.raises(UwlocError, match="budget inputs"):
        make_actor(LAYOUTS["history"].dim, replace(NET, actor="paced"), LAYOUTS["history"])


def test_bad_actor_settings_are_refused() -> None:
    with pytest.raises(UwlocError, match=r"net\.actor"):
        NetConfig(actor="monotone")  # type: ignore[arg-type]
    with pytest.raises(UwlocError, match="feature config"):
        make_actor(6, NET)
    free = make_actor(6, replace(NET, actor="free"))
    assert not isinstance(free, ThresholdActor)
