"""One episode of one planner in one env: the single place where a planner meets the env.

Recording and evaluation hook into :func:`run_episode` through ``on_reset``/``on_step`` instead
of writing their own loops, so a recorded or evaluated episode is the same episode. It lives
with the planners because every room above them (recording, evaluation) needs it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from uwloc.planners.base import Planner
from uwloc.sim.env import LocalizeEnv

StepHook = Callable[[int, np.ndarray, int, float, dict[str, Any]], None]


@dataclass
class EpisodeResult:
    """The outcome of one episode; ``decision_ms`` holds the planner's time per action."""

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
    return EpisodeResult(
        planner=planner.name,
        map=env.map.name,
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
    )
