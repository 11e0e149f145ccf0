"""Each figure function, on a tiny real run, writes the files it promises."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uwloc.eval import plots
from uwloc.eval.evaluate import evaluate
from uwloc.eval.plan import Setting, grid_plan


@pytest.fixture(scope="module")
def aggregates(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    plan = grid_plan(["m3xl", "never"], [Setting("train", {"map": "train", "n_particles": 30})],
                     episodes=2, seed=0)
    out = tmp_path_factory.mktemp("run")
    report = evaluate(plan, out, progress=False)
    assert (out / "tradeoff_train.png").stat().st_size > 0  # `uwloc eval` writes it too
    return report.aggregates


def _fake(spec: str, failure: float, locs: float, verdict: str) -> dict[str, Any]:
    return {"spec": spec, "failure_rate": failure, "mean_localizations": locs,
            "constraint_verdict": verdict, "c_hat": 0.4}


def test_cheapest_within_budget_prefers_what_provably_keeps_c_hat() -> None:
    aggs = [_fake("a", 0.1, 20, "holds"), _fake("b", 0.3, 8, "unclear"),
            _fake("c", 0.2, 12, "holds"), _fake("d", 0.6, 1, "violated")]
    assert plots.cheapest_within_budget(aggs)["spec"] == "c"
    # nothing provably within the budget: fall back to the measured failure
    aggs = [_fake("b", 0.3, 8, "unclear"), _fake("e", 0.35, 5, "unclear"),
            _fake("d", 0.6, 1, "violated")]
    assert plots.cheapest_within_budget(aggs)["spec"] == "e"
    assert plots.cheapest_within_budget([_fake("d", 0.6, 1, "violated")]) is None


def test_comparison_plots_write_bars_and_one_tradeoff_per_setting(
        aggregates: list[dict[str, Any]], tmp_path: Path) -> None:
    files = plots.comparison_plots(aggregates, tmp_path)
    assert [f.name for f in files] == ["localizations.png", "success.png",
                                       "tradeoff_train.png"]
    assert all(f.stat().st_size > 1000 for f in files)


def test_title_names_settings_episodes_and_budget(aggregates: list[dict[str, Any]]) -> None:
    title = plots._title(aggregates, "outcome")
    assert "train" in title and "n = 2" in title and "c_hat = 0.4" in title


def test_tradeoff_sweep_and_heatmap_write_their_files(aggregates: list[dict[str, Any]],
                                                      tmp_path: Path) -> None:
    assert plots.tradeoff_plot(aggregates, tmp_path / "t.png").stat().st_size > 1000
    sweep = plots.sweep_plot(aggregates, {"train": 1.0}, "level", tmp_path / "s.png")
    assert sweep.stat().st_size > 1000
    rock = np.zeros((6, 8), dtype=bool)
    visits = np.zeros((6, 8), dtype=int)
    visits[2, 1:6] = 3
    prob = np.where(visits > 0, 0.3, 0.0)
    heat = plots.heatmap_plot(rock, prob, visits, (2, 1), (2, 5), "tiny", tmp_path / "h.png")
    assert heat.stat().st_size > 1000
