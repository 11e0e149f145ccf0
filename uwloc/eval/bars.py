"""Issue 16's bars on judged cells: a planner's failure within its bound, fewer
localizations than every baseline that keeps it, and within 10 % of the per-map oracle
threshold; and how much of a verdict is the judged seeds' luck (:func:`drawn_bars`).

A cell is a map and a budget c_hat. Its bound is ``max(c_hat, floor + FLOOR_MARGIN)``, the
floor being the failure of a fix before every move (``static:1``) on the same seeds. The
rivals are the paper's baselines, the budget pacer and the threshold chosen on the
validation maps; the oracle is the grid threshold with the fewest localizations within the
bound on the judged seeds themselves. ``scripts/bench_transfer.py`` plays the cells.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.stats import upper_bound

FLOOR_MARGIN = 0.03  # the bar: failure <= max(c_hat, floor + 0.03)
UCB_SLACK = 0.05  # ... and its 95 % upper bound at most this above that
ORACLE_RATIO = 1.1  # at most this times the oracle threshold's localizations


def cell_bound(c_hat: Any, floor: Any) -> Any:
    """The failure a cell allows: c_hat, or its floor plus :data:`FLOOR_MARGIN` where that is
    higher (scalars, or arrays over draws)."""
    return np.maximum(c_hat, floor + FLOOR_MARGIN) if isinstance(floor, np.ndarray) else max(
        c_hat, floor + FLOOR_MARGIN)


def budget_kept(agg: dict[str, Any], bound: float) -> bool:
    """The issue's bar on one cell: failure within ``bound``, its 95 % upper bound within
    ``UCB_SLACK`` of it."""
    return bool(agg["failure_rate"] <= bound and agg["failure_ucb95"] <= bound + UCB_SLACK)


def budget_specs(template: str, budgets: tuple[float, ...]) -> list[tuple[str, float]]:
    """``template`` (``{c}`` for the budget) at each budget: (spec, c_hat) pairs."""
    return [(template.format(c=f"{c:g}"), c) for c in budgets]


def shielded_spec(spec: str, mode: str) -> str:
    """``spec`` with shield ``mode`` (``""``: the spec as given, any planner)."""
    return f"{spec},shield={mode}" if mode else spec


def choose_threshold(aggs: list[dict[str, Any]], c_hat: float) -> str:
    """The threshold spec with the fewest localizations within ``c_hat`` (else the safest)."""
    tps = [a for a in aggs if a["spec"].startswith("tp:")]
    within = [a for a in tps if a["failure_rate"] <= c_hat]
    if within:
        return min(within, key=lambda a: a["mean_localizations"])["spec"]
    return min(tps, key=lambda a: a["failure_rate"])["spec"]


def verdicts(test: list[dict[str, Any]], chosen: dict[float, str], rl: str,
             budgets: tuple[float, ...], shields: tuple[str, ...]) -> list[dict[str, Any]]:
    """Per map and budget: the policy against the bars of issue 16, and each shield's
    failure and localizations."""
    by = {(a["map"], a["spec"]): a for a in test}
    rows = []
    for m in dict.fromkeys(a["map"] for a in test):
        floor = by[m, "static:1"]["failure_rate"]
        for spec, c in budget_specs(rl, budgets):
            a = by[m, spec]
            bound = cell_bound(c, floor)
            meets = lambda x, b=bound: x["failure_rate"] <= b  # noqa: E731
            rivals = {s: by[m, s] for s in rivals_of(c, chosen)}
            beaten = [s for s, x in rivals.items()
                      if meets(x) and x["mean_localizations"] < a["mean_localizations"]]
            oracle = [x for (mm, s), x in by.items()
                      if mm == m and s.startswith("tp:") and meets(x)]
            best = min(oracle, key=lambda x: x["mean_localizations"]) if oracle else None
            rows.append({
                "map": m, "c_hat": c, "floor": floor, "bound": bound, "spec": spec,
                "failure": a["failure_rate"], "failure_ucb95": a["failure_ucb95"],
                "localizations": a["mean_localizations"], "ledger": a["predicted_failure_rate"],
                **{f"shield_{mode}": by[m, f"{spec},shield={mode}"]["failure_rate"]
                   for mode in shields},
                **{f"shield_{mode}_localizations":
                   by[m, f"{spec},shield={mode}"]["mean_localizations"] for mode in shields},
                "budget_kept": budget_kept(a, bound),
                "fewer_than_baselines": not beaten, "beaten_by": beaten,
                "oracle": best["spec"] if best else None,
                "oracle_localizations": best["mean_localizations"] if best else None,
                "within_10pct_of_oracle": bool(best is None or a["mean_localizations"]
                                               <= ORACLE_RATIO * best["mean_localizations"]),
            })
    return rows


def bar_counts(rows: list[dict[str, Any]]) -> str:
    """How many cells meet the bars: the budget kept, and with it fewer localizations than
    every baseline that keeps it, within 10 % of the oracle, and both."""
    kept = [r for r in rows if r["budget_kept"]]
    fewer = sum(r["fewer_than_baselines"] for r in kept)
    oracle = sum(r["within_10pct_of_oracle"] for r in kept)
    both = sum(r["fewer_than_baselines"] and r["within_10pct_of_oracle"] for r in kept)
    mean = sum(r["localizations"] for r in rows) / len(rows)
    return (f"  against the whole run: budget kept in {len(kept)} of {len(rows)}; with it fewer "
            f"localizations than every baseline that keeps it in {fewer}, within 10 % of the "
            f"oracle in {oracle}, both in {both}; mean localizations {mean:.1f}")


def rivals_of(c_hat: float, chosen: dict[float, str]) -> tuple[str, ...]:
    """The baselines a planner must need fewer localizations than, at budget ``c_hat``."""
    return ("m2xl", "m3xl", f"bp:2,c={c_hat:g}", chosen[c_hat])


# ---------------------------------------------------------------- the judge's luck
def read_episodes(paths: list[Path]) -> dict[tuple[str, str], dict[int, tuple[bool, int]]]:
    """Per (map, spec): seed -> (failed, localizations), from ``episodes.jsonl`` logs."""
    out: dict[tuple[str, str], dict[int, tuple[bool, int]]] = {}
    for path in paths:
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                out.setdefault((r["map"], r["spec"]), {})[r["seed"]] = (
                    bool(r["failure"]), r["localizations"])
    return out


def judge_draws(n: int, draws: int, seed: int) -> np.ndarray:
    """(draws + 1, n) multiplicities of the ``n`` judged seeds: row 0 the seeds themselves,
    then bootstrap draws. One draw serves every map and planner: their seeds are paired."""
    rng = np.random.default_rng(seed)
    return np.vstack([np.ones(n, dtype=np.int64),
                      rng.multinomial(n, np.full(n, 1.0 / n), size=draws)])


@dataclass(frozen=True)
class Drawn:
    """One spec's outcomes on every draw: failure rate, its 95 % upper bound and the mean
    localizations, each of shape (draws + 1,)."""

    failure: np.ndarray
    ucb95: np.ndarray
    localizations: np.ndarray

    @classmethod
    def of(cls, failed: np.ndarray, localizations: np.ndarray,
           weights: np.ndarray) -> Drawn:
        """From per-seed outcomes (n,) and the draws' multiplicities (draws + 1, n)."""
        n = len(failed)
        k = weights @ np.asarray(failed, dtype=np.int64)
        return cls(k / n, _upper_bounds(n)[k],
                   weights @ np.asarray(localizations, np.float64) / n)

    def fewer_fixes(self, factor: float) -> Drawn:
        """The same failures with ``factor`` times the localizations: a planner on a
        frontier that much below this one's."""
        return Drawn(self.failure, self.ucb95, self.localizations * factor)


@cache
def _upper_bounds(n: int) -> np.ndarray:
    """The 95 % upper bound of a failure rate, for 0..n failures out of n."""
    return np.array([upper_bound(j, n) for j in range(n + 1)])


def drawn_table(episodes: dict[str, dict[int, tuple[bool, int]]], seeds: list[int],
                weights: np.ndarray) -> dict[str, Drawn]:
    """One map's specs (those played on every judged seed) on every draw."""
    table = {}
    for spec, rows in episodes.items():
        if set(seeds) <= set(rows):
            table[spec] = Drawn.of(np.array([rows[e][0] for e in seeds]),
                                   np.array([rows[e][1] for e in seeds]), weights)
    return table


def drawn_bars(table: dict[str, Drawn], a: Drawn, c_hat: float,
               chosen: dict[float, str]) -> tuple[np.ndarray, np.ndarray]:
    """Per draw: is planner ``a``'s budget kept at ``c_hat`` on the map of ``table``, and does
    it meet every bar (kept, fewer localizations than every rival that keeps the bound,
    within 10 % of the oracle)? What :func:`verdicts` says of draw 0, the judged seeds
    (tested)."""
    bound = cell_bound(c_hat, table["static:1"].failure)
    kept = (a.failure <= bound) & (a.ucb95 <= bound + UCB_SLACK)
    beaten = np.zeros_like(kept)
    for r in rivals_of(c_hat, chosen):
        beaten |= (table[r].failure <= bound) & (table[r].localizations < a.localizations)
    oracle = np.full(len(bound), np.inf)
    for s, x in table.items():
        if s.startswith("tp:"):
            oracle = np.minimum(oracle, np.where(x.failure <= bound, x.localizations, np.inf))
    return kept, kept & ~beaten & (a.localizations <= ORACLE_RATIO * oracle)


def spread(counts: np.ndarray) -> str:
    """Mean and 5-95 % range of a count over draws."""
    lo, hi = np.percentile(counts, [5, 95])
    return f"mean {np.mean(counts):.1f} (5-95 %: {lo:.0f}-{hi:.0f})"
