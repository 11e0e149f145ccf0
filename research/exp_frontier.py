"""How far a training run's policies lie from the threshold planner's frontier (held-out seeds).

One screening says little (100 episodes: failure +-0.1), and two policies at different failure
rates cannot be compared by localizations alone. This script compares each candidate of a run's
final selection (``selection.csv``: every pool candidate at every decision threshold, on the
final held-out seeds 100,100..100,499; runs before the thresholds existed scored the pool on
100,000..100,499: pass ``--seeds 100000:500``) with the threshold planner swept on the *same*
seeds:
a quadratic fit of localizations against failure rate through the sweep is the frontier, and a
candidate's distance is its localizations minus the frontier's at its failure rate (negative:
fewer localizations than any threshold at that risk). Learner variants are compared on the mean
distance of their candidates (``docs/rl.md``). The sweep (``tp_frontier.py``) is cached in a
JSON file.

    python research/exp_frontier.py runs/riskrl_mixedc runs/exp_gamma99
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from tp_frontier import add_sweep_args, frontier


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path,
                   help="run directories (a population's members seed*/ are each one run)")
    add_sweep_args(p)
    return p.parse_args()


def members(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        found = sorted(d for d in p.glob("seed*") if (d / "selection.csv").is_file())
        out += found or [p]
    return out


def candidates(run: Path, episodes: int) -> list[dict[str, float]]:
    """The selection's first-stage rows (played on exactly the held-out seeds)."""
    path = run / "selection.csv"
    if not path.is_file():
        raise SystemExit(f"{path}: no final selection in this run")
    rows = [r for r in csv.DictReader(open(path)) if r.get("stage", "final") == "final"
            and int(float(r["episodes"])) == episodes]
    return [{"eval": int(float(r["eval"])), "threshold": float(r.get("threshold") or 0.5),
             "failure": float(r["failure_rate"]), "loc": float(r["localizations"])}
            for r in rows]


def main() -> None:
    args = parse_args()
    fit, low, high = frontier(args)
    print(f"threshold frontier on {args.map}, seeds {args.seeds}: failure {low:.3f}..{high:.3f}"
          f"; at 0.38: {fit(0.38):.2f}, at 0.40: {fit(0.40):.2f} localizations")
    n = int(args.seeds.split(":")[1])
    print("\n| run | candidates | mean distance | best at failure <= 0.40 |")
    print("|---|---|---|---|")
    for run in members(args.runs):
        rows = candidates(run, n)
        if not rows:
            print(f"| {run} | 0 | - | - |")
            continue
        dist = [r["loc"] - fit(r["failure"]) for r in rows]
        feasible = [r for r in rows if r["failure"] <= 0.40]
        best = min(feasible, key=lambda r: r["loc"], default=None)
        shown = "-" if best is None else (f"{best['loc']:.2f} at {best['failure']:.3f} "
                                          f"(eval {best['eval']}, t {best['threshold']:g})")
        print(f"| {run} | {len(rows)} | {np.mean(dist):+.2f} | {shown} |")
        outside = sum(not low <= r["failure"] <= high for r in rows)
        if outside:
            print(f"  ({outside} candidates outside the sweep's failure range: extrapolated)")


if __name__ == "__main__":
    main()
