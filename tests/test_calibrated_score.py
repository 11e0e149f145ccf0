"""The calibrated score of priced policies, and a population ranked by it."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from uwloc.cli import main
from uwloc.errors import UwlocError
from uwloc.planners.calibrated_score import calibrated_score, score_curves
from uwloc.planners.calibration import Curve
from uwloc.planners.rl_policy import shipped_policy_path
from uwloc.rl.checkpoint import load_policy
from uwloc.rl.population import CALIBRATED, calibrated_record, choose_member, member

MAP = str(Path(__file__).parent / "data" / "rl_short.txt")


def curve(failure: list[float], locs: list[float]) -> Curve:
    n = len(failure)
    return Curve(np.linspace(0.0, 1.0, n), np.array(failure), np.array(locs), np.zeros(n), 200)


THRESHOLD = curve([0.05, 0.1, 0.2, 0.4], [40.0, 20.0, 10.0, 5.0])


def test_a_curve_that_stops_short_of_tight_budgets_ranks_below_one_that_reaches_them() -> None:
    # reaches every target (floor 0.05 + over 0.01 ... 0.37) at 10 % more fixes than the
    # threshold where both curves are linear between the same points
    wide = score_curves([("m", curve([0.05, 0.1, 0.2, 0.4], [44.0, 22.0, 11.0, 5.5]),
                          THRESHOLD)])
    assert wide.unreached == 0
    assert wide.ratio == pytest.approx(1.1)
    # fewer fixes wherever it reaches, but its dearest price fails 0.25: c 0.1 and 0.2
    # (targets 0.07 and 0.17) are out of reach, c 0.3 (0.27) is within the tolerance
    short = score_curves([("m", curve([0.25, 0.3, 0.4, 0.5], [9.0, 7.0, 4.0, 3.0]), THRESHOLD)])
    assert short.unreached == 2
    assert [c.reached for c in short.cells] == [False, False, True, True]
    assert short.ratio < 1.0
    assert min([short, wide], key=lambda s: s.key()) is wide
    # each is read where its own curve stops: c 0.4 aims at 0.37, a curve topping out at 0.3
    # is read at its least cautious knob
    top = score_curves([("m", curve([0.05, 0.1, 0.2, 0.3], [44.0, 22.0, 11.0, 8.0]),
                         THRESHOLD)], budgets=(0.4,))
    assert top.cells[0].policy_localizations == pytest.approx(8.0)
    assert top.cells[0].threshold_localizations == pytest.approx(5.0 + 5.0 * 0.03 / 0.2)
    with pytest.raises(UwlocError, match="at least one map"):
        score_curves([])


def test_the_calibrated_score_plays_the_policys_curves_and_refuses_budget_policies() -> None:
    score = calibrated_score(shipped_policy_path("riskrl", "priced"), [MAP], tasks=3)
    assert [c.c for c in score.cells] == [0.1, 0.2, 0.3, 0.4]
    assert all(c.map == MAP and c.threshold_localizations >= 0 for c in score.cells)
    assert score.summary()["cells"] == 4
    with pytest.raises(UwlocError, match="trained at prices"):
        calibrated_score(shipped_policy_path("riskrl", "train"), [MAP], tasks=3)


def test_a_population_of_priced_members_ranks_by_calibrated_score(tmp_path: Path) -> None:
    """Where every member has a calibrated score it decides, whatever the members' own rule
    says; a score of another policy file (a resumed run) is ignored."""
    members = []
    for seed, (unreached, ratio) in enumerate([(0, 1.2), (0, 1.05), (3, 0.9)]):
        run = tmp_path / f"seed{seed}"
        run.mkdir()
        shutil.copy(shipped_policy_path("riskrl", "priced"), run / "best.pt")
        (run / "best.pt").write_bytes((run / "best.pt").read_bytes())
        record = calibrated_record(run / "best.pt", {"cells": 32, "unreached": unreached,
                                                     "ratio": ratio})
        (run / CALIBRATED).write_text(json.dumps(record))
        members.append(member(seed, run))
    assert choose_member(members).seed == 1
    stale = json.loads((tmp_path / "seed1" / CALIBRATED).read_text())
    (tmp_path / "seed1" / CALIBRATED).write_text(json.dumps({**stale, "policy": "0" * 16}))
    assert member(1, tmp_path / "seed1").calibrated is None


def test_a_priced_run_chooses_by_calibrated_score_and_records_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A priced run's final choice is the point (member, threshold) with the best calibrated
    score (``calibrated.csv``), ``best.pt`` is it, ``calibrated.json`` records its score; a
    finished run resumed keeps its record without scoring again."""
    out = tmp_path / "run"
    args = ["train", "--algo", "riskrl", "--map", MAP, "--steps", "60", "--out", str(out),
            "--quiet", "--set", "net.lstm_hidden=16", "--set", "net.actor_layers=[32]",
            "--set", "features.budget=true", "--set", "constraint.c_range=[0.05,0.5]",
            "--set", "constraint.prices=[100,1]", "--set", "constraint.cost=failure",
            "--set", f"selection.maps=[\"{MAP}\"]", "--set", "train.eval_every_steps=20",
            "--set", "selection.final_episodes=4", "--set", "selection.confirm_episodes=4",
            "--set", "selection.final_thresholds=[0.45,0.5]",
            "--set", "selection.calibrated_tasks=2"]
    assert main(args) == 0
    with (out / "calibrated.csv").open() as f:
        points = list(csv.DictReader(f))
    assert len(points) >= 2 and {p["threshold"] for p in points} == {"0.45", "0.5"}
    (chosen,) = [p for p in points if p["chosen"] == "True"]
    assert min((int(p["unreached"]), float(p["ratio"])) for p in points) == (
        int(chosen["unreached"]), float(chosen["ratio"]))
    _, _, meta = load_policy(out / "best.pt")
    assert meta["threshold"] == float(chosen["threshold"])
    assert meta["eval"]["eval"] == int(chosen["eval"])
    assert "calibrated score" in meta["selection"]
    record = json.loads((out / CALIBRATED).read_text())
    assert record["cells"] == 4 and record["maps"] == [MAP]
    assert record["unreached"] == int(chosen["unreached"])
    assert member(0, out).calibrated == record
    assert not list(out.glob(".calibrated*"))  # the scratch policies are gone

    def no_scoring(*a: object, **k: object) -> None:
        raise AssertionError("scored again")

    monkeypatch.setattr("uwloc.planners.calibrated_score.calibrated_score", no_scoring)
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert json.loads((out / CALIBRATED).read_text()) == record
