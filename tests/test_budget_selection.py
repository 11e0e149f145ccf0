"""Trained on the family, selected off it: maps per slot, the test maps refused, candidates
scored at several budgets with floor-aware feasibility."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.config import SelectionConfig, TrainConfig, check_not_test_maps
from uwloc.rl.evaluate import Score
from uwloc.rl.selection import Candidate, Rule
from uwloc.rl.trainer import Trainer, make_envs


@pytest.mark.parametrize("name", ["chesapeake", "st_thomas", "ST_Thomas", "gen:2000",
                                  "gen:1990-2010", "gen:0-5000", "maps/chesapeake.txt"])
def test_test_maps_are_refused(name: str) -> None:
    with pytest.raises(UwlocError, match="test map"):
        check_not_test_maps((name,), "train.maps")
    with pytest.raises(UwlocError, match=r"selection\.maps"):
        SelectionConfig(maps=(name,))
    with pytest.raises(UwlocError, match=r"train\.maps"):
        TrainConfig(maps=("train", name))


def test_training_and_validation_maps_are_allowed() -> None:
    check_not_test_maps(("train", "gen:0-63", "gen:1000-1015", "gen:7", "my_map"), "x")


def test_trainer_refuses_an_env_on_a_test_map(tmp_path: Path) -> None:
    with pytest.raises(UwlocError, match=r"env\.map"):
        Trainer(toy_config(env={"map": "chesapeake"}), Corridor, tmp_path, progress=False)


def test_slots_cycle_through_the_maps() -> None:
    made = make_envs(lambda name: name, ("train", "gen:0-63"), 5)
    assert made == ["train", "gen:0-63", "train", "gen:0-63", "train"]
    assert len(make_envs(lambda: "one", (), 3)) == 3


def _at(*budgets: tuple[float, int, int, float]) -> Candidate:
    scores = tuple(Score(n, f, localizations=5.0, c=c, floor=floor)
                   for c, n, f, floor in budgets)
    n = sum(b.episodes for b in scores)
    return Candidate(n, sum(b.failures for b in scores), localizations=5.0, by_budget=scores)


def test_feasible_at_every_budget_or_near_the_floor() -> None:
    rule = Rule(0.4, 0.05, margin=0.0, floor_slack=0.03)
    ok = _at((0.1, 100, 9, 0.0), (0.4, 100, 38, 0.0))
    assert rule.feasible(ok)
    assert not rule.feasible(_at((0.1, 100, 15, 0.0), (0.4, 100, 10, 0.0)))  # 0.15 > 0.1
    # a floor of 0.25: at c = 0.1 within 0.28 is all a planner can do
    assert rule.feasible(_at((0.1, 100, 27, 0.25), (0.4, 100, 38, 0.25)))
    assert not rule.feasible(_at((0.1, 100, 30, 0.25), (0.4, 100, 38, 0.25)))
    with_margin = Rule(0.4, 0.05, margin=0.02)
    assert not with_margin.feasible(ok)  # at c = 0.1: 0.09 > 0.1 - 0.02
    ranked = rule.ranked([_at((0.1, 100, 40, 0.0)), _at((0.1, 100, 20, 0.0))])
    assert ranked[0].failures == 20  # the least excess first


def test_pooling_keeps_the_budgets_apart() -> None:
    first = _at((0.1, 100, 10, 0.0), (0.3, 100, 20, 0.1))
    more = Score(100, 20, 0, 80, 4.0, by_budget=(Score(100, 40, 0, 60, 4.0, c=0.3, floor=0.3),))
    pooled = first.pooled(more)
    by_c = {b.c: b for b in pooled.by_budget}
    assert by_c[0.1].failures == 10 and by_c[0.3].failures == 60
    assert by_c[0.3].episodes == 200 and by_c[0.3].floor == pytest.approx(0.2)
    summary = pooled.summary()
    assert summary["failure_c0.3"] == pytest.approx(0.3)
    assert Candidate(**asdict(pooled)) == pooled  # as a checkpoint restores it


def test_a_run_screens_and_selects_at_several_budgets_on_the_selection_maps(
        tmp_path: Path) -> None:
    made: list[float] = []

    def factory(drift: str = "0.15") -> Corridor:
        made.append(float(drift))
        return Corridor(width=2, drift=float(drift))

    cfg = toy_config(**{"train.steps": 600, "train.maps": ["0.1", "0.2"],
                        "selection.maps": ["0.3"], "selection.budgets": [0.1, 0.3],
                        "constraint.c_range": [0.05, 0.5], "features.budget": True,
                        "features.d_periods": [], "selection.pool": 2})
    trainer = Trainer(cfg, factory, tmp_path, progress=False)
    result = trainer.train()
    assert sorted(made) == [0.1, 0.1, 0.2, 0.2, 0.3, 0.3, 0.3, 0.3]
    best = result.best
    assert best is not None and [b.c for b in best.by_budget] == [0.1, 0.3]
    assert sum(b.episodes for b in best.by_budget) == best.episodes
    assert "failure_c0.1" in (tmp_path / "selection.csv").read_text().splitlines()[0]


def test_each_budget_meets_every_member_of_a_map_family():
    """Screening seeds are consecutive and a family plays member ``seed mod size``: a cycle of
    budgets would give each budget a quarter of a 16-map family; blocks give it all of them."""
    from uwloc.rl.evaluate import budgets_for

    seeds = 100_000 + np.arange(100)
    budgets = budgets_for([0.1, 0.2, 0.3, 0.4], len(seeds))
    for c in (0.1, 0.2, 0.3, 0.4):
        assert (budgets == c).sum() == 25
        assert len(set((seeds[budgets == c] % 16).tolist())) == 16
