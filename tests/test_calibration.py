"""A planner's knob set on its own map's imagined episodes (``ctp``, ``calibrate=map``): the
curve's reading, the robot's model, determinism and the disk cache, a calibrated threshold
that keeps its budget on episodes it never played, and clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.planners import calibration
from uwloc.planners.base import Replicas, make_batch, make_planner
from uwloc.planners.calibration import CALIBRATION_SEED, Curve, robot_model, threshold_curve
from uwloc.planners.episode import run_batched
from uwloc.planners.heuristics import Threshold
from uwloc.planners.mixture import Mixed
from uwloc.planners.rl_policy import Spec, parse_spec
from uwloc.sim.env import LocalizeEnv, make_config
from uwloc.sim.vector_env import LocalizeVectorEnv


def curve(failure: list[float]) -> Curve:
    n = len(failure)
    return Curve(np.linspace(0.0, 0.1, n), np.array(failure), np.linspace(50, 1, n),
                 np.array(failure), 100)


def test_the_knob_is_read_where_the_monotone_curve_crosses_the_target() -> None:
    c = curve([0.1, 0.2, 0.4, 0.3, 0.8])  # 0.3 after 0.4: a dip of sampling noise
    assert c.knob_for(0.05) == 0.0  # below the floor: the most cautious knob
    assert c.knob_for(0.9) == 0.1  # above everything: the least cautious
    assert c.knob_for(0.15) == pytest.approx(0.0125)  # halfway between 0.1 and 0.2
    # the dip is ignored: 0.4 is reached at 0.05 and held to 0.075, then 0.8 at 0.1
    assert c.knob_for(0.4) == pytest.approx(0.075)
    assert c.knob_for(0.6) == pytest.approx(0.0875)
    assert c.target(0.3, 0.03, 0.01) == pytest.approx(0.27)
    assert c.target(0.05, 0.03, 0.01) == pytest.approx(0.11)  # infeasible: the floor + over
    back = Curve.from_json(c.to_json())
    assert all(np.array_equal(getattr(back, k), getattr(c, k))
               for k in ("knobs", "failure", "localizations", "ledger")) and back.tasks == 100


def test_an_isotonic_fit_averages_a_dip_where_the_running_maximum_raises_it() -> None:
    c = curve([0.1, 0.2, 0.4, 0.3, 0.8])
    np.testing.assert_allclose(c.rising("max"), [0.1, 0.2, 0.4, 0.4, 0.8])
    np.testing.assert_allclose(c.rising("iso"), [0.1, 0.2, 0.35, 0.35, 0.8])
    # 0.37 is reached later on the fit than on the running maximum: a less cautious knob
    assert c.knob_for(0.37, "iso") > c.knob_for(0.37, "max")
    assert c.knob_for(0.15, "iso") == c.knob_for(0.15, "max")  # no dip below: the same
    with pytest.raises(UwlocError, match="fit must be one of max, iso"):
        c.rising("spline")


def test_curves_are_compared_at_matched_failure() -> None:
    c = curve([0.1, 0.2, 0.4, 0.3, 0.8])  # localizations 50, 37.75, 25.5, 13.25, 1
    assert c.localizations_at(0.05) is None and c.localizations_at(0.9) is None  # unreached
    assert c.localizations_at(0.15) == pytest.approx(43.875)  # halfway between 50 and 37.75
    # the dip: 0.4 holds from the third knob to the fourth, and is read at the third
    assert c.localizations_at(0.4) == pytest.approx(25.5)
    assert c.localizations_at(0.6) == pytest.approx(7.125)  # between the fourth and the last
    assert c.localizations_at(0.8) == pytest.approx(1.0)
    other = curve([0.3, 0.5, 0.6, 0.7, 0.9])  # reaches neither 0.15 nor 0.95
    points = c.matched(other, [0.15, 0.4, 0.6, 0.95])
    assert [f for f, _, _ in points] == [0.4, 0.6]  # only where both curves reach
    assert points[0][1] == pytest.approx(25.5) and points[1][1] == pytest.approx(7.125)
    assert points[0][2] == pytest.approx(other.localizations_at(0.4))


def test_the_robot_imagines_the_world_with_its_filters_noise() -> None:
    config = make_config(map="train", filter_motion={"kind": "gaussian"},
                         filter_fix={"kind": "pattern"})
    model = robot_model(config)
    assert model.world_motion == config.assumed_motion and model.world_fix == config.assumed_fix
    assert model.assumed_motion == config.assumed_motion
    assert model.assumed_fix == config.assumed_fix
    assert model.map == config.map and model.n_particles == config.n_particles


def test_a_curve_is_deterministic_cached_and_rises_with_the_threshold(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("UWLOC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(calibration, "THRESHOLDS", (0.0, 0.1))
    config = make_config(map="train")
    first = threshold_curve(config, tasks=16)
    files = list((tmp_path / "calibration").glob("*.json"))
    assert len(files) == 1
    # off a terminal (no progress bar) the wait is announced, and its end
    said = capsys.readouterr().err
    assert "calibrating tp on train: 2 knobs x 16 private tasks" in said
    assert "calibrated tp on train in" in said
    # the same outcomes played afresh (the cache removed) and read back from the cache
    files[0].unlink()
    again = threshold_curve(config, tasks=16)
    assert np.array_equal(first.failure, again.failure)
    assert np.array_equal(first.localizations, again.localizations)
    capsys.readouterr()
    cached = threshold_curve(config, tasks=16)
    assert np.array_equal(cached.failure, first.failure)
    assert capsys.readouterr().err == ""  # a cached curve costs nothing to say
    # a fix before every move that risks anything fails far less, and fixes far more
    assert first.failure[0] + 0.2 < first.failure[1]
    assert first.localizations[0] > 3 * first.localizations[1]
    # the imagined episodes are the ones the vector env plays on the private seeds
    venv = LocalizeVectorEnv.of([LocalizeEnv(robot_model(config)) for _ in range(4)])
    results = run_batched(venv, Replicas([Threshold(0.1) for _ in range(4)]),
                          [CALIBRATION_SEED + k for k in range(16)])
    assert np.mean([bool(r.failure) for r in results]) == first.failure[1]


def test_a_replay_plays_the_private_seeds_it_is_given() -> None:
    """``play_knobs(..., first_seed=S)`` plays seeds S, S + 1, ...: a replay on other private
    tasks checks a curve's knobs on episodes it was not read on."""
    played: list[int] = []

    class Recorded(Replicas):
        def reset(self, slots, seeds):  # type: ignore[no-untyped-def]
            played.extend(seeds)
            super().reset(slots, seeds)

    config = robot_model(make_config(map="train"))
    fresh = CALIBRATION_SEED + 1000
    calibration.play_knobs(config, [0.1], lambda t, n: Recorded([Threshold(t)] * n), 6, fresh)
    assert sorted(played) == [fresh + k for k in range(6)]


def test_a_calibrated_threshold_keeps_its_budget_on_episodes_it_never_played(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``ctp:c=0.2`` on ``train``: calibrated on 100 private tasks, judged on 100 others.
    A threshold read off the wrong end of the curve fails about 0 or 0.6 here."""
    monkeypatch.setenv("UWLOC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(calibration, "THRESHOLDS", (0.0, 0.005, 0.01, 0.02, 0.04, 0.1))
    config = make_config(map="train")
    for mix in ("1", "0"):  # the two grid thresholds mixed, or one read between them
        spec = f"ctp:c=0.2,tasks=100,mix={mix}"
        venv = LocalizeVectorEnv.of([LocalizeEnv(config) for _ in range(8)])
        results = run_batched(venv, make_batch(spec, 8, env_config=config), list(range(100)))
        assert {r.planner for r in results} == {spec}
        failure = np.mean([bool(r.failure) for r in results])
        assert 0.06 <= failure <= 0.3, (mix, failure)
    planner = make_planner("ctp:c=0.2,tasks=100,mix=0", env_config=config)
    assert isinstance(planner, Threshold) and 0.0 < planner.threshold < 0.1


def test_a_mixture_plays_each_episode_with_the_knob_its_seed_draws() -> None:
    """Two knobs mixed (``mix=1``): each episode is the episode of the knob its seed draws,
    alone or batched, the second drawn in its share of the episodes; the reading between two
    grid knobs is the linear one's share, a knob the curve meets exactly is played alone."""
    from uwloc.planners.calibration import CalibrationSpec, calibrated_planner
    from uwloc.planners.episode import run_episode
    from uwloc.planners.mixture import draws_second

    config = make_config(map="train")
    seeds = list(range(12))
    venv = LocalizeVectorEnv.of([LocalizeEnv(config) for _ in range(4)])
    alone = {t: run_batched(venv, Replicas([Threshold(t) for _ in range(4)]), seeds)
             for t in (0.0, 0.1)}
    mixed = Mixed(Threshold(0.0), Threshold(0.1), 0.5, "mixed")
    batched = run_batched(venv, mixed.batch(4), seeds)
    drawn = [draws_second(s, 0.5, np.random.default_rng()) for s in seeds]
    assert 0 < sum(drawn) < len(seeds)
    env = LocalizeEnv(config)
    for s, second, r in zip(seeds, drawn, batched, strict=True):
        ref = alone[0.1 if second else 0.0][s]
        assert (r.failure, r.localizations, r.steps) == (ref.failure, ref.localizations,
                                                         ref.steps)
        one = run_episode(env, mixed, s)
        assert (one.failure, one.localizations, one.steps) == (r.failure, r.localizations,
                                                               r.steps)
    share = np.mean([draws_second(s, 0.3, np.random.default_rng()) for s in range(4000)])
    assert share == pytest.approx(0.3, abs=0.025)
    c = curve([0.1, 0.2, 0.4, 0.8])  # knobs 0, 1/30, 2/30, 0.1
    spec = CalibrationSpec(None, 0.0, 0.0, 100, mix=True)
    between = calibrated_planner(c, 0.3, spec, Threshold, "ctp")
    assert isinstance(between, Mixed) and between.weight == pytest.approx(0.5)
    assert (between.first.threshold, between.second.threshold) == (c.knobs[1], c.knobs[2])
    assert between.name == "ctp"
    exact = calibrated_planner(c, 0.2, spec, Threshold, "ctp")
    assert isinstance(exact, Threshold) and exact.threshold == c.knobs[1]
    read = calibrated_planner(c, 0.3, CalibrationSpec(None, 0.0, 0.0, 100, mix=False),
                              Threshold, "ctp")
    assert isinstance(read, Threshold) and read.threshold == pytest.approx(c.knob_for(0.3))
    with pytest.raises(UwlocError, match="weight in"):
        Mixed(Threshold(0.0), Threshold(0.1), 1.0, "bad")


@pytest.mark.parametrize(("spec", "message"), [
    ("ctp:c=0", "c must lie in"), ("ctp:c=2", "c must lie in"), ("ctp:x=1", "unknown key 'x'"),
    ("ctp:margin=1", "margin must lie in"), ("ctp:over=-1", "over must lie in"),
    ("ctp:tasks=2.5", "tasks must be a positive integer"), ("ctp:tasks=0", "tasks must be"),
    ("ctp:c=abc", "c must be a number"), ("ctp:0.2", "key=value"),
    ("ctp:fit=spline", "fit must be one of max, iso"), ("ctp:mix=2", "mix must be 0 or 1")])
def test_ctp_spec_errors_are_one_line(spec: str, message: str) -> None:
    with pytest.raises(UwlocError, match=message) as err:
        make_planner(spec, env_config=make_config(map="train"))
    assert "\n" not in str(err.value)


def test_calibration_needs_the_map_it_plays() -> None:
    with pytest.raises(UwlocError, match="needs the env config"):
        make_planner("ctp:c=0.2")


def test_rl_calibrate_spec() -> None:
    assert parse_spec("riskrl", "c=0.2,calibrate=map,skip=0.002") == Spec(
        None, 0.2, "", False, None, None, 0.002, True, None)
    assert parse_spec("riskrl", "calibrate=map,margin=0.05,over=0.02").over == 0.02
    assert parse_spec("riskrl", "calibrate=map,tasks=400").tasks == 400
    for arg, message in [("calibrate=map,split=map", "pick one"),
                         ("tasks=400", "add calibrate=map"),
                         ("calibrate=map,tasks=0", "positive integer"),
                         ("calibrate=map,tasks=2.5", "positive integer"),
                         ("calibrate=yes", "calibrate must be 0 or map"),
                         ("over=0.02", "add calibrate=map"),
                         ("calibrate=map,over=2", "over must lie in")]:
        with pytest.raises(UwlocError, match=message):
            parse_spec("riskrl", arg)
    with pytest.raises(UwlocError, match="budget-blind"):
        make_planner("riskrl:name=paper,shield=1,c=0.2,calibrate=map",
                     env_config=make_config(map="train"))


def test_the_shipped_priced_policy_follows_its_price_and_wants_calibration() -> None:
    """``riskrl_priced`` (``--preset priced``): at its dearest price input it fixes more than
    at its cheapest, on the same `train` episodes; as a spec it takes c only with
    calibrate=map (its input is a price, not a budget)."""
    from uwloc.planners.rl_policy import planner_from_checkpoint, shipped_policy_path

    with pytest.raises(UwlocError, match="calibrate=map"):
        make_planner("riskrl:name=priced,c=0.2", env_config=make_config(map="train"))
    with pytest.raises(UwlocError, match="drop the shield"):
        make_planner("riskrl:name=priced,c=0.2,calibrate=map,shield=1",
                     env_config=make_config(map="train"))
    path = shipped_policy_path("riskrl", "priced")
    config = make_config(map="train")
    fixes = []
    for knob in (0.05, 0.5):
        venv = LocalizeVectorEnv.of([LocalizeEnv(config) for _ in range(8)])
        batch = planner_from_checkpoint(path, "priced", knob).batch(8)
        results = run_batched(venv, batch, list(range(24)))
        fixes.append(np.mean([r.localizations for r in results]))
    assert fixes[0] > 1.5 * fixes[1], fixes


def test_a_priced_policy_is_calibrated_on_its_map(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """``riskrl:name=priced,c=C,calibrate=map``: its price input read off its own imagined
    curve (two inputs, 24 tasks here), the dearer price failing less."""
    from uwloc.planners import rl_policy

    monkeypatch.setenv("UWLOC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(calibration, "CALIBRATION_TASKS", 24)
    monkeypatch.setattr(rl_policy, "CALIBRATION_BUDGETS", (0.05, 0.5))
    config = make_config(map="train")
    planner = make_planner("riskrl:name=priced,c=0.2,calibrate=map,mix=0", env_config=config)
    (path,) = (tmp_path / "calibration").glob("*.json")
    curve = Curve.from_json(path.read_text())
    assert curve.tasks == 24 and curve.failure[0] < curve.failure[1]
    margin = calibration.CALIBRATION_MARGIN  # the default aim below c
    target = curve.target(0.2, margin, 0.01)
    assert planner.c_hat == pytest.approx(curve.knob_for(target))
    assert 0.05 < planner.c_hat < 0.5
    # the default is mix=0: the one input read between the grid inputs
    default = make_planner("riskrl:name=priced,c=0.2,calibrate=map", env_config=config)
    assert not isinstance(default, Mixed) and default.c_hat == planner.c_hat
    # mix=1: the two grid inputs around the target, mixed episode by episode in the share
    # that fails the target on the curve's tasks (the same curve, cached)
    mixed = make_planner("riskrl:name=priced,c=0.2,calibrate=map,mix=1", env_config=config)
    cautious, bolder, share = curve.mixture_for(target)
    assert isinstance(mixed, Mixed) and mixed.weight == share
    assert (mixed.first.c_hat, mixed.second.c_hat) == (cautious, bolder) == (0.05, 0.5)
    assert mixed.name == "riskrl:name=priced,c=0.2,calibrate=map,mix=1"
    with pytest.raises(UwlocError, match="mix must be 0 or 1"):
        make_planner("riskrl:name=priced,c=0.2,calibrate=map,mix=2", env_config=config)
    with pytest.raises(UwlocError, match="mix is the calibration's"):
        make_planner("riskrl:name=priced,c=0.2,mix=1", env_config=config)
    # tasks=K: its own curve on K tasks, cached beside the default's
    fewer = make_planner("riskrl:name=priced,c=0.2,calibrate=map,tasks=12,mix=0",
                         env_config=config)
    curves = [Curve.from_json(p.read_text()) for p in (tmp_path / "calibration").glob("*.json")]
    assert sorted(c.tasks for c in curves) == [12, 24]
    small = next(c for c in curves if c.tasks == 12)
    assert fewer.c_hat == pytest.approx(small.knob_for(small.target(0.2, margin, 0.01)))
