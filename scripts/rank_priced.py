"""Rank priced policies by how they serve calibrated use, from their imagined curves.

    python scripts/rank_priced.py --policies runs/priced0,runs/priced1 \\
        [--maps gen:1000-1007] [--skip 0.002] [--tasks 200]

Each policy (a run directory, a policy folder or a checkpoint) is scored by
``uwloc.planners.calibrated_score``: on every map and budget 0.1-0.4, whether its imagined curve
reaches the calibration's target, and its localizations there against the threshold planner's,
on the same private tasks (curves played once and cached, as ``calibrate=map`` plays them).
Prints one row per policy, best first, and the unreached cells of each. No judged episode is
played; pass selection maps only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uwloc.planners.calibrated_score import SKIP, calibrated_score
from uwloc.sim.maps import family_members


def checkpoint(path: Path) -> Path:
    """A run directory's ``best.pt``, a policy folder's ``policy.pt``, or the file itself."""
    for name in ("best.pt", "policy.pt"):
        if (path / name).is_file():
            return path / name
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policies", required=True, help="comma-separated runs or policy folders")
    p.add_argument("--maps", default="gen:1000-1007", help="maps or families, comma-separated")
    p.add_argument("--skip", type=float, default=SKIP)
    p.add_argument("--tasks", type=int, default=200)
    args = p.parse_args()
    maps = [m for ref in args.maps.split(",") for m in family_members(ref)]
    scores = {name: calibrated_score(checkpoint(Path(name)), maps, skip=args.skip,
                                     tasks=args.tasks)
              for name in args.policies.split(",")}
    print(f"{len(maps)} maps x 4 budgets; unreached: the curve stops above the target by more "
          "than the tolerance; ratio: localizations at the target against the threshold's")
    print("| policy | unreached | ratio |\n|---|---|---|")
    for name, score in sorted(scores.items(), key=lambda kv: kv[1].key()):
        print(f"| {name} | {score.unreached} | {score.ratio:.3f} |")
    for name, score in scores.items():
        missed = [f"{c.map} c={c.c:g} (target {c.target:.3f}, reaches {c.policy_floor:.3f})"
                  for c in score.cells if not c.reached]
        if missed:
            print(f"{name}: unreached {', '.join(missed)}")


if __name__ == "__main__":
    main()
