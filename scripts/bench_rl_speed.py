"""How fast the RL pieces run: SAC updates, batched collection, and single decisions.

Prints the cost of one gradient update with 1 and 2 torch threads, the env steps per second
of a collection round (8 envs stepped together, one batched forward pass per step), and a
policy's decision latency on one core (median and p99 over many single-step calls), which is
what a planner pays.

The update's batches are training's: 16 whole episodes drawn from a replay of episodes that
the policy flew on the default training maps (``train`` and ``gen:0-63``, each at a budget
drawn from the training range), so their lengths vary as training's do. Each is timed padded
to its longest episode in one pass of every network (how updates ran before 081a98d) and in
groups of similar length (``RecurrentNet(..., lengths=...)``, how they run now), in
alternating rounds on the same batches.

    python scripts/bench_rl_speed.py                    # the shipped RiskRL policy
    python scripts/bench_rl_speed.py --policy runs/riskrl_train/best.pt
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from uwloc.planners.rl_policy import shipped_policy_path
from uwloc.rl import networks
from uwloc.rl.checkpoint import load_policy
from uwloc.rl.collect import collect
from uwloc.rl.config import RunConfig
from uwloc.rl.networks import GROUP_COST
from uwloc.rl.replay import Episode, EpisodeReplay
from uwloc.rl.sac import DiscreteSAC, Multiplier
from uwloc.sim.env import LocalizeEnv


def training_episodes(policy_path: str, episodes: int) -> tuple[list[Episode], RunConfig]:
    """Episodes the policy flies (sampling, as in training) on its run's training maps, each
    at a budget drawn from its training range, and that run's config."""
    torch.set_num_threads(1)
    policy, cfg, _ = load_policy(policy_path)
    rng = np.random.default_rng(0)
    envs = [LocalizeEnv(map=m) for m in cfg.train.maps]
    c_range = cfg.constraint.c_range or (cfg.constraint.c_hat, cfg.constraint.c_hat)
    budgets = rng.uniform(*c_range, size=episodes) if policy.features.budget else None
    return collect(envs, list(range(episodes)), policy, np.zeros(episodes, bool), rng,
                   max_steps=cfg.train.max_episode_steps, budgets=budgets), cfg


def update_ms(threads: int, repeats: int, episodes: list[Episode], cfg: RunConfig,
              ) -> tuple[dict[str, float], float]:
    """ms per update of a learner with ``cfg``'s networks, padded in one pass and grouped
    by length, and the batches' padded steps per real step."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    agent = DiscreteSAC(cfg.features.dim, cfg.net, cfg.sac, cfg.constraint, cfg.features)
    rng = np.random.default_rng(0)
    replay = EpisodeReplay(len(episodes), cfg.train.max_episode_steps, cfg.features.dim)
    for ep in episodes:
        replay.add(ep)
    batches = [replay.sample(cfg.sac.batch_episodes, rng) for _ in range(repeats)]
    padding = float(np.mean([b.mask.numel() / b.mask.sum().item() for b in batches]))
    lam = Multiplier(torch.full((cfg.sac.batch_episodes,), 40.0))
    times: dict[str, list[float]] = {"padded": [], "grouped": []}
    for b in batches[:3]:
        agent.update(b, lam)
    for start in range(0, repeats, 10):  # alternating rounds: a busy spell hits both ways
        for way in times:
            networks.GROUP_COST = 10**9 if way == "padded" else GROUP_COST
            tic = time.perf_counter()
            for b in batches[start:start + 10]:
                agent.update(b, lam)
            times[way].append((time.perf_counter() - tic) / len(batches[start:start + 10]))
    networks.GROUP_COST = GROUP_COST
    return {k: float(np.median(v)) * 1e3 for k, v in times.items()}, padding


def collection_rate(policy_path: str, episodes: int) -> float:
    torch.set_num_threads(1)
    policy, _, _ = load_policy(policy_path)
    envs = [LocalizeEnv(map="train") for _ in range(8)]
    tic = time.perf_counter()
    budgets = np.full(episodes, 0.4) if policy.features.budget else None
    eps = collect(envs, list(range(episodes)), policy, np.zeros(episodes, bool),
                  np.random.default_rng(0), budgets=budgets)
    return sum(e.length for e in eps) / (time.perf_counter() - tic)


def decision_latency(policy_path: str, decisions: int) -> tuple[float, float]:
    torch.set_num_threads(1)
    policy, _, _ = load_policy(policy_path)
    rng = np.random.default_rng(0)
    columns = [rng.random(decisions) * 0.1, rng.random(decisions) * 60,  # p_hat, d_hat
               rng.random(decisions) * 0.2]  # floor_ahead, where the inputs read it
    obs = np.stack(columns[: policy.features.obs_dim], 1).astype(np.float32)
    state = policy.initial_state(1, c_hat=0.4 if policy.features.budget else None)
    times = np.empty(decisions)
    for i, o in enumerate(obs):
        tic = time.perf_counter()
        _, state = policy.predict(o, state, deterministic=True)
        times[i] = (time.perf_counter() - tic) * 1e3
    return float(np.median(times)), float(np.percentile(times, 99))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", default=str(shipped_policy_path("riskrl")))
    p.add_argument("--updates", type=int, default=100)
    p.add_argument("--episodes", type=int, default=48)
    p.add_argument("--replay", type=int, default=256,
                   help="episodes flown on the training maps for the update's replay")
    p.add_argument("--decisions", type=int, default=20000)
    args = p.parse_args()
    episodes, cfg = training_episodes(args.policy, args.replay)
    lengths = np.array([e.length for e in episodes])
    maps = ", ".join(dict.fromkeys(cfg.train.maps))
    print(f"replay: {len(episodes)} episodes on {maps}, length mean {lengths.mean():.0f}"
          f", median {np.median(lengths):.0f}, max {lengths.max()}")
    for threads in (1, 2):
        ms, padding = update_ms(threads, args.updates, episodes, cfg)
        print(f"SAC update (16 episodes, all networks), {threads} thread(s): padded "
              f"{ms['padded']:.1f} ms, grouped by length {ms['grouped']:.1f} ms "
              f"({ms['padded'] / ms['grouped']:.2f}x; {padding:.2f} padded steps per real one)")
    print(f"collection, 8 envs + batched actor: {collection_rate(args.policy, args.episodes):.0f} "
          f"env steps/s")
    med, p99 = decision_latency(args.policy, args.decisions)
    print(f"decision latency, one core: median {med:.3f} ms, p99 {p99:.3f} ms")


if __name__ == "__main__":
    main()
