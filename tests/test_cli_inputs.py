"""Bad input a new user can give: one line on stderr, exit status 2, and nothing half-done.

Seeds below zero and outputs that cannot be written are refused before any episode, training
step or image decode runs (issue 14).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from uwloc.cli import main

EVAL = ["eval", "--planners", "m3xl", "--maps", "train", "--episodes", "1", "--workers", "1",
        "--quiet", "--no-plots", "--record-episodes", "none"]


def one_error_line(capsys: pytest.CaptureFixture[str], *words: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert all(w in lines[0] for w in words), lines[0]
    return lines[0]


@pytest.mark.parametrize("argv", [
    ["rollout", "--planner", "m3xl", "--episodes", "1"],
    ["record", "--planner", "m3xl"],
    ["plot", "episode", "--planner", "m3xl"],
])
def test_a_negative_seed_is_one_line(argv: list[str], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = ["--out", str(tmp_path / ("x.png" if "plot" in argv else "x.rrd"))]
    assert main([*argv, *(out if argv[0] != "rollout" else []), "--seed", "-1"]) == 2
    one_error_line(capsys, "--seed", "-1")
    assert not list(tmp_path.iterdir())


def test_eval_with_a_negative_seed_leaves_nothing_behind(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main([*EVAL, "--seed", "-1", "--out", str(out)]) == 2
    one_error_line(capsys, "--seed")
    assert not out.exists()


def _image(path: Path) -> Path:
    from PIL import Image

    img = np.full((40, 60, 3), (205, 247, 222), dtype=np.uint8)
    img[10:30] = (133, 213, 235)
    Image.fromarray(img).save(path)
    return path


def _commands(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    """Each command that writes, and the name of its output under the folder given."""
    image = _image(tmp_path / "chart.png")
    return {
        "eval": ([*EVAL], "run"),
        "record": (["record", "--planner", "m3xl"], "episode.rrd"),
        "plot": (["plot", "episode", "--planner", "m3xl"], "episode.png"),
        "train": (["train", "--steps", "100", "--quiet"], "run"),
        "maps import": (["maps", "import", str(image), "--cols", "12"], "map.txt"),
    }


COMMANDS = ("eval", "record", "plot", "train", "maps import")


@pytest.mark.parametrize("command", COMMANDS)
def test_an_output_under_a_regular_file_is_one_line(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv, name = _commands(tmp_path)[command]
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    target = blocker / "sub" / name
    assert main([*argv, "--out", str(target)]) == 2
    one_error_line(capsys, "--out", "a_file")
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc")
def test_an_output_on_a_read_only_file_system_is_one_line(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # /proc refuses new files even to root, unlike a chmod-ed folder
    argv, name = _commands(tmp_path)[command]
    assert main([*argv, "--out", f"/proc/uwloc-test/{name}"]) == 2
    one_error_line(capsys, "--out", "cannot write")


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_an_output_in_a_read_only_folder_is_one_line(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv, name = _commands(tmp_path)[command]
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert main([*argv, "--out", str(locked / name)]) == 2
        one_error_line(capsys, "--out", "cannot write")
    finally:
        locked.chmod(0o755)
