"""Generated maps: determinism, validity over many seeds, names, families and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from uwloc.cli import main
from uwloc.errors import UwlocError
from uwloc.seeds import TEST_MAP_SEEDS, check_not_held_out, family, split_of
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.mapgen import KINDS, generate, generate_map, route_lengths
from uwloc.sim.maps import family_members, load_map, member_index

SEEDS = range(60)


@pytest.fixture(scope="module")
def generated():
    return [generate(s) for s in SEEDS]


def test_same_seed_same_map_and_seeds_differ(generated):
    again = [generate(s) for s in SEEDS[:10]]
    for a, b in zip(generated, again, strict=False):
        assert a.map.text == b.map.text and a.kind == b.kind
    assert len({g.map.text for g in generated}) == len(generated)


def test_every_map_is_walled_and_one_body_of_water(generated):
    for g in generated:
        rock = g.map.rock
        assert g.map.shape == (60, 80)
        assert rock[0].all() and rock[-1].all() and rock[:, 0].all() and rock[:, -1].all()
        _, bodies = ndimage.label(~rock)
        assert bodies == 1, g.seed
        # no one-cell gaps: every water cell lies in a 2 x 2 block of water
        water = ~rock
        opened = ndimage.binary_opening(water, structure=np.ones((2, 2), bool))
        assert (opened == water).all(), g.seed


def test_every_map_offers_routes_longer_than_the_task_minimum(generated):
    for g in generated:
        water = ~g.map.rock
        cells = np.flatnonzero(water)
        first = cells[len(cells) // 2]
        lengths = route_lengths(water, np.array([first]))[0, cells]
        assert np.isfinite(lengths).all(), g.seed  # connected
        far = cells[int(np.argmax(lengths))]
        diameter = route_lengths(water, np.array([far]))[0, cells].max()
        assert diameter >= 60, (g.seed, diameter)


def test_mix_visits_every_kind_and_kinds_differ_in_openness(generated):
    kinds = {g.kind for g in generated}
    assert kinds == set(KINDS)
    share = {k: np.mean([g.map.water.mean() for g in generated if g.kind == k]) for k in KINDS}
    assert share["rockfield"] > share["coast"] > share["channels"]


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_at_another_size(kind):
    gmap = generate_map(3, cols=100, rows=50, kind=kind)
    assert gmap.shape == (50, 100) and gmap.name == f"gen:3-{kind}-100x50"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"seed": -1}, "non-negative"),
    ({"seed": 1, "kind": "lagoon"}, "unknown map kind 'lagoon'"),
    ({"seed": 1, "cols": 8}, "map size 8x60"),
])
def test_bad_generator_arguments(kwargs, message):
    with pytest.raises(UwlocError, match=message):
        generate(**kwargs)


def test_names_and_families():
    assert np.array_equal(load_map("gen:7").rock, generate_map(7).rock)
    assert load_map("gen:7").name == "gen:7"
    assert family_members("gen:3-5") == ("gen:3", "gen:4", "gen:5")
    assert family_members("train") == ("train",)
    for bad, message in (("gen:x", "bad generated map name"), ("gen:5-3", "below its first"),
                         ("gen:0-99999", "at most")):
        with pytest.raises(UwlocError, match=message):
            family_members(bad)
    with pytest.raises(UwlocError, match="a family of 4 maps"):
        load_map("gen:0-3")
    rng = np.random.default_rng(0)
    assert [member_index(4, s, rng) for s in range(6)] == [0, 1, 2, 3, 0, 1]


def test_seed_splits_are_disjoint_and_guarded():
    assert family("test", 10) == "gen:2000-2009"
    assert split_of("gen:5") == "train" and split_of("gen:1500") == "validation"
    assert split_of(family("test", 3)) == "test" and split_of("gen:999-1000") == "mixed"
    assert split_of("train") is None and split_of("gen:9000") == "unreserved"
    check_not_held_out(family("train", 64), "training")
    for held in (f"gen:{TEST_MAP_SEEDS.start}", "gen:1990-2010", "chesapeake"):
        with pytest.raises(UwlocError, match="never used for training"):
            check_not_held_out(held, "training")


@pytest.fixture(scope="module")
def family_env():
    return LocalizeEnv(map="gen:1-2", n_particles=20)


def test_a_family_plays_the_member_of_the_episode_seed(family_env):
    env = family_env
    for seed in (0, 1, 2, 5):
        env.reset(seed=seed)
        assert env.map.name == f"gen:{1 + seed % 2}"
        assert env.navigator.path_steps >= env.config.min_path_steps
    env.reset(seed=3)
    first = (env.start_cell, env.goal_cell)
    other = LocalizeEnv(map="gen:1-2", n_particles=20)  # paired seeds: same map, same task
    other.reset(seed=3)
    assert other.map.name == env.map.name and (other.start_cell, other.goal_cell) == first
    # members' assets are built once and kept
    assert set(env._bindings) == {"gen:1", "gen:2"}


def test_a_family_env_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(LocalizeEnv(map="gen:1-2", n_particles=20), skip_render_check=True)


def test_a_family_episode_equals_the_episode_on_its_member(family_env):
    single = LocalizeEnv(map="gen:2", n_particles=20)
    for env in (family_env, single):
        env.reset(seed=7)
    assert family_env.map.name == "gen:2"
    for _ in range(6):
        a = family_env.step(0)
        b = single.step(0)
        assert np.array_equal(a[0], b[0])
        assert np.allclose(a[4]["true_pose"], b[4]["true_pose"])
        if a[2] or a[3]:
            break


def test_maps_generate_writes_the_map_of_gen_seed(tmp_path: Path, capsys):
    out = tmp_path / "g7.txt"
    assert main(["maps", "generate", "--seed", "7", "--out", str(out)]) == 0
    assert np.array_equal(load_map(out).rock, load_map("gen:7").rock)
    assert main(["maps", "generate", "--seed", "7", "--out", str(tmp_path / "s.txt"),
                 "--size", "50x40", "--kind", "tunnels"]) == 0
    assert load_map(tmp_path / "s.txt").shape == (40, 50)
    # open water this small holds no 50-step route: refused, never a map of short tasks
    assert main(["maps", "generate", "--seed", "7", "--out", str(tmp_path / "r.txt"),
                 "--size", "30x20", "--kind", "rockfield"]) == 2
    assert "use a larger size" in capsys.readouterr().err
    assert main(["maps", "show", "gen:7"]) == 0
    assert "gen:7" in capsys.readouterr().out
    assert main(["maps", "generate", "--seed", "1", "--out", str(out), "--size", "big"]) == 2
    assert "--size must read" in capsys.readouterr().err


def test_gen_names_in_rollout_eval_record_and_plot(tmp_path: Path, capsys):
    assert main(["rollout", "--map", "gen:1-2", "--planner", "m3xl", "--episodes", "2",
                 "--particles", "20", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 2 and "predicted_failure_rate" in summary
    assert main(["eval", "--maps", "gen:1,gen:1-2", "--planners", "m3xl", "--episodes", "2",
                 "--particles", "20", "--workers", "1", "--quiet", "--no-floor",
                 "--record-episodes", "none", "--no-plots", "--out", str(tmp_path / "ev")]) == 0
    doc = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert [a["setting"] for a in doc["aggregates"]] == ["gen:1", "gen:1-2"]
    assert {e["map"] for e in doc["episodes"] if e["setting"] == "gen:1-2"} == {"gen:1", "gen:2"}
    assert [a["map"] for a in doc["aggregates"]] == ["gen:1", "gen:1-2"]
    png = tmp_path / "ep.png"
    assert main(["plot", "episode", "--map", "gen:1", "--planner", "m3xl", "--particles", "20",
                 "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    pytest.importorskip("rerun")
    rrd = tmp_path / "ep.rrd"
    assert main(["record", "--map", "gen:2", "--planner", "m3xl", "--particles", "20",
                 "--out", str(rrd)]) == 0
    assert rrd.stat().st_size > 0
