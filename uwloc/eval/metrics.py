"""Aggregate metrics of one cell (planner x setting) from its per-episode rows.

Built on :func:`uwloc.eval.rollout.summarize` (whose keys scripts rely on), adding what a
comparison needs: Wilson intervals of the rates and the risk-constraint verdict.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from uwloc.eval.plan import Cell
from uwloc.eval.rollout import summarize
from uwloc.planners.episode import EpisodeResult
from uwloc.stats import check_constraint, wilson_interval

_RESULT_FIELDS = tuple(f.name for f in fields(EpisodeResult))
# the columns of episodes.csv (and of results.json's episodes): one row per episode
EPISODE_COLUMNS = ("setting", "map", "spec", "planner", "episode", "seed", "success", "failed",
                   "failure", "timeout", "localizations", "steps", "episode_return", "sim_time",
                   "decision_ms_median", "decision_ms_max")


def to_result(row: dict[str, Any]) -> EpisodeResult:
    return EpisodeResult(**{k: row[k] for k in _RESULT_FIELDS})


def episode_row(row: dict[str, Any]) -> dict[str, Any]:
    """The flat per-episode record of episodes.csv / results.json (no latency list)."""
    flat = {"setting": row["setting"], "spec": row["spec"], "episode": row["episode"],
            "failed": int(bool(row["failure"])), **to_result(row).row()}
    for key in ("success", "timeout"):
        flat[key] = int(flat[key])
    return {k: flat[k] for k in EPISODE_COLUMNS}


def aggregate(cell: Cell, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Metrics of one cell; ``rows`` are its episodes (any order)."""
    rows = sorted(rows, key=lambda r: r["episode"])
    base = summarize([to_result(r) for r in rows])
    n = base["episodes"]
    successes = sum(bool(r["success"]) for r in rows)
    failures = sum(bool(r["failure"]) for r in rows)
    check = check_constraint(failures, n, cell.c_hat)
    s_lo, s_hi = wilson_interval(successes, n)
    f_lo, f_hi = wilson_interval(failures, n)
    return {
        "setting": cell.setting.name,
        "map": rows[0]["map"],
        "spec": cell.planner,
        "planner": rows[0]["planner"],
        **base,
        "success_ci95": [s_lo, s_hi],
        "failure_ci95": [f_lo, f_hi],
        "mean_return": float(np.mean([r["episode_return"] for r in rows])),
        "mean_sim_time": float(np.mean([r["sim_time"] for r in rows])),
        "c_hat": cell.c_hat,
        "constraint_met": check.met,
        "constraint_verdict": check.verdict,
        "constraint_confidence": check.confidence,
        "failure_ucb95": check.upper_bound,
    }


# the columns of aggregates.csv: one row per planner and setting, intervals split in two
AGGREGATE_COLUMNS = ("setting", "map", "spec", "planner", "episodes", "success_rate",
                     "success_lo", "success_hi", "failure_rate", "failure_lo", "failure_hi",
                     "timeout_rate", "mean_localizations", "std_localizations", "mean_steps",
                     "mean_return", "mean_sim_time", "decision_ms_median", "decision_ms_p99",
                     "c_hat", "constraint_verdict", "constraint_confidence", "failure_ucb95")


def aggregate_row(agg: dict[str, Any]) -> dict[str, Any]:
    """The flat record of one aggregate in aggregates.csv."""
    flat = {**agg, "success_lo": agg["success_ci95"][0], "success_hi": agg["success_ci95"][1],
            "failure_lo": agg["failure_ci95"][0], "failure_hi": agg["failure_ci95"][1]}
    return {k: flat[k] for k in AGGREGATE_COLUMNS}
