"""Running a recurrent policy on several envs at once, one batched forward pass per step.

Envs are duck-typed (``reset(seed=...) -> (obs, info)``, ``step(a) -> (obs, reward,
terminated, truncated, info)`` with ``info["cost"]`` and ``info["success"]``, and
``info["floor_ahead"]`` for the budget inputs), so ``uwloc.rl`` never imports the simulator.
Each episode is fully determined by its seed and by the policy's draws from
the one generator passed in, which is what makes a resumed run repeat exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from uwloc.rl.features import FLOOR_KEY, observation
from uwloc.rl.policy import RecurrentPolicy, choose
from uwloc.rl.replay import Episode


class EnvLike(Protocol):
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]: ...

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]: ...


@dataclass
class _Slot:
    seed_index: int
    obs: np.ndarray
    feats: list[np.ndarray]
    actions: list[int]
    rewards: list[float]
    costs: list[float]
    floor0: float  # info["floor_ahead"] at the start (0 where the env does not give it)
    ledger: float = 0.0  # p_hat summed over the moves made


def collect(envs: Sequence[EnvLike], seeds: Sequence[int], policy: RecurrentPolicy,
            greedy: Sequence[bool] | np.ndarray, rng: np.random.Generator | None = None,
            max_steps: int | None = None,
            budgets: Sequence[float] | np.ndarray | None = None) -> list[Episode]:
    """One episode per seed (in seed order), at most ``len(envs)`` running at a time;
    ``greedy[i]`` says whether episode i takes the policy's most likely action (at its
    decision threshold) or samples from it; ``budgets[i]`` is episode i's c_hat (what the
    budget inputs see, recorded in the episode; None: no budget, recorded as NaN)."""
    greedy = np.asarray(greedy, dtype=bool)
    c_hats = (np.full(len(seeds), np.nan) if budgets is None
              else np.asarray(budgets, dtype=float))
    n = min(len(envs), len(seeds))
    state = policy.initial_state(n)
    features = policy.features
    blank = np.zeros(features.obs_dim, np.float32)
    slots: list[_Slot | None] = [None] * n
    done: dict[int, Episode] = {}
    queue = iter(range(len(seeds)))

    def start(i: int) -> None:
        k = next(queue, None)
        if k is None:
            slots[i] = None
            return
        obs, info = envs[i].reset(seed=int(seeds[k]))
        slots[i] = _Slot(k, observation(obs, info, features), [], [], [], [],
                         float(info.get(FLOOR_KEY, 0.0)))
        nonlocal state
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        state = policy.reset_state(state, mask)
        state.tracker.set_budget(i, c_hats[k])

    for i in range(n):
        start(i)
    while any(s is not None for s in slots):
        obs = np.stack([s.obs if s is not None else blank for s in slots])
        flags = np.array([greedy[s.seed_index] if s is not None else True for s in slots])
        feats = state.tracker.features(obs)
        p, state = policy.probabilities(obs, state)
        actions = choose(p, flags, rng, policy.threshold)
        state = RecurrentPolicy.commit(obs, actions, state)
        ended: list[tuple[int, bool, bool]] = []
        for i, slot in enumerate(slots):
            if slot is None:
                continue
            a = int(actions[i])
            obs_i, reward, terminated, truncated, info = envs[i].step(a)
            slot.feats.append(feats[i])
            slot.actions.append(a)
            slot.rewards.append(float(reward))
            slot.costs.append(float(info["cost"]))
            if a == 0:
                slot.ledger += float(slot.obs[0])
            slot.obs = observation(obs_i, info, features)
            too_long = max_steps is not None and len(slot.actions) >= max_steps
            if terminated or truncated or too_long:
                ended.append((i, bool(terminated), bool(info["success"])))
        if not ended:
            continue
        # the tracker already counts the last action: these are the final observations' inputs
        final = state.tracker.features(np.stack([
            s.obs if s is not None else blank for s in slots]))
        for i, terminated, success in ended:
            slot = slots[i]
            assert slot is not None
            done[slot.seed_index] = Episode(
                features=np.stack([*slot.feats, final[i]]),
                actions=np.asarray(slot.actions, np.int64),
                rewards=np.asarray(slot.rewards, np.float32),
                costs=np.asarray(slot.costs, np.float32),
                terminated=terminated,
                success=success,
                greedy=bool(greedy[slot.seed_index]),
                budget=float(c_hats[slot.seed_index]),
                floor0=slot.floor0,
                ledger=slot.ledger,
            )
            start(i)
    return [done[k] for k in range(len(seeds))]
