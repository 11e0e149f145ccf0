"""The paper-experiment functions on tiny budgets: the right settings, figures and verdicts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.eval import experiments as ex
from uwloc.sim.env import LocalizeEnv

ENV = {"n_particles": 30}


def opts(tmp_path: Path) -> ex.RunOptions:
    return ex.RunOptions(tmp_path, workers=1, progress=False)


def test_noise_settings_change_the_world_and_optionally_not_the_filter() -> None:
    matched = LocalizeEnv(**ex.noise_setting("transition", 0.6).env).config
    assert matched.world_motion.forward_prob == 0.6
    assert matched.assumed_motion.forward_prob == 0.6
    mismatched = LocalizeEnv(**ex.noise_setting("transition", 0.6, mismatch=True).env).config
    assert mismatched.world_motion.forward_prob == 0.6
    assert mismatched.assumed_motion.forward_prob == 0.8  # the filter's default model
    obs = LocalizeEnv(**ex.noise_setting("observation", 0.4, mismatch=True).env).config
    assert (obs.world_fix.kind, obs.world_fix.true_prob) == ("pattern", 0.4)
    assert obs.assumed_fix.kind == "exact"
    with pytest.raises(UwlocError, match="transition or observation"):
        ex.noise_setting("sonar", 0.5)
    with pytest.raises(UwlocError, match="clashes"):  # an --env override the sweep would drop
        ex.noise_setting("transition", 0.6, world_motion={"forward_prob": 0.9})


def test_transition_sweep_writes_a_figure_and_noise_hurts(tmp_path: Path) -> None:
    report = ex.noise_sweep("transition", ["m3xl"], opts(tmp_path), episodes=12,
                            levels=(1.0, 0.5), **ENV)
    assert (tmp_path / "transition_noise.png").stat().st_size > 0
    exact, noisy = report.aggregates
    assert exact["setting"] == "train:forward=1"
    # with exact motion and exact fixes nothing can go wrong; at 50/25/25 plenty does
    assert exact["failure_rate"] == 0.0 and exact["constraint_verdict"] == "holds"
    assert noisy["failure_rate"] > 0.2


def test_heatmap_counts_every_decision_on_the_predefined_path(tmp_path: Path) -> None:
    report = ex.heatmaps(["m2xl"], opts(tmp_path), runs=3, maps=("chesapeake",), **ENV)
    setting = report.plan.settings[0]
    assert {r["seed"] for r in report.rows} == {0, 1, 2}
    # one path for every run, although a harbour draws a task per seed otherwise
    env = LocalizeEnv(**setting.env)
    starts = set()
    for seed in (5, 6):
        env.reset(seed=seed)
        starts.add((env.start_cell, env.goal_cell))
    assert starts == {(tuple(setting.env["start"]), tuple(setting.env["goal"]))}
    cells = json.loads((tmp_path / "heatmaps.json").read_text())[0]["cells"]
    counts = np.array(cells)
    assert counts[:, 2].sum() == sum(r["steps"] for r in report.rows)
    assert counts[:, 3].sum() == sum(r["localizations"] for r in report.rows)
    assert (tmp_path / "heatmap_chesapeake_m2xl.png").stat().st_size > 0


def test_risk_sweep_trains_through_the_cli_and_judges_each_policy_by_its_budget(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[list[str]] = []

    def fake_main(argv: list[str]) -> int:
        calls.append(argv)
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        (out / "best.pt").write_bytes(b"")
        return 0

    monkeypatch.setattr("uwloc.cli.main", fake_main)
    # the fake checkpoints are evaluated as a heuristic, so the sweep runs without torch
    from uwloc.planners import base

    real = base.make_planner

    def stand_in(spec: str, **ctx: object) -> object:
        return real("m3xl" if spec.endswith(".pt") else spec, **ctx)

    monkeypatch.setattr(base, "make_planner", stand_in)
    monkeypatch.setattr("uwloc.eval.worker.make_planner", stand_in)
    report = ex.risk_sweep(opts(tmp_path), episodes=3, levels=(0.1, 0.5),
                           train_args=["--minutes", "1"], **ENV)
    assert [c[c.index("--risk") + 1] for c in calls] == ["0.1", "0.5"]
    for argv in calls:
        assert argv[:3] == ["train", "--algo", "riskrl"]
        assert argv[argv.index("--minutes") + 1] == "1"
        assert argv[argv.index("--particles") + 1] == "30"  # trained as it is evaluated
    assert [a["c_hat"] for a in report.aggregates] == [0.1, 0.5]
    assert (tmp_path / "risk_sweep.png").stat().st_size > 0
    # a second run reuses the trained policies
    ex.risk_sweep(ex.RunOptions(tmp_path / "again", progress=False), episodes=1,
                  levels=(0.1,), runs_dir=tmp_path / "runs", **ENV)
    assert len(calls) == 2


def test_the_baselines_time_each_decision_alone(tmp_path: Path) -> None:
    """The inference-time claim reads the baselines' latency: a batched chunk would hand it
    each env's share of a batched call instead of one robot's decision time."""
    ex.baselines(["tp:0.02"], opts(tmp_path), episodes=16, maps=("train",), **ENV)  # chunks of 2
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 16 and all(r["decision_ms_shared"] == 1.0 for r in rows)
