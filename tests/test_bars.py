"""Issue 16's bars: the bootstrap's draw 0 is the verdict, and luck moves borderline cells only."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.eval.bars import drawn_bars, drawn_table, judge_draws, verdicts
from uwloc.stats import upper_bound

SEEDS = list(range(100, 300))
CHOSEN = {0.1: "tp:0.004", 0.2: "tp:0.008", 0.3: "tp:0.012", 0.4: "tp:0.02"}
GRID = ("tp:0.002", "tp:0.004", "tp:0.008", "tp:0.012", "tp:0.02", "tp:0.03")


def _episodes(rng: np.random.Generator, rates: dict[str, tuple[float, float]],
              ) -> dict[str, dict[int, tuple[bool, int]]]:
    """Per spec: seed -> (failed, localizations) at a failure rate and a mean of fixes."""
    return {spec: {e: (bool(rng.random() < p), int(rng.poisson(locs))) for e in SEEDS}
            for spec, (p, locs) in rates.items()}


def _aggregates(episodes: dict[str, dict[int, tuple[bool, int]]]) -> list[dict]:
    out = []
    for spec, rows in episodes.items():
        k = sum(rows[e][0] for e in SEEDS)
        out.append({"map": "m", "spec": spec, "failure_rate": k / len(SEEDS),
                    "failure_ucb95": upper_bound(k, len(SEEDS)),
                    "mean_localizations": sum(rows[e][1] for e in SEEDS) / len(SEEDS),
                    "predicted_failure_rate": 0.0})
    return out


def _cell_specs(rng: np.random.Generator) -> dict[str, tuple[float, float]]:
    """A map whose thresholds trade fixes for failure, with baselines and a planner."""
    floor = rng.uniform(0.0, 0.3)
    rates = {"static:1": (floor, 60.0), "m2xl": (rng.uniform(0.1, 0.5), 12.0),
             "m3xl": (rng.uniform(0.1, 0.5), 9.0)}
    for i, t in enumerate(GRID):
        rates[t] = (min(1.0, floor + 0.05 * i + rng.uniform(0, 0.03)), 30.0 - 4 * i)
    for c in CHOSEN:
        rates[f"bp:2,c={c:g}"] = (rng.uniform(0.05, 0.5), rng.uniform(5, 25))
        rates[f"plan:c={c:g}"] = (rng.uniform(0.0, 0.5), rng.uniform(5, 25))
    return rates


@pytest.mark.parametrize("seed", range(12))
def test_draw_zero_is_the_verdict(seed: int) -> None:
    rng = np.random.default_rng(seed)
    episodes = _episodes(rng, _cell_specs(rng))
    rows = verdicts(_aggregates(episodes), CHOSEN, "plan:c={c}", tuple(CHOSEN), ())
    table = drawn_table(episodes, SEEDS, judge_draws(len(SEEDS), 5, seed))
    for row in rows:
        kept, both = drawn_bars(table, table[row["spec"]], row["c_hat"], CHOSEN)
        assert kept[0] == row["budget_kept"]
        assert both[0] == (row["budget_kept"] and row["fewer_than_baselines"]
                           and row["within_10pct_of_oracle"])


def test_luck_moves_only_the_borderline_cells() -> None:
    rng = np.random.default_rng(7)
    rates = _cell_specs(rng)
    rates["static:1"] = (0.05, 60.0)
    rates["m2xl"] = rates["m3xl"] = (0.9, 1.0)  # never within the bound
    rates["bp:2,c=0.4"] = (0.9, 1.0)
    rates["plan:c=0.4"] = (0.15, 3.0)  # far inside the bound, the fewest fixes
    episodes = _episodes(rng, rates)
    # at the bound: a planner that fails at the budget itself, with the fewest fixes
    episodes["edge:c=0.4"] = {e: (i < 80, 3) for i, e in enumerate(SEEDS)}  # 0.40 exactly
    episodes["over:c=0.4"] = {e: (i < 120, 3) for i, e in enumerate(SEEDS)}  # 0.60
    table = drawn_table(episodes, SEEDS, judge_draws(len(SEEDS), 400, 0))
    safe = drawn_bars(table, table["plan:c=0.4"], 0.4, CHOSEN)[1][1:].mean()
    kept, both = drawn_bars(table, table["edge:c=0.4"], 0.4, CHOSEN)
    assert safe > 0.99
    assert drawn_bars(table, table["over:c=0.4"], 0.4, CHOSEN)[0][1:].mean() < 0.01
    assert not kept[0]  # its 95 % upper bound lies more than 0.05 above the bound
    assert 0.15 < kept[1:].mean() < 0.6  # a coin flip of the judged seeds
    assert (both <= kept).all()


def test_draws_are_paired_resamples() -> None:
    draws = judge_draws(200, 50, 3)
    assert draws.shape == (51, 200)
    assert (draws[0] == 1).all()
    assert (draws.sum(axis=1) == 200).all()
    assert (judge_draws(200, 50, 3) == draws).all()
    assert not (judge_draws(200, 50, 4) == draws).all()


def test_ties_and_the_oracle_margin() -> None:
    """A rival with as many fixes does not beat the planner; 10 % over the oracle is the
    limit. Outcomes are fixed per seed, so every draw reads the same means."""
    def constant(fail: bool, locs: int) -> dict[int, tuple[bool, int]]:
        return {e: (fail and i % 5 == 0, locs) for i, e in enumerate(SEEDS)}  # 0.2 or 0

    def alternating(a: int, b: int) -> dict[int, tuple[bool, int]]:
        return {e: (False, a if i % 2 else b) for i, e in enumerate(SEEDS)}

    def bars(episodes: dict, spec: str) -> bool:
        table = drawn_table(episodes, SEEDS, judge_draws(len(SEEDS), 3, 1))
        kept, both = drawn_bars(table, table[spec], 0.4, CHOSEN)
        assert kept.all() and (both == both[0]).all()
        name = spec.partition(":")[0]
        row, = verdicts(_aggregates(episodes), CHOSEN, f"{name}:c={{c}}", (0.4,), ())
        assert bool(both[0]) == (row["fewer_than_baselines"] and row["within_10pct_of_oracle"])
        return bool(both[0])

    episodes = {"static:1": constant(False, 60), **{t: constant(True, 40) for t in GRID}}
    episodes["tp:0.03"] = constant(True, 10)  # the oracle (not the chosen tp:0.02): 10 fixes
    for s in ("m2xl", "m3xl", "bp:2,c=0.4"):
        episodes[s] = constant(True, 13)
    episodes["near:c=0.4"] = alternating(10, 11)  # 5 % over the oracle
    episodes["far:c=0.4"] = alternating(11, 12)  # 15 % over it
    assert bars(episodes, "near:c=0.4")
    assert not bars(episodes, "far:c=0.4")
    episodes["m2xl"] = constant(True, 11)
    episodes["tie:c=0.4"] = constant(False, 11)  # as many fixes as a rival: not beaten
    assert bars(episodes, "tie:c=0.4")
    episodes["m2xl"] = constant(True, 10)  # now the rival needs fewer
    assert not bars(episodes, "tie:c=0.4")


def test_a_frontier_below_the_thresholds_passes_where_they_tie() -> None:
    rng = np.random.default_rng(11)
    rates = _cell_specs(rng)
    rates["static:1"] = (0.02, 60.0)
    rates["bp:2,c=0.4"] = (0.3, 20.0)
    episodes = _episodes(rng, rates)
    table = drawn_table(episodes, SEEDS, judge_draws(len(SEEDS), 200, 2))
    chosen = CHOSEN[0.4]
    half = table[chosen].fewer_fixes(0.5)  # the chosen threshold's risk, half its fixes
    kept, both = drawn_bars(table, half, 0.4, CHOSEN)
    assert (kept == drawn_bars(table, table[chosen], 0.4, CHOSEN)[0]).all()  # the same failures
    assert (both == kept).all()  # and always fewer fixes than every rival, the oracle included
