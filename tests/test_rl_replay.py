"""Replay, sequence batching and masks: padding must never reach a loss or a gradient."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uwloc.errors import UwlocError
from uwloc.rl.config import ConstraintConfig, NetConfig, SACConfig
from uwloc.rl.replay import Batch, Episode, EpisodeReplay
from uwloc.rl.sac import DiscreteSAC, Multiplier, mixed_targets, n_step_targets, steps_to_deviation

F = 4


def episode(rng: np.random.Generator, length: int, failed: bool = False,
            terminated: bool = True) -> Episode:
    costs = np.zeros(length, np.float32)
    if failed:
        costs[-1] = 1.0
    actions = rng.integers(0, 2, length)
    return Episode(rng.random((length + 1, F)).astype(np.float32), actions,
                   -(actions == 1).astype(np.float32), costs, terminated,
                   terminated and not failed, False)


def small_agent(mode: str = "cost_critic", cost_n_step: int = 8) -> DiscreteSAC:
    torch.manual_seed(0)
    net = NetConfig(obs_embed=8, action_embed=4, lstm_hidden=8, actor_layers=(16,),
                    critic_layers=(16,))
    return DiscreteSAC(F, net, SACConfig(cost_n_step=cost_n_step),
                       ConstraintConfig(mode=mode))  # type: ignore[arg-type]


def test_gather_pads_and_masks() -> None:
    rng = np.random.default_rng(0)
    replay = EpisodeReplay(4, 20, F)
    replay.add(episode(rng, 3, failed=True))
    replay.add(episode(rng, 7, terminated=False))
    b = replay.gather(np.array([0, 1]))
    assert b.actions.shape == (2, 7) and b.features.shape == (2, 8, F)
    assert b.mask.sum(1).tolist() == [3.0, 7.0]
    # a_{t-1} one-hot: zero before the first action and on padding
    assert b.prev_actions[:, 0].abs().sum() == 0
    assert b.prev_actions[0, 4:].abs().sum() == 0
    assert torch.equal(b.prev_actions[1, 1:].argmax(-1), b.actions[1])
    # absorbing end only for the terminated episode, on its last step
    assert b.terminal[0].tolist() == [0, 0, 1, 0, 0, 0, 0] and b.terminal[1].sum() == 0


def test_ring_overwrites_oldest_and_state_round_trips() -> None:
    rng = np.random.default_rng(1)
    replay = EpisodeReplay(3, 20, F)
    eps = [episode(rng, n) for n in (2, 3, 4, 5)]
    for ep in eps:
        replay.add(ep)
    assert len(replay) == 3 and replay.lengths.tolist() == [5, 3, 4]
    other = EpisodeReplay(3, 20, F)
    other.load_state_dict(replay.state_dict())
    assert other.pos == replay.pos and np.array_equal(other.features, replay.features)
    with pytest.raises(UwlocError, match="capacity"):
        EpisodeReplay(5, 20, F).load_state_dict(replay.state_dict())
    with pytest.raises(UwlocError, match="max_episode_steps"):
        replay.add(episode(rng, 21))


def _garbage_padding(b: Batch) -> Batch:
    """The same batch with every padded entry replaced by large noise. Feature rows up to o_L
    are real (the last target reads o_L); rows after it, and steps t >= L, are padding."""
    pad = b.mask == 0
    lengths = b.mask.sum(1)
    after = (torch.arange(b.features.shape[1])[None, :] > lengths[:, None])[..., None]
    feats = torch.where(after, torch.randn_like(b.features) * 50, b.features)
    prev = torch.where(after, torch.rand_like(b.prev_actions), b.prev_actions)
    return Batch(feats, prev, torch.where(pad, 1, b.actions), torch.where(pad, 99.0, b.rewards),
                 torch.where(pad, 1.0, b.costs), b.terminal, b.mask)


@pytest.mark.parametrize("mode,cost_n_step", [
    ("cost_critic", 1), ("cost_critic", 8), ("shaped", 8), ("none", 8)])
def test_padding_never_leaks_into_losses_or_gradients(mode: str, cost_n_step: int) -> None:
    rng = np.random.default_rng(2)
    replay = EpisodeReplay(4, 30, F)
    for n, failed in ((4, True), (9, False), (15, False)):
        replay.add(episode(rng, n, failed=failed))
    clean = replay.gather(np.array([0, 1, 2]))
    dirty = _garbage_padding(clean)
    assert not torch.equal(clean.rewards, dirty.rewards)
    results = []
    for b in (clean, dirty):
        agent = small_agent(mode, cost_n_step)
        metrics = agent.update(b, Multiplier(lam=3.0, threshold=5.0))
        # the gradients of the step just taken stay on the parameters until the next update
        grads = torch.cat([p.grad.flatten() for m in agent.modules().values()
                           for p in m.parameters() if p.grad is not None])
        assert len(grads) > 0
        results.append((metrics, grads))
    (l_clean, g_clean), (l_dirty, g_dirty) = results
    assert l_clean == pytest.approx(l_dirty, rel=1e-6, abs=1e-7)
    assert torch.allclose(g_clean, g_dirty, atol=1e-6)


def naive_targets(r: np.ndarray, v: np.ndarray, v_term: float, length: int,
                  terminated: bool, gamma: float, n: int,
                  deviates: np.ndarray | None = None) -> np.ndarray:
    out = np.zeros(length)
    for t in range(length):
        j = min(n, length - t)
        if deviates is not None:  # stop at the first later step whose action deviates
            later = [s for s in range(t + 1, t + j) if deviates[s]]
            j = later[0] - t if later else j
        acc = sum(gamma**k * r[t + k] for k in range(j))
        boot = v_term if (t + j == length and terminated) else v[t + j]
        out[t] = acc + gamma**j * boot
    return out


@pytest.mark.parametrize("n", [1, 3, 10])
def test_n_step_targets_match_a_loop_over_time(n: int) -> None:
    lengths = torch.tensor([5, 8, 2])
    terminated = torch.tensor([True, False, True])
    r = torch.rand(3, 8)
    v = torch.rand(3, 9)
    v_term = torch.tensor([2.0, -1.0, 7.0])
    y = n_step_targets(r, v, v_term, lengths, terminated, 0.9, n)
    for i in range(3):
        L = int(lengths[i])
        ref = naive_targets(r[i].numpy(), v[i].numpy(), float(v_term[i]), L,
                            bool(terminated[i]), 0.9, n)
        assert np.allclose(y[i, :L].numpy(), ref, atol=1e-5)


@pytest.mark.parametrize("n", [1, 3, 10])
def test_targets_cut_at_deviations_match_a_loop_over_time(n: int) -> None:
    """The greedy failure critic's targets: n-step sums stop where the taken action was not
    the greedy one, and bootstrap there."""
    torch.manual_seed(3)
    lengths = torch.tensor([6, 8, 3])
    terminated = torch.tensor([True, False, True])
    mask = (torch.arange(8)[None, :] < lengths[:, None])
    deviates = (torch.rand(3, 8) < 0.3) & mask
    r, v = torch.rand(3, 8), torch.rand(3, 9)
    v_term = torch.tensor([2.0, -1.0, 7.0])
    cap = steps_to_deviation(deviates)
    y = n_step_targets(r, v, v_term, lengths, terminated, 1.0, n, cap)
    for i in range(3):
        L = int(lengths[i])
        ref = naive_targets(r[i].numpy(), v[i].numpy(), float(v_term[i]), L,
                            bool(terminated[i]), 1.0, n, deviates[i].numpy())
        assert np.allclose(y[i, :L].numpy(), ref, atol=1e-5)


def test_failure_targets_are_the_mean_of_the_sampling_and_greedy_targets() -> None:
    """The sampling policy's targets bootstrap ``E_pi Q_c``, the greedy policy's bootstrap
    ``Q_c`` at the greedy actions with sums cut at deviations; the failure critic regresses
    on their mean, clipped to a probability."""
    torch.manual_seed(4)
    lengths, terminated = torch.tensor([7, 5]), torch.tensor([False, True])
    costs = (torch.rand(2, 7) < 0.2).float()
    q, pi = torch.rand(2, 8, 2), torch.softmax(torch.randn(2, 8, 2), -1)
    greedy = torch.randint(0, 2, (2, 8))
    cap = steps_to_deviation(torch.rand(2, 7) < 0.3)
    zero = torch.zeros(2)
    y = mixed_targets(costs, q, pi, greedy, cap, lengths, terminated, 4)
    sampling = n_step_targets(costs, (pi * q).sum(-1), zero, lengths, terminated, 1.0, 4)
    hard = q.gather(-1, greedy[..., None]).squeeze(-1)
    cut = n_step_targets(costs, hard, zero, lengths, terminated, 1.0, 4, cap)
    assert not torch.allclose(sampling, cut)
    assert torch.allclose(y, ((sampling + cut) / 2).clamp(0, 1))
    assert float(y.min()) >= 0.0 and float(y.max()) <= 1.0
