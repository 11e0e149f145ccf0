"""Where a planner meets the env: one episode in one env, or many in the vector env.

Recording and evaluation hook into :func:`run_episode` through ``on_reset``/``on_step`` instead
of writing their own loops, so a recorded or evaluated episode is the same episode. It lives
with the planners because every room above them (recording, evaluation) needs it.

:func:`run_batched` plays the episodes of many seeds of one :class:`PlannerBatch` at once on a
:class:`~uwloc.sim.vector_env.LocalizeVectorEnv` (a finished env takes the next seed); each
episode, and so each result, is the one :func:`run_episode` gives for its seed, timing aside
(tested). ``decision_ms`` there is the time of each batched decision call divided among the
envs it decided for (a share of the batch's cost, not the latency of one robot deciding
alone; ``decision_ms_shared`` says how many envs shared a call on average).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from uwloc.planners.base import Planner, PlannerBatch
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv

StepHook = Callable[[int, np.ndarray, int, float, dict[str, Any]], None]


@dataclass
class EpisodeResult:
    """The outcome of one episode; ``decision_ms`` holds the planner's time per action
    (batched: its share of each batched call, which ``decision_ms_shared`` envs shared on
    average; 1 where it decided alone)."""

    planner: str
    map: str
    seed: int
    success: bool
    failure: str  # "" or collision / out_of_bounds / missed_goal
    timeout: bool
    localizations: int
    steps: int
    episode_return: float
    sim_time: float
    risk_spent: float = 0.0  # the ledger: sum of the p_hat seen before each move
    decision_ms: list[float] = field(default_factory=list, repr=False)
    decision_ms_shared: float = 1.0

    def row(self) -> dict[str, Any]:
        """A flat record for tables (latency summarised)."""
        d = asdict(self)
        times = d.pop("decision_ms")
        d["decision_ms_median"] = float(np.median(times)) if times else 0.0
        d["decision_ms_max"] = float(np.max(times)) if times else 0.0
        return d


def run_episode(env: LocalizeEnv, planner: Planner, seed: int,
                on_step: StepHook | None = None, on_reset: Callable[..., None] | None = None,
                ) -> EpisodeResult:
    """One episode; ``on_step(t, obs, action, reward, info)`` sees every transition."""
    obs, info = env.reset(seed=seed)
    planner.reset(seed)
    if on_reset is not None:
        on_reset(obs, info)
    times: list[float] = []
    total = 0.0
    t = 0
    while True:
        tic = time.perf_counter()
        action = int(planner.act(obs, info))
        times.append((time.perf_counter() - tic) * 1e3)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        t += 1
        if on_step is not None:
            on_step(t, obs, action, reward, info)
        if terminated or truncated:
            break
    return _result(planner.name, env.map.name, seed, info, total, times)


def _result(planner: str, map_name: str, seed: int, info: dict[str, Any], total: float,
            times: list[float], shared: float = 1.0) -> EpisodeResult:
    """An episode's result from its last ``info``."""
    return EpisodeResult(
        planner=planner,
        map=map_name,
        seed=seed,
        success=bool(info["success"]),
        failure=str(info["failure"]),
        timeout=bool(info["timeout"]),
        localizations=int(info["localizations"]),
        steps=int(info["steps"]),
        episode_return=float(total),
        sim_time=float(info["sim_time"]),
        risk_spent=float(info.get("risk_spent", 0.0)),
        decision_ms=times,
        decision_ms_shared=shared,
    )


@dataclass
class _Running:
    """One env's episode in :func:`run_batched`."""

    index: int  # into the seeds
    obs: np.ndarray
    info: dict[str, Any]
    total: float = 0.0
    times: list[float] = field(default_factory=list)
    shared: int = 0  # envs decided for by the calls of this episode, summed


def run_batched(venv: LocalizeVectorEnv, planners: PlannerBatch, seeds: Sequence[int],
                ) -> list[EpisodeResult]:
    """One episode per seed (results in seed order), up to ``min(venv.num_envs,
    planners.n)`` at a time, all running envs decided for in one call per step."""
    n = min(venv.num_envs, planners.n, len(seeds))
    bind = getattr(planners, "bind", None)
    if bind is not None:  # a batch that reads its envs (sched)
        bind(venv.envs)
    running: list[_Running | None] = [None] * n
    results: dict[int, EpisodeResult] = {}
    queue = iter(range(len(seeds)))

    def start(free: list[int]) -> None:
        taken = [(k, i) for k, i in zip(free, queue, strict=False)]
        for k in free:
            running[k] = None
        if not taken:
            return
        slots, picks = [k for k, _ in taken], [int(seeds[i]) for _, i in taken]
        obs, infos = venv.reset_envs(slots, picks)
        planners.reset(slots, picks)
        for (k, i), o, info in zip(taken, obs, infos, strict=True):
            running[k] = _Running(i, o, info)

    start(list(range(n)))
    while True:
        now = [(k, r) for k, r in enumerate(running) if r is not None]
        if not now:
            break
        slots = [k for k, _ in now]
        tic = time.perf_counter()
        actions = planners.act(slots, np.stack([r.obs for _, r in now]),
                               [r.info for _, r in now])
        share = (time.perf_counter() - tic) * 1e3 / len(slots)
        obs, rewards, terminated, truncated, infos = venv.step_envs(slots, actions)
        ended = []
        for j, (k, r) in enumerate(now):
            r.times.append(share)
            r.shared += len(slots)
            r.total += float(rewards[j])
            r.obs, r.info = obs[j], infos[j]
            if terminated[j] or truncated[j]:
                results[r.index] = _result(planners.name, venv.envs[k].map.name,
                                           int(seeds[r.index]), r.info, r.total, r.times,
                                           r.shared / len(r.times))
                ended.append(k)
        if ended:
            start(ended)
    return [results[i] for i in range(len(seeds))]
