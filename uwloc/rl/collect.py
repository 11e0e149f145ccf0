"""Running a recurrent policy on several envs at once, one batched forward pass per step.

Envs come as a :class:`BatchEnv`: "reset these envs with these seeds, step those with these
actions", arrays out and one ``info`` per env (``info["cost"]``, ``info["success"]``, and
``info["floor_ahead"]`` for the budget inputs). The simulator's vector env
(``uwloc.sim.vector_env.LocalizeVectorEnv``) is one, batching the filter across envs;
:class:`EnvList` makes one of any list of duck-typed gymnasium-style envs, stepped one by one.
Both are duck-typed, so ``uwloc.rl`` never imports the simulator. Each episode is fully
determined by its seed and by the policy's draws from the one generator passed in, which is
what makes a resumed run repeat exactly, whichever batch runs it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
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


Infos = list[dict[str, Any]]


class BatchEnv(Protocol):
    """Many envs that the caller schedules: only the envs named are reset or stepped, and an
    ended env is never reset on its own (``LocalizeVectorEnv`` gives this)."""

    num_envs: int

    def reset_envs(self, indices: Iterable[int], seeds: Sequence[int | None],
                   options: dict[str, Any] | None = None) -> tuple[np.ndarray, Infos]: ...

    def step_envs(self, indices: Iterable[int], actions: Any) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, Infos]: ...


class EnvList:
    """A :class:`BatchEnv` of plain envs, each reset and stepped on its own."""

    def __init__(self, envs: Sequence[EnvLike]) -> None:
        self.envs = list(envs)
        self.num_envs = len(self.envs)

    def reset_envs(self, indices: Iterable[int], seeds: Sequence[int | None],
                   options: dict[str, Any] | None = None) -> tuple[np.ndarray, Infos]:
        pairs = [self.envs[i].reset(seed=s, options=options)
                 for i, s in zip(indices, seeds, strict=True)]
        return np.array([o for o, _ in pairs]), [info for _, info in pairs]

    def step_envs(self, indices: Iterable[int], actions: Any) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, np.ndarray, Infos]:
        out = [self.envs[i].step(int(a))
               for i, a in zip(indices, np.asarray(actions).tolist(), strict=True)]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out], dtype=float),
                np.array([o[2] for o in out], dtype=bool),
                np.array([o[3] for o in out], dtype=bool), [o[4] for o in out])


def as_batch(envs: BatchEnv | Sequence[EnvLike]) -> BatchEnv:
    """``envs`` as a :class:`BatchEnv` (a list of envs wrapped in :class:`EnvList`)."""
    return envs if hasattr(envs, "step_envs") else EnvList(envs)  # type: ignore[arg-type,return-value]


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


def collect(envs: BatchEnv | Sequence[EnvLike], seeds: Sequence[int], policy: RecurrentPolicy,
            greedy: Sequence[bool] | np.ndarray, rng: np.random.Generator | None = None,
            max_steps: int | None = None,
            budgets: Sequence[float] | np.ndarray | None = None) -> list[Episode]:
    """One episode per seed (in seed order), at most ``num_envs`` running at a time (a
    finished env takes the next seed); ``greedy[i]`` says whether episode i takes the
    policy's most likely action (at its decision threshold) or samples from it; ``budgets[i]``
    is episode i's c_hat (what the budget inputs see, recorded in the episode; None: no
    budget, recorded as NaN). The forward pass always covers all ``num_envs`` rows (idle ones
    blank), so its arithmetic does not depend on how many episodes are still running."""
    batch = as_batch(envs)
    greedy = np.asarray(greedy, dtype=bool)
    c_hats = (np.full(len(seeds), np.nan) if budgets is None
              else np.asarray(budgets, dtype=float))
    n = min(batch.num_envs, len(seeds))
    state = policy.initial_state(n)
    features = policy.features
    blank = np.zeros(features.obs_dim, np.float32)
    slots: list[_Slot | None] = [None] * n
    done: dict[int, Episode] = {}
    queue = iter(range(len(seeds)))

    def start(free: list[int]) -> None:
        """The next seeds in the envs ``free`` (in order); envs left without one go idle."""
        nonlocal state
        taken = []
        for i in free:
            k = next(queue, None)
            slots[i] = None
            if k is not None:
                taken.append((i, k))
        if not taken:
            return
        index = [i for i, _ in taken]
        obs, infos = batch.reset_envs(index, [int(seeds[k]) for _, k in taken])
        for (i, k), o, info in zip(taken, obs, infos, strict=True):
            slots[i] = _Slot(k, observation(o, info, features), [], [], [], [],
                             float(info.get(FLOOR_KEY, 0.0)))
        mask = np.zeros(n, dtype=bool)
        mask[index] = True
        state = policy.reset_state(state, mask)
        state.tracker.set_budget(np.array(index), c_hats[[k for _, k in taken]])

    start(list(range(n)))
    while any(s is not None for s in slots):
        obs = np.stack([s.obs if s is not None else blank for s in slots])
        flags = np.array([greedy[s.seed_index] if s is not None else True for s in slots])
        feats = state.tracker.features(obs)
        p, state = policy.probabilities(obs, state)
        actions = choose(p, flags, rng, policy.threshold)
        state = RecurrentPolicy.commit(obs, actions, state)
        active = [i for i, s in enumerate(slots) if s is not None]
        obs_a, rewards, terminated, truncated, infos = batch.step_envs(active, actions[active])
        ended: list[tuple[int, bool, bool]] = []
        for j, i in enumerate(active):
            slot = slots[i]
            assert slot is not None
            a = int(actions[i])
            info = infos[j]
            slot.feats.append(feats[i])
            slot.actions.append(a)
            slot.rewards.append(float(rewards[j]))
            slot.costs.append(float(info["cost"]))
            if a == 0:
                slot.ledger += float(slot.obs[0])
            slot.obs = observation(obs_a[j], info, features)
            too_long = max_steps is not None and len(slot.actions) >= max_steps
            if terminated[j] or truncated[j] or too_long:
                ended.append((i, bool(terminated[j]), bool(info["success"])))
        if not ended:
            continue
        # the tracker already counts the last action: these are the final observations' inputs
        final = state.tracker.features(np.stack([
            s.obs if s is not None else blank for s in slots]))
        for i, terminated_i, success in ended:
            slot = slots[i]
            assert slot is not None
            done[slot.seed_index] = Episode(
                features=np.stack([*slot.feats, final[i]]),
                actions=np.asarray(slot.actions, np.int64),
                rewards=np.asarray(slot.rewards, np.float32),
                costs=np.asarray(slot.costs, np.float32),
                terminated=terminated_i,
                success=success,
                greedy=bool(greedy[slot.seed_index]),
                budget=float(c_hats[slot.seed_index]),
                floor0=slot.floor0,
                ledger=slot.ledger,
            )
        start([i for i, _, _ in ended])
    return [done[k] for k in range(len(seeds))]
