"""The threshold planner's frontier on held-out seeds: what the research scripts measure against.

The threshold planner swept over a range of thresholds on the same held-out seeds gives
(failure rate, localizations) points; a quadratic fit through them is the frontier, and a
policy's distance to it (localizations minus the frontier's at its failure rate) says whether it
does better than any threshold at that risk. The sweep is cached in a JSON file keyed by map,
seeds and thresholds. A module shared by the scripts in this folder, not a script itself.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uwloc.atomic import atomic_write_text
from uwloc.eval.rollout import evaluate_spec, threshold_range
from uwloc.sim.env import LocalizeEnv


def add_sweep_args(p: argparse.ArgumentParser) -> None:
    """The threshold sweep's options, shared by the scripts that measure against it."""
    p.add_argument("--map", default="train")
    p.add_argument("--seeds", default="100100:400", metavar="FIRST:N",
                   help="held-out seeds (default: the selection's first stage, selection.final_*)")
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
        specs = [f"tp:{t:g}" for t in threshold_range(args.tp)]
        rows = [evaluate_spec(env, s, range(first, first + n))
                for s in tqdm(specs, desc="threshold sweep", unit="planner")]
        cached[key] = [[r["failure_rate"], r["mean_localizations"]] for r in rows]
        atomic_write_text(args.cache, json.dumps(cached, indent=1))
    return [(float(f), float(x)) for f, x in cached[key]]


def frontier(args: argparse.Namespace) -> tuple[np.poly1d, float, float]:
    """The sweep's quadratic fit of localizations against failure, and its failure range."""
    points = np.array(sweep(args))
    fit = np.poly1d(np.polyfit(points[:, 0], points[:, 1], 2))
    return fit, float(points[:, 0].min()), float(points[:, 0].max())
