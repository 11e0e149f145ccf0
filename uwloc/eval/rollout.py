"""Many episodes of one planner, and the summary metrics scripts rely on.

Single episodes run through :func:`uwloc.planners.episode.run_episode`; given a
:class:`~uwloc.planners.base.PlannerBatch`, :func:`run_episodes` plays them
:data:`BATCH_ENVS` at a time on the vector env instead (the same episodes; ``decision_ms`` a
share of each batched call). ``evaluate_spec`` and ``threshold_range`` are what the RiskRL
benchmark and the research scripts measure with.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from uwloc.planners.base import Planner, PlannerBatch
from uwloc.planners.episode import EpisodeResult, run_batched, run_episode
from uwloc.progress import progress as progress_bar
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv

BATCH_ENVS = 16  # episodes played together on the batched path (an eval chunk's most)


def run_episodes(env: LocalizeEnv, planner: Planner, seeds: Iterable[int],
                 progress: bool = True, desc: str | None = None,
                 batch: PlannerBatch | None = None) -> list[EpisodeResult]:
    """Episodes for every seed, with a progress bar showing the running success rate; with
    ``batch`` (the same planner for many envs), up to its ``n`` at a time on a vector env of
    ``env`` and copies of it."""
    seeds = list(seeds)
    results: list[EpisodeResult] = []
    venv = None
    if batch is not None and len(seeds) > 1:
        venv = LocalizeVectorEnv.of([env, *(LocalizeEnv(env.config)
                                            for _ in range(min(batch.n, len(seeds)) - 1))])
    step = venv.num_envs if venv is not None else 1
    with progress_bar(total=len(seeds), desc=desc or planner.name, disable=not progress,
                      leave=False, unit="ep", mininterval=0.5) as bar:
        for i in range(0, len(seeds), step):
            if venv is not None and batch is not None:
                results += run_batched(venv, batch, seeds[i: i + step])
            else:
                results.append(run_episode(env, planner, seeds[i]))
            ok = sum(r.success for r in results) / len(results)
            # counted when it finishes (iterating the bar counted one behind its rates)
            bar.update(min(step, len(seeds) - i))
            bar.set_postfix(success=f"{ok:.2f}",
                            loc=f"{np.mean([r.localizations for r in results]):.1f}")
    return results


def summarize(results: list[EpisodeResult]) -> dict[str, Any]:
    """Rates, localizations, steps and decision latency over episodes (keys are an API)."""
    n = len(results)
    if n == 0:
        raise ValueError("no episodes to summarise")
    times = np.concatenate([r.decision_ms for r in results]) if results else np.zeros(1)
    locs = np.array([r.localizations for r in results], dtype=float)
    failures = [r.failure for r in results if r.failure]
    return {
        "episodes": n,
        "success_rate": sum(r.success for r in results) / n,
        "failure_rate": len(failures) / n,
        "timeout_rate": sum(r.timeout for r in results) / n,
        "failure_reasons": {k: failures.count(k) for k in sorted(set(failures))},
        "mean_localizations": float(locs.mean()),
        "std_localizations": float(locs.std()),
        "mean_steps": float(np.mean([r.steps for r in results])),
        "decision_ms_median": float(np.median(times)),
        "decision_ms_p99": float(np.percentile(times, 99)),
        # envs per timed decision call: 1 alone, more where they ran batched
        "decision_ms_shared": float(np.mean([r.decision_ms_shared for r in results])),
    }


def evaluate_spec(env: LocalizeEnv, spec: str, seeds: Iterable[int]) -> dict[str, Any]:
    """``summarize`` of a planner spec on ``seeds``, with the failure rate's Wilson interval
    (``failure_low``, ``failure_high``) and the per-episode outcomes (for paired bootstraps)."""
    from uwloc.planners.base import make_planner
    from uwloc.stats import wilson_interval

    planner = make_planner(spec, env_config=env.config, env=env)
    results = run_episodes(env, planner, seeds, progress=False)
    s = summarize(results)
    fails = sum(bool(r.failure) for r in results)
    low, high = wilson_interval(fails, s["episodes"])
    per_episode = {"failed": [bool(r.failure) for r in results],
                   "localizations": [r.localizations for r in results]}
    return {"planner": spec, **s, "failure_low": low, "failure_high": high,
            "per_episode": per_episode}


def threshold_range(text: str) -> list[float]:
    """``LOW:HIGH:STEP`` as the thresholds of a threshold-planner sweep, HIGH included."""
    low, high, step = (float(x) for x in text.split(":"))
    return [round(t, 6) for t in np.arange(low, high + step / 2, step)]
