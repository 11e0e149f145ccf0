"""Aggregate metrics of one cell (planner x setting) from its per-episode rows.

Built on :func:`uwloc.eval.rollout.summarize` (whose keys scripts rely on), adding what a
comparison needs: Wilson intervals of the rates, the risk-constraint verdict, the risk ledger
(:func:`ledger`: the failure rate the filter predicted, beside the measured one) and the map's
floor (:func:`with_floor`: the failure of localizing before every move, which no budget below
can be kept against).
"""

from __future__ import annotations

import math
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
                   "risk_spent", "decision_ms_median", "decision_ms_max")
FLOOR_SPEC = "static:1"  # localize before every move: the least failure any planner can have
LEDGER_Z = 1.959963984540054  # two-sided 95 %
# a planner that runs out of steps this often stalls rather than plans: flagged in tables and
# rollouts (the training selection refuses such a policy at the same rate)
STALL_TIMEOUT_RATE = 0.05


def stalls(timeout_rate: float) -> bool:
    """Does a planner with this timeout rate stall (more than a few per cent of episodes)?"""
    return timeout_rate > STALL_TIMEOUT_RATE


def to_result(row: dict[str, Any]) -> EpisodeResult:
    """An episode row back as a result (rows logged before the ledger existed lack it)."""
    return EpisodeResult(**{k: row[k] for k in _RESULT_FIELDS if k in row})


def ledger(risk_spent: list[float] | np.ndarray, failed: list[bool] | np.ndarray
           ) -> dict[str, Any]:
    """The risk ledger of some episodes: predicted failure (mean final ``risk_spent``) against
    measured failure, judged on their paired difference.

    By optional stopping E[risk_spent] = P(failure) when ``p_hat`` is calibrated, so the
    per-episode difference ``failed - risk_spent`` has mean 0; ``ledger_flag`` is
    ``disagree`` when its 95 % interval (normal, paired: both come from the same episodes)
    excludes 0. A disagreement is a finding (the filter's model is wrong), not noise.
    """
    risk = np.asarray(risk_spent, dtype=float)
    fail = np.asarray(failed, dtype=float)
    n = len(risk)
    gap = fail - risk
    half = LEDGER_Z * float(gap.std(ddof=1)) / math.sqrt(n) if n > 1 else math.inf
    mean_gap = float(gap.mean())
    return {
        "predicted_failure_rate": float(risk.mean()),
        "ledger_gap": mean_gap,
        "ledger_gap_ci95": [mean_gap - half, mean_gap + half],
        "ledger_flag": "disagree" if abs(mean_gap) > half else "ok",
    }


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
        # a family's episodes play several maps: the aggregate names the family
        "map": rows[0]["map"] if len({r["map"] for r in rows}) == 1 else cell.setting.env["map"],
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
        "stalls": stalls(base["timeout_rate"]),
        **ledger([float(r.get("risk_spent", math.nan)) for r in rows],
                 [bool(r["failure"]) for r in rows]),
    }


def with_floor(aggregates: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each aggregate with its setting's floor, where a ``static:1`` cell ran on it: the floor's
    failure rate and interval, and ``budget_feasible`` False when c_hat lies below the floor's
    95 % lower bound (no planner can be expected to keep it there)."""
    floors = {a["setting"]: a for a in aggregates if a["spec"] == FLOOR_SPEC}
    out = []
    for agg in aggregates:
        floor = floors.get(agg["setting"])
        extra: dict[str, Any] = {"floor_failure_rate": None, "floor_ci95": None,
                                 "budget_feasible": None}
        if floor is not None:
            lo, hi = floor["failure_ci95"]
            extra = {"floor_failure_rate": floor["failure_rate"], "floor_ci95": [lo, hi],
                     "budget_feasible": bool(agg["c_hat"] >= lo)}
        out.append({**agg, **extra})
    return out


# the columns of aggregates.csv: one row per planner and setting, intervals split in two
AGGREGATE_COLUMNS = ("setting", "map", "spec", "planner", "episodes", "success_rate",
                     "success_lo", "success_hi", "failure_rate", "failure_lo", "failure_hi",
                     "timeout_rate", "mean_localizations", "std_localizations", "mean_steps",
                     "mean_return", "mean_sim_time", "decision_ms_median", "decision_ms_p99",
                     "c_hat", "constraint_verdict", "constraint_confidence", "failure_ucb95",
                     "predicted_failure_rate", "ledger_gap", "ledger_flag",
                     "floor_failure_rate", "budget_feasible", "stalls")


def aggregate_row(agg: dict[str, Any]) -> dict[str, Any]:
    """The flat record of one aggregate in aggregates.csv."""
    flat = {**agg, "success_lo": agg["success_ci95"][0], "success_hi": agg["success_ci95"][1],
            "failure_lo": agg["failure_ci95"][0], "failure_hi": agg["failure_ci95"][1]}
    return {k: flat.get(k) for k in AGGREGATE_COLUMNS}
