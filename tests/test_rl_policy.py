"""Policies as planners, save/load round trips, and the ``uwloc train`` command."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.cli import main
from uwloc.errors import UwlocError
from uwloc.planners.base import make_planner
from uwloc.planners.rl_policy import shipped_policy_path
from uwloc.rl.checkpoint import load_policy
from uwloc.rl.trainer import Trainer

MAP = str(Path(__file__).parent / "data" / "rl_short.txt")
SMALL = ["--set", "net.lstm_hidden=16", "--set", "net.actor_layers=[32]",
         "--set", "net.critic_layers=[32]", "--set", "train.n_envs=2",
         "--set", "train.greedy_envs=1", "--set", "train.warmup_episodes=2",
         "--set", "train.updates_per_round=1", "--set", "train.eval_episodes=4",
         "--set", "train.eval_every_steps=100000", "--set", "train.buffer_episodes=50",
         "--set", "selection.final_episodes=4", "--set", "selection.confirm_episodes=4"]


def observations(n: int = 40, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.random(n) * 0.1, np.linspace(30, 0, n)], 1).astype(np.float32)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Trainer, Path]:
    run = tmp_path_factory.mktemp("toy")
    trainer = Trainer(toy_config(**{"train.steps": 400}), Corridor, run, progress=False)
    trainer.train()
    return trainer, run


def test_saved_policy_acts_exactly_like_the_trained_one(toy_run: tuple[Trainer, Path]) -> None:
    trainer, run = toy_run
    loaded, config, meta = load_policy(run / "final.pt")
    assert config == trainer.config and meta["env_steps"] == trainer.counters.env_steps
    obs = observations()
    s1, s2 = trainer.policy.initial_state(1), loaded.initial_state(1)
    for o in obs:
        p1, _ = trainer.policy.probabilities(o, s1)
        p2, _ = loaded.probabilities(o, s2)
        assert p1 == pytest.approx(p2, abs=0)
        a1, s1 = trainer.policy.predict(o, s1, deterministic=True)
        a2, s2 = loaded.predict(o, s2, deterministic=True)
        assert a1 == a2


def test_decision_threshold_moves_the_deterministic_policy(
        toy_run: tuple[Trainer, Path]) -> None:
    """LOCALIZE exactly where P(localize) exceeds the threshold, so a higher threshold
    localizes less; the threshold a checkpoint was selected with is the one it acts with."""
    trainer, run = toy_run
    policy = trainer.policy
    obs = np.tile(observations(), (4, 1))
    state = policy.initial_state(len(obs))
    p, _ = policy.probabilities(obs, state)
    counts = []
    for t in np.quantile(p, [0.25, 0.5, 0.75]):  # the untrained actor's P is near 0.15
        moved = type(policy)(policy.actor, policy.features, policy.net, t)
        actions, _ = moved.predict(obs, moved.initial_state(len(obs)), deterministic=True)
        assert np.array_equal(actions, (p > t).astype(np.int64))
        counts.append(int(actions.sum()))
    assert counts[0] > counts[1] > counts[2]
    with pytest.raises(ValueError, match="threshold"):
        type(policy)(policy.actor, policy.features, policy.net, 1.0)
    data = torch.load(run / "final.pt", weights_only=True)
    data["meta"]["threshold"] = 0.7
    torch.save(data, run / "moved.pt")
    assert load_policy(run / "moved.pt")[0].threshold == 0.7
    data["meta"]["threshold"] = 1.5
    torch.save(data, run / "broken.pt")
    with pytest.raises(UwlocError, match="threshold"):
        load_policy(run / "broken.pt")


def test_planner_from_a_checkpoint_path_keeps_its_recurrent_state(
        toy_run: tuple[Trainer, Path]) -> None:
    _, run = toy_run
    planner = make_planner(str(run / "best.pt"))
    also = make_planner(f"rl:{run / 'last.pt'}")  # a trainer checkpoint works too
    policy, _, _ = load_policy(run / "best.pt")
    obs = observations()
    planner.reset(0)
    state = policy.initial_state(1)
    for o in obs:
        expected, state = policy.predict(o, state, deterministic=True)
        assert planner.act(o, {}) == int(expected[0])
    also.reset(0)
    assert also.act(obs[0], {}) in (0, 1)
    # recordings plot the lambda the policy was selected at
    _, config, meta = load_policy(run / "best.pt")
    assert config.constraint.enabled and meta["lambda"] is not None
    assert planner.lagrange_multiplier == pytest.approx(meta["lambda"])


def test_batched_prediction_with_resets_equals_episodes_one_by_one(
        toy_run: tuple[Trainer, Path]) -> None:
    policy, _, _ = load_policy(toy_run[1] / "best.pt")
    obs = observations(12)

    def alone(seq: np.ndarray) -> list[int]:
        state, out = policy.initial_state(1), []
        for o in seq:
            a, state = policy.predict(o, state)
            out.append(int(a[0]))
        return out

    # env 0 runs one episode of 12 steps; env 1 starts a fresh episode at step 6
    state = policy.initial_state(2)
    got: list[list[int]] = [[], []]
    for t in range(12):
        o1 = obs[t] if t < 6 else obs[t - 6]
        acts, state = policy.predict(np.stack([obs[t], o1]), state,
                                     episode_start=np.array([False, t == 6]))
        got[0].append(int(acts[0]))
        got[1].append(int(acts[1]))
    assert got[0] == alone(obs)
    assert got[1][6:] == alone(obs[:6])


def test_bad_checkpoints_give_user_errors(tmp_path: Path, toy_run: tuple[Trainer, Path]) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(UwlocError, match="not a readable uwloc checkpoint"):
        make_planner(str(bad))
    _, run = toy_run
    data = torch.load(run / "best.pt", weights_only=True)
    data["config"]["net"]["lstm_hidden"] = 99
    torch.save(data, tmp_path / "mismatch.pt")
    with pytest.raises(UwlocError, match="do not match its config"):
        make_planner(str(tmp_path / "mismatch.pt"))


def test_shipped_policies_load_as_planners(train_env) -> None:  # type: ignore[no-untyped-def]
    for algo in ("riskrl", "baserl"):
        assert shipped_policy_path(algo).is_file()
        planner = make_planner(algo, env_config=train_env.config, env=train_env)
        obs, info = train_env.reset(seed=0)
        planner.reset(0)
        assert planner.act(obs, info) in (0, 1)
        # RiskRL carries the lambda it was selected at (for recordings), BaseRL none
        assert (planner.lagrange_multiplier is not None) == (algo == "riskrl")
    with pytest.raises(UwlocError, match="no shipped riskrl policy"):
        make_planner("riskrl:nowhere")


def test_train_command_records_into_its_run_folder_and_refuses_a_taken_one_first(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    args = ["train", "--map", MAP, "--steps", "60", "--out", str(out), "--quiet", *SMALL]
    # the recording inside --out is no earlier run's file
    assert main([*args, "--rerun", str(out / "train.rrd")]) == 0
    assert (out / "train.rrd").stat().st_size > 0 and (out / "best.pt").is_file()
    capsys.readouterr()
    import uwloc.sim.env

    def no_env(*_: object, **__: object) -> None:
        raise AssertionError("an env was built before the run folder was checked")

    monkeypatch.setattr(uwloc.sim.env.LocalizeEnv, "__init__", no_env)
    assert main(args) == 2
    assert "already holds a run" in capsys.readouterr().err
    started = tmp_path / "started"  # killed before its first checkpoint
    started.mkdir()
    shutil.copy(out / "config.json", started / "config.json")
    assert main(["train", "--out", str(started), "--resume"]) == 2
    assert "last.pt does not exist" in capsys.readouterr().err


def test_train_command_runs_resumes_and_refuses_config_changes(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    args = ["train", "--algo", "riskrl", "--map", MAP, "--risk", "0.3", "--steps", "60",
            "--out", str(out), "--quiet", *SMALL]
    assert main(args) == 0
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()
    assert main(["train", "--out", str(out), "--resume", "--steps", "120", "--quiet"]) == 0
    assert load_policy(out / "final.pt")[2]["env_steps"] >= 120
    assert main(["train", "--out", str(out), "--resume", "--set", "sac.lr=0.1"]) == 2
    assert "--set sac.lr 0.1 (the run has 0.0001)" in capsys.readouterr().err
    assert main(args) == 2  # the run directory is taken
    assert "already holds a run" in capsys.readouterr().err
    export = tmp_path / "shipped"
    assert main(["train", "--out", str(out), "--resume", "--quiet", "--export",
                 str(export)]) == 0
    assert make_planner(str(export / "policy.pt")).act(np.zeros(2, np.float32),
                                                         {"floor_ahead": 0.0}) in (0, 1)
    assert (export / "config.json").is_file()


def test_population_trains_members_in_parallel_and_keeps_the_best(tmp_path: Path) -> None:
    out = tmp_path / "pop"
    args = ["train", "--algo", "riskrl", "--map", MAP, "--steps", "40", "--out", str(out),
            "--population", "2", "--quiet", *SMALL]
    assert main(args) == 0
    rows = (out / "population.csv").read_text().splitlines()
    assert rows[0].startswith("seed,") and len(rows) == 3
    chosen = [r.split(",")[0] for r in rows[1:] if r.endswith("True")]
    assert len(chosen) == 1
    assert (out / "best.pt").read_bytes() == (out / f"seed{chosen[0]}" / "best.pt").read_bytes()
    assert main(args) == 2  # not empty: refuses to mix runs


def test_fourier_features_of_d_hat_single_out_places_and_old_configs_are_refused() -> None:
    from uwloc.config import to_dict
    from uwloc.rl.config import FeatureConfig, riskrl_config, run_config_from_dict
    from uwloc.rl.features import FeatureTracker

    cfg = FeatureConfig(d_periods=(4.0, 16.0))
    assert cfg.dim == 8
    obs = np.array([[0.02, 7.0], [0.02, 11.0], [0.02, 15.0]], dtype=np.float32)
    f = FeatureTracker(cfg, 3).features(obs)
    assert f.shape == (3, 8) and f.dtype == np.float32
    plain = FeatureTracker(FeatureConfig(d_periods=()), 1).features(obs[:1])[0]
    np.testing.assert_allclose(f[0, :4], plain)
    # period 4: 7, 11 and 15 steps share a phase; period 16 tells 7 from 15
    np.testing.assert_allclose(f[0, 4:6], f[1, 4:6], atol=1e-5)
    np.testing.assert_allclose(f[0, 4:6], f[2, 4:6], atol=1e-5)
    assert np.abs(f[0, 6:] - f[2, 6:]).max() > 0.5
    with pytest.raises(UwlocError, match=r"features\.d_periods"):
        FeatureConfig(d_periods=(4.0, 0.0))
    saved = to_dict(riskrl_config())  # a config saved before the option existed
    del saved["features"]["d_periods"]
    with pytest.raises(UwlocError, match=r"features\.d_periods.*1fade45"):
        run_config_from_dict(saved)  # refused, not read with the new default


@pytest.mark.parametrize(("policy", "calibrated", "warned"), [
    ("priced", None, True), ("priced", {"cells": 32, "unreached": 0, "ratio": 1.01}, False),
    ("train", None, False)])
def test_population_of_priced_runs_says_when_its_choice_needs_the_validation_maps(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        policy: str, calibrated: dict | None, warned: bool) -> None:
    """The members' own rule ranked priced runs against their calibrated validation: a priced
    population chosen without calibrated scores says so, one chosen by them or a budget one
    does not (the members' training is stubbed)."""
    run = tmp_path / "pop" / "seed0"
    run.mkdir(parents=True)
    shutil.copy(shipped_policy_path("riskrl", policy), run / "best.pt")
    choice = SimpleNamespace(failure_rate=0.2, timeout_rate=0.0, localizations=3.0, episodes=4)
    monkeypatch.setattr("uwloc.rl.population.train_population", lambda out, seeds, command: (
        SimpleNamespace(seed=0, run_dir=run, choice=choice, calibrated=calibrated), [0]))
    assert main(["train", "--out", str(tmp_path / "pop"), "--population", "2", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert ("members' own selection does not predict" in captured.err) == warned
    assert ("by calibrated score" in captured.out) == (calibrated is not None)
