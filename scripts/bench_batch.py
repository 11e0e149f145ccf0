"""Training's collection and evaluation's chunks on the vector env, against the same work done
env by env (issue 13).

Runs ``uwloc.rl.collect.collect`` with the shipped RiskRL policy on the training slots of the
``budget`` preset (``train`` plus seven ``gen:0-63`` envs: each binds the member map its
episode seed picks, so the filter's batched calls group the envs by member) and on the
selection's (eight ``gen:1000-1015`` envs, greedy), once through ``EnvList`` (each env reset
and stepped on its own) and once through ``LocalizeVectorEnv.of`` over the same kind of envs,
and prints env steps per second of each, and how many envs and map groups (distinct
bound maps) a step had on average. The episodes are checked to be the same.

Evaluation: each planner's episodes on ``train`` and ``chesapeake`` (100 particles) in chunks
of 16, as ``uwloc eval`` schedules them, through ``uwloc.eval.worker.run_chunk`` batched (the
vector env) and per episode; prints episodes/s of both and checks the rows agree (timing
aside).

    python scripts/bench_batch.py                  # both parts, 64 episodes, 3 repeats
    python scripts/bench_batch.py --part eval --episodes 128 --repeats 5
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


EVAL_PLANNERS = ("riskrl", "baserl:shield=1,c=0.3", "tp:0.02", "m3xl", "static:1")


def eval_rates(planner: str, map_name: str, episodes: int, repeats: int
               ) -> tuple[float, float, bool]:
    """Best episodes/s of the planner's chunks batched and per episode; rows alike."""
    from uwloc.eval import worker
    from uwloc.eval.plan import Setting, chunked, grid_plan

    plan = grid_plan([planner], [Setting(map_name, {"map": map_name, "n_particles": 100})],
                     episodes, seed=0)
    chunks = chunked(plan.tasks(), workers=1)
    worker.run_chunk(chunks[0])  # warm: envs, planners, compiled kernels
    worker.run_chunk(chunks[0], batched=False)
    best = {True: 0.0, False: 0.0}
    rows: dict[bool, list] = {}
    for _ in range(repeats):
        for batched in (True, False):
            tic = time.perf_counter()
            rows[batched] = [r for c in chunks for r in worker.run_chunk(c, batched)]
            best[batched] = max(best[batched], episodes / (time.perf_counter() - tic))

    def untimed(rs: list) -> list:
        return [{k: v for k, v in r.items() if not k.startswith("decision_ms")} for r in rs]

    return best[True], best[False], untimed(rows[True]) == untimed(rows[False])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--part", choices=("all", "collect", "eval"), default="all")
    args = p.parse_args()
    if args.part in ("all", "eval"):
        for map_name in ("train", "chesapeake"):
            for planner in EVAL_PLANNERS:
                vec, one, same_rows = eval_rates(planner, map_name, args.episodes,
                                                 args.repeats)
                print(f"eval {planner} on {map_name}: per episode {one:.1f} episodes/s, "
                      f"batched {vec:.1f} ({vec / one:.2f}x), same rows: {same_rows}")
    if args.part == "eval":
        return
    for name, (maps, greedy_envs) in SETTINGS.items():
        one, a = run(EnvList, maps, greedy_envs, args.episodes, args.repeats)
        vec, b = run(LocalizeVectorEnv.of, maps, greedy_envs, args.episodes, args.repeats)
        envs, groups = mean_groups(maps, greedy_envs, args.episodes)
        print(f"{name}: one by one {one:.0f} env steps/s, vector env {vec:.0f} "
              f"({vec / one:.2f}x), same episodes: {same(a, b)}; per step {envs:.1f} envs "
              f"in {groups:.1f} map groups")


if __name__ == "__main__":
    main()
