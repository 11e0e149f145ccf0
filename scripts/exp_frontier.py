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
distance of their candidates (``docs/rl.md``). The sweep is cached in a JSON file.

    python scripts/exp_frontier.py runs/riskrl_mixedc runs/exp_gamma99
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
from bench_riskrl import evaluate, thresholds
from tqdm import tqdm

from uwloc.sim.env import LocalizeEnv


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path,
                   help="run directories (a population's members seed*/ are each one run)")
    add_sweep_args(p)
    return p.parse_args()


def add_sweep_args(p: argparse.ArgumentParser) -> None:
    """The threshold sweep's options, shared by the scripts that measure against it."""
    p.add_argument("--map", default="train")
    p.add_argument("--seeds", default="100100:400", metavar="FIRST:N",
                   help="held-out seeds (default: the selection's first stage, train.final_*)")
    p.add_argument("--tp", default="0.020:0.050:0.001", help="threshold sweep LOW:HIGH:STEP")
    p.add_argument("--cache", type=Path, default=Path("runs/frontier_tp.json"),
                   help="the sweep's results, reused when map, seeds and thresholds match")


def sweep(args: argparse.Namespace) -> list[tuple[float, float]]:
    """(failure rate, localizations) of every threshold on the held-out seeds."""
    key = f"{args.map}|{args.seeds}|{args.tp}"
    cached = json.loads(args.cache.read_text()) if args.cache.is_file() else {}
    if key not in cached:
        first, n = (int(x) for x in args.seeds.split(":"))
        env = LocalizeEnv(map=args.map)
        specs = [f"tp:{t:g}" for t in thresholds(args.tp)]
        rows = [evaluate(env, s, range(first, first + n))
                for s in tqdm(specs, desc="threshold sweep", unit="planner")]
        cached[key] = [[r["failure_rate"], r["mean_localizations"]] for r in rows]
        args.cache.parent.mkdir(parents=True, exist_ok=True)
        args.cache.write_text(json.dumps(cached, indent=1))
    return [(float(f), float(x)) for f, x in cached[key]]


def frontier(args: argparse.Namespace) -> tuple[np.poly1d, float, float]:
    """The sweep's quadratic fit of localizations against failure, and its failure range."""
    points = np.array(sweep(args))
    fit = np.poly1d(np.polyfit(points[:, 0], points[:, 1], 2))
    return fit, float(points[:, 0].min()), float(points[:, 0].max())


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
