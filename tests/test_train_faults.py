"""Training never loses a run: checkpoints on a clock, rows on disk, refusals, SIGKILL."""

from __future__ import annotations

import csv
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.cli import build_parser, main
from uwloc.commands.train import build_config
from uwloc.config import to_dict
from uwloc.errors import UwlocError
from uwloc.planners.base import make_planner
from uwloc.planners.rl_policy import POLICIES_DIR
from uwloc.rl import checkpoint
from uwloc.rl.config import riskrl_config
from uwloc.rl.metrics import MetricsSink
from uwloc.rl.trainer import Trainer

REPO = Path(__file__).resolve().parent.parent
# a cheap final selection: the fault test is about the training loop
QUICK = {"selection.pool": 2, "selection.final_thresholds": [0.5], "selection.shortlist": 1}


class Probe:
    """A sink that runs ``check(episode)`` after each episode row (the CSV sink wrote first)."""

    def __init__(self, check):  # type: ignore[no-untyped-def]
        self.check = check

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None:
        self.check(episode)

    def log_update(self, update: int, metrics: dict[str, float]) -> None:
        pass

    def log_eval(self, index: int, metrics: dict[str, float]) -> None:
        pass

    def close(self) -> None:
        pass


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_last_checkpoint_is_written_on_a_clock_and_rows_reach_the_disk(tmp_path: Path) -> None:
    seen: dict[int, tuple[bool, int]] = {}

    def check(episode: int) -> None:
        seen[episode] = ((tmp_path / "last.pt").exists(), len(rows(tmp_path / "episodes.csv")))

    cfg = toy_config(**{"train.steps": 600, "train.checkpoint_first_s": 1e-3,
                        "train.checkpoint_every_s": 1e3, **QUICK})
    Trainer(cfg, Corridor, tmp_path, sinks=[Probe(check)], progress=False).train()
    n = cfg.train.n_envs
    assert not seen[n][0] and seen[n + 1][0]  # after the first round, long before the end
    assert all(count == episode for episode, (_, count) in seen.items())  # flushed as written
    assert isinstance(Probe(check), MetricsSink)


def test_sigterm_is_handled_like_ctrl_c(tmp_path: Path) -> None:
    def check(episode: int) -> None:
        if episode == 6:
            os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.getsignal(signal.SIGTERM)
    trainer = Trainer(toy_config(**{"train.steps": 10**6}), Corridor, tmp_path,
                      sinks=[Probe(check)], progress=False)
    result = trainer.train()
    assert result.interrupted and result.counters.episodes == 8  # the round was finished
    assert checkpoint.load(tmp_path / "last.pt", "trainer")["counters"]["episodes"] == 8
    assert signal.getsignal(signal.SIGTERM) is previous


def test_a_run_directory_that_holds_anything_is_refused_without_resume_or_overwrite(
        tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = toy_config(**{"train.steps": 100, **QUICK})
    trainer = Trainer(cfg, Corridor, run, progress=False)
    trainer.train()
    (run / "last.pt").unlink()  # a run killed before its first checkpoint leaves rows behind
    with pytest.raises(UwlocError, match=r"already holds a run.*--overwrite"):
        Trainer(cfg, Corridor, run, progress=False)
    with pytest.raises(UwlocError, match=r"last\.pt does not exist.*--overwrite"):
        Trainer(cfg, Corridor, run, resume=True, progress=False)
    again = Trainer(cfg, Corridor, run, overwrite=True, progress=False)
    again.train()
    episodes = [int(r["episode"]) for r in rows(run / "episodes.csv")]
    assert episodes == list(range(1, again.counters.episodes + 1))  # no rows of the old run


def test_resume_refuses_arguments_that_disagree_with_the_run_by_name(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    run.mkdir()
    saved = to_dict(riskrl_config(map="train", n_particles=100))
    (run / "config.json").write_text(json.dumps(saved))
    for argv, named in ((["--algo", "baserl"], "--algo 'baserl' (the run has 'riskrl')"),
                        (["--map", "chesapeake"], "--map 'chesapeake' (the run has 'train')"),
                        (["--seed", "3"], "--seed 3 (the run has 0)"),
                        (["--set", "sac.gamma=0.5"], "--set sac.gamma 0.5 (the run has 0.9)")):
        assert main(["train", "--out", str(run), "--resume", "--quiet", *argv]) == 2
        err = capsys.readouterr().err
        assert named in err, err
    # what agrees with the run passes (as the risk sweep resumes with its own arguments)
    args = build_parser().parse_args(["train", "--out", str(run), "--resume", "--algo",
                                      "riskrl", "--risk", "0.4", "--seed", "0", "--map",
                                      "train", "--set", "sac.lr=0.0001", "--minutes", "3"])
    assert build_config(args).train.minutes == 3


def test_resuming_a_spent_budget_finishes_only_what_is_unfinished(tmp_path: Path) -> None:
    cfg = toy_config(**{"train.steps": None, "train.minutes": 0.04, **QUICK})
    done = Trainer(cfg, Corridor, tmp_path, progress=False)
    done.train()
    kept = ("last.pt", "best.pt", "final.pt", "selection.csv")
    stamp = [(tmp_path / name).stat().st_mtime_ns for name in kept]
    again = Trainer(cfg, Corridor, tmp_path, resume=True, progress=False)
    again.train()
    assert again.counters.rounds == done.counters.rounds  # no new round
    assert [(tmp_path / name).stat().st_mtime_ns for name in kept] == stamp  # nothing redone
    # killed during the final selection: the resumed run makes the choice, and trains no more
    (tmp_path / "selection.csv").unlink()
    state = checkpoint.load(tmp_path / "last.pt", "trainer")
    state["selection"]["chosen"] = None
    checkpoint.save(tmp_path / "last.pt", "trainer",
                    {k: v for k, v in state.items() if k not in ("format", "kind")})
    third = Trainer(cfg, Corridor, tmp_path, resume=True, progress=False)
    third.train()
    assert third.counters.rounds == done.counters.rounds and (tmp_path / "selection.csv").exists()
    # a larger budget trains on, and the choice is made again from the pool as it is now
    # (larger than what the first run spent, however loaded the machine: a budget of minutes
    # is wall time, and a round on a busy CI core can overrun the first one's twice over)
    chosen_before = (tmp_path / "selection.csv").stat().st_mtime_ns
    larger = 2 * done.counters.wall_time / 60 + 0.04
    more = Trainer(toy_config(**{"train.steps": None, "train.minutes": larger, **QUICK}),
                   Corridor, tmp_path, resume=True, progress=False)
    result = more.train()
    assert more.counters.rounds > done.counters.rounds and more.counters.evals > done.counters.evals
    chosen = [r for r in rows(tmp_path / "selection.csv") if r["chosen"] == "True"]
    assert result.best is more.selection.chosen and int(chosen[0]["eval"]) == result.best.eval
    assert (tmp_path / "selection.csv").stat().st_mtime_ns != chosen_before


class Stalls(Corridor):
    """Never arrives, never fails: every episode is a timeout."""

    def __init__(self) -> None:
        super().__init__(length=10**6, drift=0.0, max_steps=30)


def test_a_policy_that_always_times_out_is_never_feasible(tmp_path: Path) -> None:
    result = Trainer(toy_config(**{"train.steps": 300, **QUICK}), Stalls, tmp_path,
                     progress=False).train()
    assert result.best is not None and result.best.failure_rate == 0.0
    assert result.best.timeout_rate == 1.0 and not result.feasible
    assert all(r["feasible"] == "0" for r in rows(tmp_path / "evals.csv"))


def test_unreadable_checkpoints_say_so_in_one_line_and_never_suggest_unsafe_loading(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "random.pt"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(UwlocError) as info:
        checkpoint.load(bad)
    message = str(info.value)
    assert "\n" not in message and "weights_only" not in message and str(bad) in message
    assert main(["rollout", "--planner", str(bad), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "weights_only" not in err and len(err.strip().splitlines()) == 1


def test_every_torch_load_is_weights_only() -> None:
    calls = [(p, line) for p in (REPO / "uwloc").rglob("*.py")
             for line in p.read_text().splitlines() if "torch.load(" in line]
    assert calls and all("weights_only=True" in line for _, line in calls), calls


def test_an_exported_policy_folder_is_a_checkpoint(tmp_path: Path) -> None:
    folder = tmp_path / "my_policy"
    shutil.copytree(POLICIES_DIR / "riskrl_train", folder)
    mine, shipped = make_planner(str(folder)), make_planner("riskrl")
    obs = np.stack([np.linspace(0.0, 0.08, 30), np.linspace(60, 1, 30)], 1).astype(np.float32)
    mine.reset(0)
    shipped.reset(0)
    info = {"floor_ahead": 0.05, "risk_spent": 0.0}  # what a budget-aware policy also reads
    assert [mine.act(o, info) for o in obs] == [shipped.act(o, info) for o in obs]
    assert mine.lagrange_multiplier == shipped.lagrange_multiplier
    (folder / "policy.pt").unlink()
    with pytest.raises(UwlocError, match="a folder without a policy"):
        make_planner(str(folder))


# ---------------------------------------------------------------------------- the fault test
FAULT = {"train.steps": 2400, "train.eval_every_steps": 400, "train.checkpoint_first_s": 0.3,
         "train.checkpoint_every_s": 0.3, **QUICK}
CHILD = """
import json, sys
from toy import Corridor, toy_config  # tests/toy.py
from uwloc.rl.trainer import Trainer
Trainer(toy_config(**json.loads(sys.argv[1])), Corridor, sys.argv[2], progress=False).train()
"""


def without_times(path: Path) -> list[dict[str, str]]:
    out = rows(path)
    for r in out:
        r.pop("wall_time", None)
        r.pop("update_ms", None)
    return out


def test_sigkill_at_a_random_moment_after_a_checkpoint_loses_nothing(tmp_path: Path) -> None:
    run = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(REPO), str(REPO / "tests")))}
    child = subprocess.Popen([sys.executable, "-c", CHILD, json.dumps(FAULT), str(run)],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not (run / "last.pt").exists():
        assert child.poll() is None, child.stderr.read().decode()  # type: ignore[union-attr]
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(random.uniform(0.0, 1.5))
    assert child.poll() is None, "the run ended before the kill: make FAULT longer"
    child.kill()  # SIGKILL
    child.wait()
    (run / ".last.pt.torn.tmp").write_bytes(b"half a checkpoint")  # as if killed mid-write
    cfg = toy_config(**FAULT)
    resumed = Trainer(cfg, Corridor, run, resume=True, progress=False)
    assert resumed.counters.episodes > 0  # it continued from a checkpoint
    resumed.train()
    straight = Trainer(cfg, Corridor, tmp_path / "straight", progress=False)
    straight.train()
    episodes = [int(r["episode"]) for r in rows(run / "episodes.csv")]
    assert episodes == list(range(1, resumed.counters.episodes + 1))  # continuous
    for name, key in (("updates.csv", "update"), ("evals.csv", "eval")):
        numbers = [int(r[key]) for r in rows(run / name)]
        assert numbers == sorted(set(numbers)), name  # no duplicate rows
    for name in ("episodes.csv", "updates.csv", "evals.csv"):  # as if never killed
        assert without_times(run / name) == without_times(tmp_path / "straight" / name), name
    pts = sorted(p.name for p in run.glob("*.pt"))
    assert pts == ["best.pt", "final.pt", "last.pt"]
    for name in pts:
        checkpoint.load(run / name)  # torch.load(weights_only=True) inside
    assert not [p.name for p in run.iterdir() if p.name.endswith(".tmp")]  # no torn writes left
