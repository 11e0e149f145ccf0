"""The `uwloc` command: rollout's JSON contract and clean errors with exit status 2."""

from __future__ import annotations

import json

import pytest

from uwloc.cli import main

KEYS = {"success_rate", "failure_rate", "timeout_rate", "mean_localizations", "mean_steps",
        "timing", "episodes"}


def test_rollout_json_has_the_keys_scripts_depend_on(capsys):
    assert main(["rollout", "--planner", "m3xl", "--map", "train", "--episodes", "3",
                 "--seed", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert KEYS <= set(out) and out["episodes"] == 3
    assert abs(out["success_rate"] + out["failure_rate"] + out["timeout_rate"] - 1) < 1e-9
    assert set(out["timing"]) == {"decision_ms_median", "decision_ms_p99", "decision_ms_shared"}
    assert 1 < out["timing"]["decision_ms_shared"] <= 3  # three episodes played together


def test_rollout_batched_and_per_episode_play_the_same_episodes(capsys):
    argv = ["rollout", "--planner", "riskrl", "--map", "train", "--episodes", "5", "--seed",
            "2", "--json"]
    runs = []
    for extra in ([], ["--per-episode"]):
        assert main(argv + extra) == 0
        runs.append(json.loads(capsys.readouterr().out))
    shared = [r.pop("timing")["decision_ms_shared"] for r in runs]
    assert runs[0] == runs[1]
    assert shared[0] > 1 and shared[1] == 1


def test_rollout_json_differs_between_runs_only_in_timing(capsys):
    argv = ["rollout", "--planner", "tp:0.03", "--episodes", "3", "--seed", "4", "--json"]
    runs = []
    for _ in range(2):
        assert main(argv) == 0
        out = json.loads(capsys.readouterr().out)
        out.pop("timing")
        runs.append(out)
    assert runs[0] == runs[1]
    assert not [k for k in runs[0] if "_ms" in k]


def test_the_rollout_progress_bar_counts_finished_episodes(monkeypatch):
    from tqdm import tqdm

    from uwloc import progress
    from uwloc.eval import rollout
    from uwloc.planners.base import make_planner
    from uwloc.sim.env import LocalizeEnv

    seen = []

    class Watched(tqdm):
        def set_postfix(self, *args, **kwargs):
            seen.append(self.n)  # the count beside the rates of the episodes finished so far
            super().set_postfix(*args, **kwargs)

    monkeypatch.setattr(progress, "tqdm", Watched)  # the bar every long job's progress makes
    env = LocalizeEnv(map="train")
    rollout.run_episodes(env, make_planner("m3xl", env_config=env.config), range(3))
    assert seen == [1, 2, 3], "the bar shows one episode fewer than its rates cover"


def test_rollout_plain_output_and_env_overrides(capsys):
    assert main(["rollout", "--planner", "tp:0.05", "--episodes", "2",
                 "--env", "world_fix.kind=pattern", "--env", "world_motion.forward_prob=0.9"]) == 0
    text = capsys.readouterr().out
    assert "success rate" in text and "decision latency" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["rollout", "--planner", "nope"], "unknown planner 'nope'"),
        (["rollout", "--map", "atlantis"], "unknown map 'atlantis'"),
        (["rollout", "--episodes", "0"], "--episodes must be at least 1"),
        (["rollout", "--env", "world_motion.forward_prob=2"], "forward_prob must lie in [0, 1]"),
        (["rollout", "--env", "nonsense=1"], "unknown field(s) nonsense"),
        (["rollout", "--planner", "tp:high"], "expected a number"),
    ],
)
def test_user_errors_exit_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_eval_planner_lists_keep_parameters_with_their_planner():
    from uwloc.commands import script_args
    from uwloc.commands.common import split_specs

    assert split_specs("ccpomcp:sims=500,depth=30,m3xl,tp:0.02", "--planners") == [
        "ccpomcp:sims=500,depth=30", "m3xl", "tp:0.02"]
    args = script_args.experiment_parser("", "out", 1).parse_args(
        ["--planners", "ccpomcp:sims=5,depth=3,m3xl"])  # the scripts split them alike
    assert script_args.planners(args) == ["ccpomcp:sims=5,depth=3", "m3xl"]


def test_a_planner_that_never_arrives_is_flagged(capsys):
    """``always`` localizes forever: every episode times out, and rollout says it stalls."""
    assert main(["rollout", "--planner", "always", "--map", "train", "--episodes", "2",
                 "--max-steps", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["timeout_rate"] == 1.0 and out["stalls"] is True
    assert main(["rollout", "--planner", "always", "--map", "train", "--episodes", "2",
                 "--max-steps", "30"]) == 0
    assert "stalls" in capsys.readouterr().out
    assert main(["rollout", "--planner", "m3xl", "--episodes", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stalls"] is False
