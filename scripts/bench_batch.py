"""Collection on the vector env against the same envs stepped one by one (issue 13).

Runs ``uwloc.rl.collect.collect`` with the shipped RiskRL policy on the training slots of the
``budget`` preset (``train`` plus seven ``gen:0-63`` envs: each binds the member map its
episode seed picks, so the filter's batched calls group the envs by member) and on the
selection's (eight ``gen:1000-1015`` envs, greedy), once through ``EnvList`` (each env reset
and stepped on its own) and once through ``LocalizeVectorEnv.of`` over the same kind of envs,
and prints env steps per second of each, and how many envs and map groups (distinct
bound maps) a step had on average. The episodes are checked to be the same.

    python scripts/bench_batch.py                  # 64 episodes per setting, 3 repeats
    python scripts/bench_batch.py --episodes 128 --repeats 5
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from uwloc.planners.rl_policy import shipped_policy_path
from uwloc.rl.checkpoint import load_policy
from uwloc.rl.collect import EnvList, collect
from uwloc.rl.replay import Episode
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv

SETTINGS = {"training (train + 7 x gen:0-63, 2 of 8 greedy)": (["train", *["gen:0-63"] * 7], 2),
            "paper preset training (8 x train, 2 of 8 greedy)": (["train"] * 8, 2),
            "selection (8 x gen:1000-1015, greedy)": (["gen:1000-1015"] * 8, 8)}


class GroupCount:
    """A vector env that counts the map groups (distinct bound maps) of each step."""

    def __init__(self, envs: list[LocalizeEnv]) -> None:
        self.venv = LocalizeVectorEnv.of(envs)
        self.num_envs = self.venv.num_envs
        self.steps = self.groups = 0

    def reset_envs(self, indices, seeds, options=None):  # type: ignore[no-untyped-def]
        return self.venv.reset_envs(indices, seeds, options)

    def step_envs(self, indices, actions):  # type: ignore[no-untyped-def]
        self.steps += 1
        self.groups += len({self.venv.envs[i].map.name for i in indices})
        return self.venv.step_envs(indices, actions)


def run(make: Callable[[list[LocalizeEnv]], object], maps: list[str], greedy_envs: int,
        episodes: int, repeats: int) -> tuple[float, list[Episode]]:
    """Best env steps/s of ``repeats`` collections (warm envs: every member map bound once)."""
    torch.set_num_threads(1)
    policy, _, _ = load_policy(shipped_policy_path("riskrl"))
    batch = make([LocalizeEnv(map=m) for m in maps])
    seeds = list(range(1_000_000, 1_000_000 + episodes))
    greedy = np.arange(episodes) % len(maps) < greedy_envs
    budgets = np.linspace(0.05, 0.5, episodes)
    collect(batch, list(range(2_000_000, 2_000_064)), policy, np.ones(64, bool),  # warm-up
            np.random.default_rng(1), max_steps=1000, budgets=np.full(64, 0.3))
    best, eps = 0.0, []
    for _ in range(repeats):
        tic = time.perf_counter()
        eps = collect(batch, seeds, policy, greedy, np.random.default_rng(0), max_steps=1000,
                      budgets=budgets)
        best = max(best, sum(e.length for e in eps) / (time.perf_counter() - tic))
    return best, eps


def mean_groups(maps: list[str], greedy_envs: int, episodes: int) -> tuple[float, float]:
    """Envs and map groups per batched step, averaged over one collection."""
    counter = GroupCount([LocalizeEnv(map=m) for m in maps])
    torch.set_num_threads(1)
    policy, _, _ = load_policy(shipped_policy_path("riskrl"))
    eps = collect(counter, list(range(1_000_000, 1_000_000 + episodes)), policy,
                  np.arange(episodes) % len(maps) < greedy_envs, np.random.default_rng(0),
                  max_steps=1000, budgets=np.linspace(0.05, 0.5, episodes))
    return sum(e.length for e in eps) / counter.steps, counter.groups / counter.steps


def same(a: list[Episode], b: list[Episode]) -> bool:
    return all(np.array_equal(x.actions, y.actions) and np.array_equal(x.features, y.features)
               and np.array_equal(x.rewards, y.rewards) for x, y in zip(a, b, strict=True))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    for name, (maps, greedy_envs) in SETTINGS.items():
        one, a = run(EnvList, maps, greedy_envs, args.episodes, args.repeats)
        vec, b = run(LocalizeVectorEnv.of, maps, greedy_envs, args.episodes, args.repeats)
        envs, groups = mean_groups(maps, greedy_envs, args.episodes)
        print(f"{name}: one by one {one:.0f} env steps/s, vector env {vec:.0f} "
              f"({vec / one:.2f}x), same episodes: {same(a, b)}; per step {envs:.1f} envs "
              f"in {groups:.1f} map groups")


if __name__ == "__main__":
    main()
