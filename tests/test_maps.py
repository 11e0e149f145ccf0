"""Map files: parsing, round trips, and errors that name the file, line and column."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.sim.maps import available_maps, format_map, load_map, parse_map

GOOD = """; name = tiny
; cell_size = 5
WWWWWW
W.S..W
W....W
W..G.W
WWWWWW
"""


def test_shipped_maps_load_by_name():
    assert {"train", "chesapeake", "st_thomas"} <= set(available_maps())
    train = load_map("train")
    assert train.start is not None and train.goal is not None
    for name in ("chesapeake", "st_thomas"):
        gmap = load_map(name)
        assert gmap.shape == (60, 80)
        assert gmap.start is None and gmap.goal is None  # drawn per episode


def test_parse_header_and_coordinates():
    gmap = parse_map(GOOD, source="tiny.txt")
    assert gmap.name == "tiny" and gmap.cell_size == 5.0
    assert gmap.start == (1, 2) and gmap.goal == (3, 3)
    # row 0 is north: cell (4, 0) is the south-west corner cell
    assert np.allclose(gmap.cell_center((4, 0)), [2.5, 2.5])
    assert tuple(gmap.cell_of(gmap.cell_center((1, 2)))) == (1, 2)


def test_format_round_trip(tmp_path):
    gmap = parse_map(GOOD, source="tiny.txt")
    again = parse_map(format_map(gmap), source="again.txt")
    assert np.array_equal(again.rock, gmap.rock)
    assert (again.start, again.goal, again.cell_size) == (gmap.start, gmap.goal, gmap.cell_size)
    path = tmp_path / "mine.txt"
    path.write_text(format_map(gmap))
    assert load_map(path).name == "tiny"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("###\n#.\n###\n", "x.txt:2: ragged row: 2 columns, expected 3"),
        ("###\n#.x\n###\n", "x.txt:2:3: unknown character 'x'"),
        ("###\n###\n", "x.txt: the map has no open water"),
        ("; cell_size = big\n#.#\n", "x.txt:1: header 'cell_size' needs a float"),
        ("; colour = red\n#.#\n", "x.txt:1: unknown header key 'colour'"),
        ("#S#S#\n", "x.txt:1:4: a second 'S' cell"),
        ("#S#G#\n", "x.txt:1:4: the goal is unreachable from the start at x.txt:1:2"),
        ("", "x.txt: the map has no grid rows"),
    ],
)
def test_bad_maps_name_file_line_and_column(text, fragment):
    with pytest.raises(UwlocError) as err:
        parse_map(text, source="x.txt")
    assert fragment in str(err.value)


def test_start_or_goal_in_rock_is_refused():
    gmap = parse_map(GOOD, source="tiny.txt")
    with pytest.raises(UwlocError, match="the start is in rock"):
        gmap.with_task((0, 0), (3, 3))
    with pytest.raises(UwlocError, match="the goal is in rock"):
        gmap.with_task((1, 1), (9, 9))


def test_unknown_map_name_lists_the_shipped_ones():
    with pytest.raises(UwlocError, match=r"unknown map 'atlantis'.*train"):
        load_map("atlantis")
    with pytest.raises(UwlocError, match="map file not found"):
        load_map("no/such/map.txt")


def test_a_binary_file_is_one_clear_error(tmp_path, capsys):
    from uwloc.cli import main

    path = tmp_path / "bin.txt"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(UwlocError, match=r"bin\.txt: not a map text file"):
        load_map(path)
    for argv in (["rollout", "--map", str(path), "--episodes", "1"],
                 ["eval", "--maps", f"train,{path}", "--planners", "m3xl", "--episodes", "1",
                  "--out", str(tmp_path / "ev")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "not a map text file" in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1


def test_a_start_without_goal_still_gets_the_minimum_route(tmp_path):
    from uwloc.sim.env import LocalizeEnv

    rows = ["W" * 40] + ["W" + "." * 38 + "W" for _ in range(10)] + ["W" * 40]
    rows[5] = "W" + "S" + "." * 37 + "W"
    path = tmp_path / "s_only.txt"
    path.write_text("\n".join(rows) + "\n")
    env = LocalizeEnv(map=str(path), n_particles=20, min_path_steps=30)
    for seed in range(12):
        env.reset(seed=seed)
        assert env.start_cell == (5, 1)
        route = env.assets.planner.route_to(env.goal_cell)
        assert route.steps[env.start_cell] >= 30, (seed, env.goal_cell)
    # a minimum the map cannot offer from its S cell is refused, never a short task
    short = LocalizeEnv(map=str(path), n_particles=20, min_path_steps=60)
    with pytest.raises(UwlocError, match="from the map's S cell"):
        short.reset(seed=0)
