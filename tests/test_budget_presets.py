"""``uwloc train --preset``: the paper's protocol and the budget-aware learner; the mask set
from the env's fixes; the test maps refused by the command."""

from __future__ import annotations

from pathlib import Path

import pytest

from uwloc.cli import build_parser, main
from uwloc.commands.train import build_config, exact_fixes


def config_for(*argv: str, out: Path) -> object:
    return build_config(build_parser().parse_args(["train", "--out", str(out), *argv]))


def test_the_paper_preset(tmp_path: Path) -> None:
    cfg = config_for("--preset", "paper", out=tmp_path)
    f = cfg.features  # type: ignore[attr-defined]
    assert (f.history, f.d_periods, f.budget, f.dim) == (False, (), False, 2)
    assert cfg.env["map"] == "train" and cfg.constraint.c_range is None  # type: ignore[attr-defined]
    assert cfg.train.maps == () and not cfg.sac.mask_repeat_localize  # type: ignore[attr-defined]
    assert cfg.constraint.c_hat == 0.4  # type: ignore[attr-defined]
    with pytest.raises(Exception, match="map train only"):
        config_for("--preset", "paper", "--map", "gen:5", out=tmp_path)


def test_the_budget_preset_and_its_baserl_part(tmp_path: Path) -> None:
    cfg = config_for("--preset", "budget", out=tmp_path)
    assert cfg.features.budget and cfg.features.d_periods == ()  # type: ignore[attr-defined]
    assert cfg.constraint.c_range == (0.05, 0.5)  # type: ignore[attr-defined]
    assert cfg.constraint.dual_signal == "ledger"  # type: ignore[attr-defined]
    assert cfg.constraint.cost == "overspend"  # type: ignore[attr-defined]
    assert cfg.selection.budgets == (0.1, 0.2, 0.3, 0.4)  # type: ignore[attr-defined]
    assert cfg.train.max_episode_steps == 1000  # type: ignore[attr-defined]
    assert cfg.sac.mask_repeat_localize  # type: ignore[attr-defined]
    base = config_for("--algo", "baserl", "--preset", "budget", out=tmp_path)
    assert not base.features.budget and base.sac.mask_repeat_localize  # type: ignore[attr-defined]
    assert base.features.d_periods == ()  # type: ignore[attr-defined]


def test_the_mask_follows_the_fixes(tmp_path: Path) -> None:
    assert exact_fixes({}) and exact_fixes({"world_fix": {"kind": "exact"}})
    assert not exact_fixes({"world_fix": "pattern"})
    assert not exact_fixes({"filter_fix": {"kind": "gaussian"}})
    cfg = config_for("--env", "world_fix.kind=pattern", out=tmp_path)
    assert not cfg.sac.mask_repeat_localize  # type: ignore[attr-defined]
    forced = config_for("--set", "sac.mask_repeat_localize=false", out=tmp_path)
    assert not forced.sac.mask_repeat_localize  # type: ignore[attr-defined]


@pytest.mark.parametrize("argv", [["--map", "chesapeake"],
                                  ["--set", 'train.maps=["train","st_thomas"]'],
                                  ["--set", 'selection.maps=["gen:2000-2015"]']])
def test_the_command_refuses_test_maps(argv: list[str], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--out", str(tmp_path / "run"), "--steps", "10", "--quiet",
                 *argv]) == 2
    err = capsys.readouterr().err
    assert "test map" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "config.json").exists()
