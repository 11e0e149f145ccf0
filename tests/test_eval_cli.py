"""``uwloc eval`` end to end: output files, and bad input as a clear message with exit 2."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from uwloc.cli import main

SMALL = ["eval", "--maps", "train", "--episodes", "3", "--workers", "1", "--quiet",
         "--particles", "50"]


def test_eval_writes_table_results_and_plots(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main([*SMALL, "--planners", "m2xl,tp:0.05", "--out", str(out),
                 "--record-episodes", "none"]) == 0
    printed = capsys.readouterr().out
    assert "| train" in printed and "tp:0.05" in printed and str(out) in printed
    for name in ("episodes.jsonl", "plan.json", "results.json", "episodes.csv", "aggregates.csv",
                 "results.md", "localizations.png", "success.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "results.json").read_text())
    # the map's floor (static:1 on the same seeds) comes with every run unless --no-floor
    assert [a["spec"] for a in doc["aggregates"]] == ["m2xl", "tp:0.05", "static:1"]
    assert len(doc["episodes"]) == 9
    assert (out / "localizations.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "message"), [
    (["--planners", "warp_drive"], "unknown planner 'warp_drive'"),
    (["--planners", "runs/missing/best.pt"], "runs/missing/best.pt"),
    (["--planners", "tp:lots"], "tp:THRESHOLD"),
    (["--planners", "m2xl", "--maps", "atlantis"], "unknown map 'atlantis'"),
    (["--planners", "m2xl", "--episodes", "0"], "--episodes must be at least 1"),
    (["--planners", "m2xl", "--record-episodes", "7"], "outside 0..2"),
    (["--planners", "m2xl", "--address", "auto"], "--backend ray"),
])
def test_bad_input_is_a_clear_error_with_exit_2(args: list[str], message: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SMALL, "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_resume_needs_the_folder_to_complete(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SMALL, "--planners", "m2xl", "--resume"]) == 2
    assert "--resume needs the --out" in capsys.readouterr().err


def test_existing_results_are_not_overwritten_silently(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    args = [*SMALL, "--planners", "never", "--out", str(tmp_path), "--record-episodes", "none"]
    assert main(args) == 0
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    assert "0 episodes run" in capsys.readouterr().out
    assert main([*args, "--overwrite"]) == 0


def test_ray_backend_without_ray_says_how_to_install_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
        ) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    assert main([*SMALL, "--planners", "never", "--backend", "ray",
                 "--out", str(tmp_path)]) == 2
    assert "pip install 'uwloc[ray]'" in capsys.readouterr().err
