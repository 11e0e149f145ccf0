"""Runs, checkpoints and resume on the numpy corridor (no simulator, a few seconds each)."""

from __future__ import annotations

import csv
import json
import os
import signal
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl import checkpoint
from uwloc.rl.config import ConstraintConfig, SelectionConfig
from uwloc.rl.evaluate import Score
from uwloc.rl.selection import Candidate, Selection, rule
from uwloc.rl.trainer import Trainer


def train(run_dir: Path, resume: bool = False, **overrides: object) -> Trainer:
    trainer = Trainer(toy_config(**overrides), Corridor, run_dir, resume=resume,
                      progress=False)
    trainer.train()
    return trainer


def actor_params(path: Path) -> dict[str, torch.Tensor]:
    return checkpoint.load(path, "trainer")["agent"]["modules"]["actor"]


def episode_rows(path: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader(open(path)))
    for r in rows:
        r.pop("wall_time")
    return rows


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path: Path) -> None:
    straight = train(tmp_path / "straight", **{"train.steps": 900})
    train(tmp_path / "split", **{"train.steps": 450})
    resumed = train(tmp_path / "split", resume=True, **{"train.steps": 900})
    assert resumed.counters.env_steps == straight.counters.env_steps
    assert resumed.counters.updates == straight.counters.updates > 0
    a, b = actor_params(tmp_path / "straight/last.pt"), actor_params(tmp_path / "split/last.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert resumed.dual.lam == straight.dual.lam
    # the metrics files read as if the run had never stopped
    assert (episode_rows(tmp_path / "split/episodes.csv")
            == episode_rows(tmp_path / "straight/episodes.csv"))


def test_run_directory_contents_and_refusals(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(run, **{"train.steps": 300})
    for name in ("config.json", "episodes.csv", "updates.csv", "evals.csv", "last.pt",
                 "best.pt", "final.pt"):
        assert (run / name).is_file(), name
    with pytest.raises(UwlocError, match="already holds a run"):
        train(run)
    with pytest.raises(UwlocError, match="config differs"):
        train(run, resume=True, **{"sac.lr": 0.5})
    with pytest.raises(UwlocError, match="cannot resume"):
        checkpoint.load(run / "best.pt", "trainer")


def test_a_run_saved_before_a_config_field_existed_resumes_with_its_default(
        tmp_path: Path) -> None:
    """A checkpoint whose config lacks a field added since (here the prices of failure, which
    a resume may not change) reads it with the default, as its config.json does, and
    resumes."""
    run = tmp_path / "run"
    train(run, **{"train.steps": 200})
    data = checkpoint.load(run / "last.pt", "trainer")
    del data["config"]["constraint"]["prices"]
    torch.save(data, run / "last.pt")
    resumed = train(run, resume=True, **{"train.steps": 300})
    assert resumed.counters.env_steps >= 300


def test_corrupt_or_foreign_checkpoints_get_clear_errors(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(run, **{"train.steps": 200})
    data = (run / "last.pt").read_bytes()
    (run / "last.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(UwlocError, match=r"last\.pt: not a readable uwloc checkpoint"):
        train(run, resume=True)
    torch.save({"weights": torch.zeros(3)}, run / "foreign.pt")
    with pytest.raises(UwlocError, match="format"):
        checkpoint.load_policy(run / "foreign.pt")
    with pytest.raises(UwlocError, match="no such checkpoint"):
        checkpoint.load_policy(run / "missing.pt")


def cand(i: int, fails: int, locs: float, timeouts: int = 0, n: int = 100) -> Candidate:
    return Candidate(n, fails, timeouts, localizations=locs, eval=i)


def test_the_best_screening_is_chosen_feasibility_first_and_timeouts_count() -> None:
    selection = Selection(SelectionConfig(pool=3, screen_margin=0.03), ConstraintConfig(), 0)
    c_ok = 36  # within 0.4 - 0.03
    assert selection.offer(cand(1, 90, 0.0))  # the first is the best so far
    assert selection.offer(cand(2, 50, 9.0))  # less infeasible
    assert selection.offer(cand(3, c_ok, 20.0))  # feasible beats any infeasible
    assert not selection.offer(cand(4, 60, 1.0))
    assert selection.offer(cand(5, c_ok, 5.0))  # then fewer localizations
    assert not selection.offer(cand(6, 0, 6.0))
    # a policy that never arrives never fails, and is never within budget
    assert not selection.offer(cand(7, 0, 0.0, timeouts=100))
    assert not selection.feasible(cand(7, 0, 0.0, timeouts=100))
    assert not selection.feasible(cand(8, 0, 3.0, timeouts=6))  # over 5 % timeouts
    assert selection.best is not None and selection.best.eval == 5
    assert [c.eval for c in selection.pool] == [5, 6, 3]  # the pool is the same ranking


def test_without_a_budget_the_rule_ranks_by_return_and_still_counts_timeouts() -> None:
    free = rule(ConstraintConfig(mode="none"), SelectionConfig(), 0.0, failure_reward=-256.0)
    a, b, stalled = cand(1, 10, 3.0), cand(2, 0, 20.0), cand(3, 0, 1.0, timeouts=50)
    # returns: -3 - 25.6 = -28.6 against -20: the safer one is better
    assert [c.eval for c in free.ranked([a, b, stalled])] == [2, 1, 3]
    assert not free.feasible(stalled)


class NaNCorridor(Corridor):
    def step(self, action: int):  # type: ignore[no-untyped-def]
        obs, _, term, trunc, info = super().step(action)
        return obs, float("nan"), term, trunc, info


def test_non_finite_updates_stop_the_run_and_never_reach_a_checkpoint(tmp_path: Path) -> None:
    trainer = Trainer(toy_config(**{"train.steps": 2000}), NaNCorridor, tmp_path,
                      progress=False)
    before = {k: v.clone() for k, v in trainer.agent.actor.state_dict().items()}
    with pytest.raises(UwlocError, match="non-finite"):
        trainer.train()
    after = trainer.agent.actor.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert trainer.agent.all_finite()
    assert not (tmp_path / "last.pt").exists()


class CtrlC:
    """A metrics sink that presses Ctrl-C (SIGINT to this process) after a few episodes."""

    def __init__(self, after: int) -> None:
        self.after, self.seen, self.closed = after, 0, False

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None:
        self.seen += 1
        if self.seen == self.after:
            os.kill(os.getpid(), signal.SIGINT)

    def log_update(self, update: int, metrics: dict[str, float]) -> None:
        pass

    def log_eval(self, index: int, metrics: dict[str, float]) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def test_ctrl_c_finishes_the_round_saves_and_resumes(tmp_path: Path) -> None:
    sink = CtrlC(after=10)
    before = signal.getsignal(signal.SIGINT)  # not always Python's own: nohup'd jobs ignore it
    trainer = Trainer(toy_config(**{"train.steps": 10**6}), Corridor, tmp_path, sinks=[sink],
                      progress=False)
    result = trainer.train()
    assert result.interrupted and sink.closed
    assert result.counters.episodes == 12  # the round of 4 in which Ctrl-C came was finished
    saved = checkpoint.load(tmp_path / "last.pt", "trainer")
    assert saved["counters"]["episodes"] == 12
    assert signal.getsignal(signal.SIGINT) is before  # the trainer's handler is gone again
    resumed = train(tmp_path, resume=True, **{"train.steps": result.counters.env_steps + 50})
    assert resumed.counters.episodes > 12


def test_final_choice_is_made_on_the_pooled_episodes_by_the_final_margin() -> None:
    final = rule(ConstraintConfig(c_hat=0.4), SelectionConfig(), 0.03, 0.0)  # within 0.37
    pool = [cand(3, 38, 4.0), cand(2, 30, 6.0)]
    assert final.ranked(pool)[0].eval == 2  # 0.38 is not within 0.37
    assert rule(ConstraintConfig(c_hat=0.4), SelectionConfig(), 0.01, 0.0).ranked(
        pool)[0].eval == 3
    assert final.ranked([cand(5, 50, 1.0), cand(6, 45, 3.0)])[0].eval == 6  # none: the safest
    # pooling adds the episodes of a fresh evaluation, timeouts included
    more = Score(100, 40, 10, 50, 2.0)
    pooled = cand(1, 30, 4.0, timeouts=2).pooled(more)
    assert (pooled.episodes, pooled.failures, pooled.timeouts) == (200, 70, 12)
    assert pooled.localizations == 3.0


def test_a_final_choice_made_elsewhere_picks_among_the_scored_points() -> None:
    """``Selection.choose(score, final)``: ``final`` sees every member at every threshold,
    once, and its pick is the choice, the one point played again on the fresh seeds."""
    selection = Selection(SelectionConfig(pool=2, final_thresholds=(0.45, 0.5), shortlist=1,
                                          final_episodes=10, confirm_episodes=10),
                          ConstraintConfig(), 0)
    selection.offer(cand(1, 10, 2.0))
    selection.offer(cand(2, 20, 1.0))  # fewer fixes: the pool's head

    def score(actor: dict, threshold: float, seeds: list[int]) -> Score:
        return Score(len(seeds), 1 if threshold == 0.45 else 3, 0, localizations=threshold)

    class Pick:
        how = "by its index"

        def __init__(self, index: int) -> None:
            self.index, self.seen = index, []

        def __call__(self, points: list[Candidate]) -> Candidate:
            self.seen = [(p.eval, p.threshold) for p in points]
            return points[self.index]

    calls = []

    def counted(actor: dict, threshold: float, seeds: list[int]) -> Score:
        calls.append(len(seeds))
        return score(actor, threshold, seeds)

    last = Pick(-1)
    rows = selection.choose(counted, last)
    assert last.seen == [(2, 0.45), (2, 0.5), (1, 0.45), (1, 0.5)]
    assert calls == [10] * 4 + [10]  # the four points, then the pick alone on fresh seeds
    assert selection.chosen is not None
    assert (selection.chosen.eval, selection.chosen.threshold) == (1, 0.5)
    assert selection.chosen.episodes == 20  # pooled with its confirmation
    assert [(r["eval"], r["threshold"], r["stage"]) for r in rows if r["chosen"]] == [
        (1, 0.5, "confirm")]
    assert [r["stage"] for r in rows].count("confirm") == 1
    selection.config = replace(selection.config, shortlist=0)  # nothing played again
    selection.choose(score, Pick(0))
    assert (selection.chosen.eval, selection.chosen.threshold) == (2, 0.45)
    assert selection.chosen.episodes == 10


def test_run_ends_with_a_pooled_selection(tmp_path: Path) -> None:
    trainer = train(tmp_path, **{"train.steps": 1500, "train.eval_every_steps": 300,
                                 "constraint.c_hat": 0.95})
    sc = trainer.config.selection
    rows = list(csv.DictReader(open(tmp_path / "selection.csv")))
    first = [r for r in rows if r["stage"] == "final"]
    confirmed = [r for r in rows if r["stage"] == "confirm"]
    assert len(first) + len(confirmed) == len(rows)
    assert {float(r["episodes"]) for r in first} == {40}  # the final seeds, not the screening's
    assert {float(r["episodes"]) for r in confirmed} == {40 + 40}  # and the fresh ones
    assert len(first) == len(trainer.selection.pool) * len(sc.final_thresholds)
    assert {float(r["threshold"]) for r in first} == set(sc.final_thresholds)
    assert len(confirmed) == min(sc.shortlist, len(first))
    chosen = [r for r in rows if r["chosen"] == "True"]
    assert len(chosen) == 1 and chosen[0] in confirmed
    best_eval = trainer.selection.best.eval  # type: ignore[union-attr]
    assert float(chosen[0]["eval"]) == best_eval
    best = checkpoint.load(tmp_path / "best.pt")
    pool = {c.eval: c for c in trainer.selection.pool}
    shipped = pool[best_eval].actor
    assert all(torch.equal(best["actor"][k], shipped[k]) for k in shipped)
    policy, _, meta = checkpoint.load_policy(tmp_path / "best.pt")
    assert policy.threshold == meta["threshold"] == float(chosen[0]["threshold"])
    # resuming a finished run with the same budget and rule does nothing again
    before = (tmp_path / "selection.csv").stat().st_mtime_ns, (tmp_path / "last.pt").read_bytes()
    same = train(tmp_path, resume=True, **{"train.steps": 1500, "train.eval_every_steps": 300,
                                           "constraint.c_hat": 0.95})
    assert same.counters.rounds == trainer.counters.rounds
    assert ((tmp_path / "selection.csv").stat().st_mtime_ns,
            (tmp_path / "last.pt").read_bytes()) == before
    # the selection rule may change on resume: the pool is chosen from again, nothing retrains
    again = train(tmp_path, resume=True, **{"train.steps": 1500, "train.eval_every_steps": 300,
                                            "constraint.c_hat": 0.95, "selection.margin": 0.9})
    assert again.counters.updates == trainer.counters.updates
    assert json.loads((tmp_path / "config.json").read_text())["selection"]["margin"] == 0.9
    rows = [r for r in csv.DictReader(open(tmp_path / "selection.csv"))
            if r["stage"] == "confirm"]
    rates = [float(r["failure_rate"]) for r in rows]
    chosen = [float(r["failure_rate"]) for r in rows if r["chosen"] == "True"]
    assert chosen == [min(rates)] or chosen[0] <= 0.05  # infeasible for all: the safest
    # a different rule on resume: decision thresholds and the shortlist may change too
    train(tmp_path, resume=True, **{"train.steps": 1500, "train.eval_every_steps": 300,
                                    "constraint.c_hat": 0.95, "selection.final_thresholds": [0.5],
                                    "selection.shortlist": 0})
    rows = list(csv.DictReader(open(tmp_path / "selection.csv")))
    assert {r["threshold"] for r in rows} == {"0.5"} and len(rows) == len(trainer.selection.pool)
    assert sum(r["chosen"] == "True" for r in rows) == 1


def test_minutes_budget_keeps_back_the_final_selection_of_the_pool_as_it_stands() -> None:
    sc = SelectionConfig()  # 8 candidates, 3 thresholds, 400 episodes; 3 confirmed on 500 more
    assert sc.final_eval_episodes(0) == 0  # nothing screened yet
    assert sc.final_eval_episodes(1) == 3 * 400 + 3 * 500
    assert sc.final_eval_episodes(8) == sc.final_eval_episodes(20) == 8 * 3 * 400 + 3 * 500
    # a final choice made elsewhere plays its one pick again, not the shortlist
    assert sc.final_eval_episodes(8, chosen_elsewhere=True) == 8 * 3 * 400 + 500
    assert replace(sc, shortlist=0).final_eval_episodes(8, chosen_elsewhere=True) == 8 * 3 * 400
    with pytest.raises(UwlocError, match="final_thresholds"):
        SelectionConfig(final_thresholds=(0.5, 0.5))


def test_the_training_recorder_is_a_metrics_sink_that_takes_screenings(tmp_path: Path) -> None:
    from uwloc.record.training import TrainingRecorder
    from uwloc.rl.metrics import MetricsSink

    recorder = TrainingRecorder(tmp_path / "train.rrd")
    assert isinstance(recorder, MetricsSink)  # log_eval included: no getattr in the trainer
    trainer = Trainer(toy_config(**{"train.steps": 300, "train.eval_every_steps": 100,
                                    "selection.pool": 1, "selection.shortlist": 0}),
                      Corridor, tmp_path / "run", sinks=[recorder], progress=False)
    trainer.train()  # closes its sinks
    assert trainer.counters.evals >= 2 and (tmp_path / "train.rrd").stat().st_size > 0
