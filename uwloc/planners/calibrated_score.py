"""How well a priced policy serves calibrated use: a score on its imagined curves.

A policy trained at prices of failure (``--preset priced``) is used calibrated
(``riskrl:name=...,c=C,calibrate=map``): on each map its price input is set where its imagined
failure meets the budget (:mod:`uwloc.planners.calibration`). Training's own selection ranks it
at its training prices instead (the Lagrangian), and over eight priced runs that ranking came
out nearly the reverse of the runs' validation (``BENCHMARKS.md``, issue 16). What calibrated use
asks of a policy is read off the same imagined curves the calibration plays, per map and
budget c, at the calibration's target ``max(c - margin, floor + over)`` (``floor``: the
threshold planner's most cautious failure on that map, the same for every policy scored;
``margin``: :data:`SCORE_MARGIN`, the one the score was measured with):

- **reach**: does the policy's curve get down to the target (within ``tolerance``, the
  calibration's own sampling error)? A dearest price that no longer buys the low failures
  leaves tight budgets unkept, whatever the rest of the curve does;
- **cost**: the localizations its curve spends at the target, against the threshold planner's
  on the same private tasks (each read where its own curve stops, if it tops out below).

Candidates rank by unreached cells first, then by the geometric mean of that ratio. No judged
episode is played: the curves are the robot's own (private task seeds, its filter's noise) and
cached, so scoring a policy on the maps a calibration will play anyway costs nothing twice.

:class:`CalibratedChoice` makes a priced run's final choice by this score, among the points
its final selection scored (each pool member at each decision threshold): the decision
threshold the Lagrangian prefers (0.5) cost some runs the reach that 0.45 keeps.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.config import to_dict
from uwloc.errors import UwlocError
from uwloc.planners import calibration
from uwloc.planners.calibration import Curve
from uwloc.progress import progress as progress_bar
from uwloc.rl import checkpoint
from uwloc.rl.config import RunConfig
from uwloc.rl.selection import Candidate, write_rows

BUDGETS = (0.1, 0.2, 0.3, 0.4)  # issue 16's budgets
# about the standard error of a failure rate over 200 tasks at 0.1; kept at 100 tasks (s.e.
# 0.03), where it errs towards reach: the points it then calls unreached are the 0.5 decision
# thresholds that lost reach on other maps too (BENCHMARKS.md, issue 16)
REACH_TOLERANCE = 0.02
SKIP = 0.002  # the shipped calibrated spec's skip (riskrl:...,calibrate=map,skip=0.002)
# where the score reads the curves below c: the calibration's margin when this score was
# measured and chosen with (0.03), kept apart from the planners' own aim (which moved since)
SCORE_MARGIN = 0.03
SCORE_OVER = 0.01  # likewise the aim above an infeasible cell's floor it was measured with


@dataclass(frozen=True)
class ScoredCell:
    """One map and budget: the target, and what each curve spends there."""

    map: str
    c: float
    target: float
    policy_floor: float  # the least failure the policy's curve reaches
    reached: bool
    policy_localizations: float
    threshold_localizations: float


@dataclass(frozen=True)
class CalibratedScore:
    """A policy's cells; :meth:`key` orders candidates (smaller is better)."""

    cells: tuple[ScoredCell, ...]

    @property
    def unreached(self) -> int:
        return sum(not cell.reached for cell in self.cells)

    @property
    def ratio(self) -> float:
        """Geometric mean, over the reached cells where the threshold takes at least one
        fix, of the policy's localizations over the threshold's (1.0: none such)."""
        logs = [math.log(max(cell.policy_localizations, 1e-9) / cell.threshold_localizations)
                for cell in self.cells if cell.reached and cell.threshold_localizations >= 1.0]
        return math.exp(float(np.mean(logs))) if logs else 1.0

    def key(self) -> tuple[int, float]:
        return self.unreached, self.ratio

    def summary(self) -> dict[str, Any]:
        return {"cells": len(self.cells), "unreached": self.unreached, "ratio": self.ratio,
                "maps": sorted({cell.map for cell in self.cells})}


def _read(curve: Curve, failure: float) -> float:
    """The curve's localizations at ``failure``, clipped into the failures it reaches."""
    rising = curve.rising()
    at = curve.localizations_at(float(np.clip(failure, rising[0], rising[-1])))
    assert at is not None
    return at


def score_curves(curves: Sequence[tuple[str, Curve, Curve]],
                 budgets: Sequence[float] = BUDGETS,
                 margin: float = SCORE_MARGIN,
                 over: float = SCORE_OVER,
                 tolerance: float = REACH_TOLERANCE) -> CalibratedScore:
    """The score of a policy from ``(map, policy curve, threshold curve)`` per map."""
    if not curves or not budgets:
        raise UwlocError("a calibrated score needs at least one map and one budget")
    cells = []
    for name, policy, threshold in curves:
        for c in budgets:
            target = threshold.target(c, margin, over)
            floor = policy.floor  # the running maximum starts there
            cells.append(ScoredCell(name, float(c), target, floor, floor <= target + tolerance,
                                    _read(policy, target), _read(threshold, target)))
    return CalibratedScore(tuple(cells))


def calibrated_score(policy: Path, maps: Sequence[str], env: dict[str, Any] | None = None,
                     budgets: Sequence[float] = BUDGETS, skip: float | None = SKIP,
                     tasks: int | None = None) -> CalibratedScore:
    """The score of the priced policy in ``policy`` on ``maps`` (env overrides ``env``):
    its curve (with ``skip``) and the threshold planner's on ``tasks`` private tasks (None:
    the calibration's default), played or read from the cache."""
    from uwloc.planners.rl_policy import policy_curve
    from uwloc.rl.checkpoint import load_policy
    from uwloc.sim.env import make_config

    _, config, _ = load_policy(policy)
    if config.constraint.prices is None or not config.features.budget:
        raise UwlocError(f"{policy}: the calibrated score is for policies trained at prices "
                         "(--preset priced), whose input calibrate=map sets")
    tasks = calibration.CALIBRATION_TASKS if tasks is None else tasks
    curves = []
    for name in maps:
        env_config = make_config({**(env or {}), "map": name})
        curves.append((name, policy_curve(policy, str(policy), "", skip, None, env_config, tasks),
                       calibration.threshold_curve(env_config, tasks)))
    return score_curves(curves, budgets)


def calibrated_maps(config: RunConfig) -> list[str]:
    """The maps a priced run's calibrated score plays: its first
    ``selection.calibrated_maps`` selection maps (families expanded; no selection maps: the
    env's map, which the selection then plays)."""
    from uwloc.sim.maps import family_members

    sel = config.selection
    refs = sel.maps or (str(config.env.get("map", "train")),)
    return [m for ref in refs for m in family_members(ref)][:sel.calibrated_maps]


class CalibratedChoice:
    """A priced run's final choice (:class:`uwloc.rl.selection.FinalChoice`): the point with
    the best calibrated score on ``calibrated_maps(config)``, each point written to a scratch
    policy file in ``run_dir`` and scored; every point's score goes to ``calibrated.csv``."""

    def __init__(self, config: RunConfig, run_dir: Path) -> None:
        self.config, self.run_dir = config, Path(run_dir)
        self.maps = calibrated_maps(config)
        if not self.maps:
            raise UwlocError("a calibrated choice needs selection.calibrated_maps >= 1")
        self.env = {k: v for k, v in config.env.items() if k != "map"}
        self.how = (f"by calibrated score on {', '.join(self.maps)} "
                    f"({config.selection.calibrated_tasks} tasks; calibrated.csv)")
        self.chosen_score: CalibratedScore | None = None

    def __call__(self, points: Sequence[Candidate]) -> Candidate:
        scores = []
        print(f"choosing among {len(points)} points by calibrated score on "
              f"{', '.join(self.maps)} ...", flush=True)
        with tempfile.TemporaryDirectory(dir=self.run_dir, prefix=".calibrated") as scratch:
            for k, point in enumerate(progress_bar(points, desc="calibrated score",
                                                   unit="point", leave=False)):
                path = Path(scratch) / f"point{k}.pt"
                checkpoint.save(path, "policy", {
                    "config": to_dict(self.config), "actor": point.actor,
                    "meta": {"threshold": point.threshold, "eval": point.summary()}})
                scores.append(calibrated_score(path, self.maps, self.env,
                                               tasks=self.config.selection.calibrated_tasks))
        best = min(range(len(points)), key=lambda k: scores[k].key())
        write_rows(self.run_dir / "calibrated.csv", [
            {"eval": p.eval, "threshold": p.threshold, "unreached": sc.unreached,
             "cells": len(sc.cells), "ratio": sc.ratio, "chosen": k == best}
            for k, (p, sc) in enumerate(zip(points, scores, strict=True))])
        self.chosen_score = scores[best]
        return points[best]
