"""Episode and training recordings, read back with the installed Rerun SDK, and the PNG figure.

Every test here runs with warnings as errors: a deprecated Rerun call fails the suite.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from readback import Recording  # tests/readback.py

from uwloc.cli import main as cli
from uwloc.errors import UwlocError
from uwloc.planners.base import LOCALIZE, MOVE, make_planner
from uwloc.planners.episode import run_episode
from uwloc.record import entities as E
from uwloc.record import style
from uwloc.record.episode import record_episode
from uwloc.record.figures import plot_episode
from uwloc.record.geometry import covariance_ellipses, weighted_covariance
from uwloc.record.trace import EpisodeTrace
from uwloc.record.training import TrainingRecorder

pytestmark = pytest.mark.filterwarnings("error")


def _rerun_cli() -> str:
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    assert found, "the rerun CLI (installed with rerun-sdk) is not on this environment's PATH"
    return found


def _verify(path: Path) -> None:
    done = subprocess.run([_rerun_cli(), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


class _Lagrangian:
    """A planner exposing lambda the way RiskRL does; localizes every fourth step."""

    name = "lagrangian-stub"

    def __init__(self) -> None:
        self.lagrange_multiplier = 0.0
        self._t = 0

    def reset(self, seed: int | None = None) -> None:
        self._t = 0
        self.lagrange_multiplier = 0.5

    def act(self, obs: np.ndarray, info: dict) -> int:
        self._t += 1
        self.lagrange_multiplier += 0.25
        return LOCALIZE if self._t % 4 == 0 else MOVE


class _Exploding(_Lagrangian):
    name = "exploding"

    def act(self, obs: np.ndarray, info: dict) -> int:
        if self._t == 5:
            raise RuntimeError("planner crashed")
        return super().act(obs, info)


@pytest.fixture(scope="module")
def recorded(train_env, tmp_path_factory):
    """One full tp:0.02 episode on train, recorded, with its trace."""
    planner = make_planner("tp:0.02", env_config=train_env.config, env=train_env)
    path = tmp_path_factory.mktemp("rec") / "episode.rrd"
    trace = EpisodeTrace(planner)
    result = record_episode(train_env, planner, 0, path, trace=trace)
    return path, result, trace, Recording(path)


def test_recording_passes_rerun_verify(recorded):
    _verify(recorded[0])


def test_file_opens_on_scene_plots_and_log(recorded):
    assert recorded[3].views() == sorted([
        ("3D", E.WORLD), ("TimeSeries", E.RISK), ("TimeSeries", E.PROGRESS),
        ("TimeSeries", E.OBJECTIVE), ("TextLog", E.LOG)])


def test_every_step_entity_has_one_row_per_step(recorded):
    _, result, _, rec = recorded
    assert result.steps > 10 and result.localizations > 0  # a real episode, with surfacings
    steps = np.arange(result.steps + 1)  # state after reset, then after every action
    for entity in E.PER_STEP:
        np.testing.assert_array_equal(rec.index(entity), steps, err_msg=entity)
    for entity in (E.SCALARS["reward"], E.SCALARS["return"]):
        np.testing.assert_array_equal(rec.index(entity), steps[1:], err_msg=entity)
    assert E.SCALARS["lambda"] not in rec.entities()  # heuristics have no lambda


def test_static_scene_is_logged_once(recorded, train_env):
    _, _, trace, rec = recorded
    static = set(rec.entities(static=True))
    for entity in (E.WORLD, E.ROCKS, E.SEABED, E.SEA_SURFACE, E.BOUNDS, E.START, E.GOAL,
                   E.INITIAL_PATH, E.HULL, E.COLLISION_SPHERE):
        assert entity in static, entity
    assert not {E.ROCKS, E.SEABED, E.HULL} & set(rec.entities(static=False))
    rocks = rec.static(E.ROCKS, "Mesh3D:vertex_positions")
    expected = np.concatenate([r.mesh.vertices for r in train_env.assets.scene.rocks])
    # one batched mesh covering exactly the rocks' extent
    np.testing.assert_allclose(rocks.min(axis=0), expected.min(axis=0), atol=1e-3)
    np.testing.assert_allclose(rocks.max(axis=0), expected.max(axis=0), atol=1e-3)
    (path,) = rec.static(E.INITIAL_PATH, "LineStrips3D:strips")
    np.testing.assert_allclose(path[:, :2], trace.initial_path, atol=1e-3)


def test_read_back_values_match_the_episode(recorded):
    _, result, trace, rec = recorded
    _, translations = rec.column(E.VEHICLE, "Transform3D:translation")
    np.testing.assert_allclose(np.concatenate(translations), trace.poses[:, :3], atol=1e-3)
    _, p_hat = rec.scalars(E.SCALARS["p_hat"])
    np.testing.assert_allclose(p_hat, trace.series("p_hat"))
    _, locs = rec.scalars(E.SCALARS["localizations"])
    assert locs[-1] == result.localizations
    _, ret = rec.scalars(E.SCALARS["return"])
    assert ret[-1] == pytest.approx(result.episode_return)
    _, particles = rec.column(E.PARTICLES, "Points3D:positions")
    assert all(len(p) == 100 for p in particles)
    _, classes = rec.column(E.PARTICLES, "Points3D:class_ids")
    for row, collided, weights in zip(classes, trace.collided, trace.weights, strict=True):
        np.testing.assert_array_equal(row == style.COLLIDED_CLASS, collided)
        assert row[np.argmax(weights)] == style.WEIGHT_LEVELS - 1  # the heaviest is brightest
    assert any(c.any() for c in trace.collided)  # the marking was exercised
    # surfacing: a strip only on LOCALIZE steps; all fixes so far on the surface
    index, strips = rec.column(E.SURFACING, "LineStrips3D:strips")
    with_strip = index[[len(s) > 0 for s in strips]]
    np.testing.assert_array_equal(with_strip, trace.fix_steps)
    _, fixes = rec.column(E.FIXES, "Points3D:positions")
    assert len(fixes[-1]) == result.localizations and np.all(fixes[-1][:, 2] == 0)
    logged, lines = rec.column(E.LOG, "TextLog:text")  # start, each surfacing, the end
    np.testing.assert_array_equal(logged, [0, *trace.fix_steps, result.steps])
    assert sum("surfaced" in line[0] for line in lines) == result.localizations
    sim_time = rec.index(E.VEHICLE, E.SIM_TIME)
    np.testing.assert_allclose(sim_time, trace.sim_time, atol=1e-6)
    props = rec.properties("episode")
    assert props["planner"] == "tp:0.02" and props["seed"] == 0
    assert props["outcome"] == trace.outcome and rec.application_id == E.EPISODE_APP


def test_recording_does_not_change_the_episode(train_env, tmp_path):
    planner = make_planner("m3xl", env_config=train_env.config, env=train_env)
    plain: list[np.ndarray] = []
    unrecorded = run_episode(train_env, planner, 7,
                             on_step=lambda t, o, a, r, info: plain.append(info["true_pose"]))
    trace = EpisodeTrace(planner)
    recorded = record_episode(train_env, planner, 7, tmp_path / "a.rrd", trace=trace)
    np.testing.assert_array_equal(trace.poses[1:], np.array(plain))
    assert (recorded.steps, recorded.localizations, recorded.episode_return, recorded.failure) \
        == (unrecorded.steps, unrecorded.localizations, unrecorded.episode_return,
            unrecorded.failure)


def test_an_episode_without_surfacing_records_empty_markers(tmp_path):
    from uwloc.sim.env import LocalizeEnv

    env = LocalizeEnv(map="train", max_steps=8)
    path = tmp_path / "never.rrd"
    result = record_episode(env, make_planner("never", env_config=env.config, env=env), 1, path)
    assert result.timeout and result.localizations == 0
    _verify(path)
    rec = Recording(path)
    _, fixes = rec.column(E.FIXES, "Points3D:positions")
    assert [len(f) for f in fixes] == [0] * 9
    _, lines = rec.column(E.LOG, "TextLog:text")
    assert len(lines) == 2 and lines[-1][0].startswith("timeout")
    _, labels = rec.column(E.OUTCOME, "Points3D:labels")
    assert labels == [["timeout"]]


def test_each_file_has_its_own_recording_id(train_env, tmp_path):
    planner = make_planner("m3xl", env_config=train_env.config, env=train_env)
    paths = [tmp_path / "first.rrd", tmp_path / "second.rrd"]
    for path in paths:
        record_episode(train_env, planner, 1, path)
    assert Recording(paths[0]).recording_id != Recording(paths[1]).recording_id


def test_many_files_leave_no_threads_or_streams_behind(train_env, tmp_path):
    """rerun-sdk keeps disconnected streams alive (rerun issue #2116); ours are freed."""
    def threads() -> int:  # the OS's count: Rerun's Rust threads are not Python's
        return len(list(Path("/proc/self/task").iterdir()))

    planner = make_planner("m3xl", env_config=train_env.config, env=train_env)
    record_episode(train_env, planner, 0, tmp_path / "warm.rrd")
    before = threads()
    for seed in range(6):
        record_episode(train_env, planner, seed, tmp_path / f"e{seed}.rrd")
    assert threads() <= before
    assert len(Recording(tmp_path / "e5.rrd").views()) == 5  # the blueprint is still written


def test_lambda_is_recorded_when_the_planner_has_one(train_env, tmp_path):
    planner = _Lagrangian()
    path = tmp_path / "lambda.rrd"
    result = record_episode(train_env, planner, 3, path)
    steps, lam = Recording(path).scalars(E.SCALARS["lambda"])
    np.testing.assert_array_equal(steps, np.arange(result.steps + 1))
    assert lam[0] == 0.5 and lam[-1] == pytest.approx(0.5 + 0.25 * result.steps)


def test_a_crashing_episode_still_leaves_a_readable_file(train_env, tmp_path):
    path = tmp_path / "crash.rrd"
    with pytest.raises(RuntimeError, match="planner crashed"):
        record_episode(train_env, _Exploding(), 0, path)
    _verify(path)
    np.testing.assert_array_equal(Recording(path).index(E.VEHICLE), np.arange(6))


def test_training_recorder_files_every_numeric_metric(tmp_path, train_env):
    path = tmp_path / "runs" / "train.rrd"
    episode_file = tmp_path / "episode.rrd"
    with TrainingRecorder(path, window=4) as rec:
        for ep in range(1, 11):
            rec.log_episode(ep, {"return": -float(ep), "success": ep % 2 == 0,
                                 "localizations": np.int64(ep), "note": "text", "vec": [1, 2]})
            if ep == 5:  # a second recording open at the same time stays separate
                planner = make_planner("m3xl", env_config=train_env.config, env=train_env)
                record_episode(train_env, planner, 0, episode_file)
            if ep % 2 == 0:
                rec.log_update(ep // 2, {"loss/actor": 1.0 / ep, "lambda": np.float32(0.1 * ep),
                                         "temperature": np.array(0.2)})
    rec.close()  # closing twice is harmless
    with pytest.raises(UwlocError, match="closed"):
        rec.log_episode(11, {"return": 0.0})
    _verify(path)
    back = Recording(path)
    assert back.application_id == E.TRAINING_APP
    assert back.views() == [("TimeSeries", E.EPISODE), ("TimeSeries", E.UPDATE)]
    assert set(back.entities(static=False)) == {
        "episode/return", "episode/success", "episode/localizations", "episode/success_rate",
        "update/loss/actor", "update/lambda", "update/temperature"}
    episodes, rate = back.scalars("episode/success_rate", timeline=E.EPISODE)
    np.testing.assert_array_equal(episodes, np.arange(1, 11))
    # window of 4 over success = 0, 1, 0, 1, ...
    np.testing.assert_allclose(rate, [0, 0.5, 1 / 3, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    updates, lam = back.scalars("update/lambda", timeline=E.UPDATE)
    np.testing.assert_array_equal(updates, np.arange(1, 6))
    np.testing.assert_allclose(lam, 0.2 * np.arange(1, 6), rtol=1e-6)
    # updates also sit on the episode timeline, at the episode they followed
    at_episode, _ = back.scalars("update/loss/actor", timeline=E.EPISODE)
    np.testing.assert_array_equal(at_episode, [2, 4, 6, 8, 10])
    assert not any(e.startswith("world") for e in back.entities())
    assert not any(e.startswith("episode") for e in Recording(episode_file).entities())


def test_direct_columns_equal_the_sdk_columns():
    import rerun as rr

    from uwloc.record import columns as C

    rng = np.random.default_rng(1)
    points, lengths = rng.random((7, 3)), np.array([3, 0, 4])
    ids = rng.integers(0, 257, 7).astype(np.uint16)
    strips = [rng.random((k, 3)) for k in (2, 5)]
    pairs = [
        (C.POINTS(lengths, positions=points, class_ids=ids),
         rr.Points3D.columns(positions=points, class_ids=ids).partition(lengths)),
        (C.STRIPS(strips=(np.concatenate(strips), [2, 5])),
         rr.LineStrips3D.columns(strips=strips)),
        (C.SCALARS(scalars=points[:, 0]), rr.Scalars.columns(scalars=points[:, 0])),
        (C.TEXT_LOG(text=["a", "b"], level=["INFO", "WARN"]),
         rr.TextLog.columns(text=["a", "b"], level=["INFO", "WARN"])),
    ]
    for ours, sdk in pairs:
        for a, b in zip(ours, sdk, strict=True):
            assert a.component_descriptor() == b.component_descriptor()
            assert a.as_arrow_array().equals(b.as_arrow_array())


def test_weighted_covariance_and_its_ellipse():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(3, 50, 2)) * [3.0, 0.5]
    weights = rng.random((3, 50))
    weights[2] = 0.0  # no mass: plain average, no NaN
    means, covs = weighted_covariance(points, weights)
    for k in range(2):
        expected = np.cov(points[k].T, aweights=weights[k], bias=True)
        np.testing.assert_allclose(covs[k], expected)
    np.testing.assert_allclose(means[2], points[2].mean(axis=0))
    rings = covariance_ellipses(means, covs, z=-5.0, sigma=2.0)
    d = rings[0, :, :2] - means[0]
    mahalanobis = np.einsum("ni,ij,nj->n", d, np.linalg.inv(covs[0]), d)
    np.testing.assert_allclose(mahalanobis, 4.0)  # every ring point on the 2-sigma contour
    assert np.all(rings[..., 2] == -5.0)


def test_plot_episode_draws_the_paths(train_env, tmp_path):
    from PIL import Image

    planner = make_planner("tp:0.02", env_config=train_env.config, env=train_env)
    path = tmp_path / "fig" / "episode.png"
    plot_episode(train_env, planner, 0, path)
    pixels = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert pixels.shape[1] > pixels.shape[0] > 400  # the train map is wider than tall

    def share(rgb: tuple[int, int, int]) -> float:
        return float((np.abs(pixels - rgb).sum(axis=2) < 40).mean())

    assert share(style.TRUE_PATH) > 1e-3  # the blue true path
    assert share(style.ESTIMATE) > 1e-3  # the red estimate and fixes
    assert share(style.WATER) > 0.1


def test_cli_record_and_plot(tmp_path, capsys):
    out = tmp_path / "ep.rrd"
    png = tmp_path / "ep.png"
    assert cli(["record", "--planner", "m3xl", "--map", "train", "--seed", "2",
                "--max-steps", "12", "--out", str(out), "--png", str(png)]) == 0
    assert out.exists() and png.exists()
    assert Recording(out).rows(E.VEHICLE) == 13
    assert cli(["plot", "episode", "--planner", "m3xl", "--seed", "2", "--max-steps", "12",
                "--out", str(tmp_path / "p.png")]) == 0
    assert cli(["record", "--planner", "m3xl", "--out", str(tmp_path / "ep.txt")]) == 2
    assert "must end in .rrd" in capsys.readouterr().err
    assert cli(["plot", "episode", "--planner", "m3xl", "--out", str(tmp_path)]) == 2
