"""Heuristics on generated test maps: failure and localizations per map, table and plot.

    uwloc eval --planners m2xl,m3xl,tp:0.02,tp:0.05,bp:2,c=0.2,bp:2 \\
        --maps gen:2000,gen:2001,...,gen:2009 --episodes 200 --c-hat 0.2 --workers 2 \\
        --out results/heuristics --record-episodes none --no-plots
    uwloc eval --planners tp:0.01,tp:0.005 ... --no-floor --out results/heuristics_tp_low
    python scripts/plot_heuristics_maps.py results/heuristics results/heuristics_tp_low \\
        --out docs/images/heuristics_test_maps.png

Prints one Markdown row per map (failure / localizations of every planner, and the floor)
and draws, per map, each planner's failure against its localizations.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, nargs="+",
                        help="eval output folders on the same maps and seeds (merged)")
    parser.add_argument("--out", type=Path, default=Path("docs/images/heuristics_test_maps.png"))
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uwloc.atomic import atomic_path
    from uwloc.sim.mapgen import generate

    aggs = [a for folder in args.results
            for a in json.loads((folder / "results.json").read_text())["aggregates"]]
    maps = list(dict.fromkeys(a["setting"] for a in aggs))
    specs = list(dict.fromkeys(a["spec"] for a in aggs))
    cell = {(a["setting"], a["spec"]): a for a in aggs}
    print("| map (kind) | " + " | ".join(specs) + " |")
    print("|---" * (len(specs) + 1) + "|")
    for m in maps:
        kind = generate(int(m.split(":")[1])).kind if m.startswith("gen:") else ""
        row = [f"{cell[m, s]['failure_rate']:.2f} / {cell[m, s]['mean_localizations']:.1f}"
               for s in specs]
        print(f"| {m} ({kind}) | " + " | ".join(row) + " |")
    mean = [sum(cell[m, s]["failure_rate"] for m in maps) / len(maps) for s in specs]
    locs = [sum(cell[m, s]["mean_localizations"] for m in maps) / len(maps) for s in specs]
    print("| mean | " + " | ".join(f"{f:.2f} / {k:.1f}" for f, k in zip(mean, locs,
                                                                     strict=True)) + " |")

    fig, ax = plt.subplots(figsize=(8, 5))
    for s in specs:
        xs = [cell[m, s]["mean_localizations"] for m in maps]
        ys = [cell[m, s]["failure_rate"] for m in maps]
        ax.plot(xs, ys, "o", alpha=0.75, label=s)
    for m in maps:  # one grey line per map joins its planners
        pts = sorted((cell[m, s]["mean_localizations"], cell[m, s]["failure_rate"]) for s in specs)
        ax.plot(*zip(*pts, strict=True), color="0.8", lw=0.8, zorder=0)
    ax.set_xscale("log")
    ax.set_xlabel("localizations per episode (log)")
    ax.set_ylabel("failure rate")
    ax.set_title(f"heuristics on {len(maps)} generated test maps "
                 f"({aggs[0]['episodes']} episodes each); grey: one map")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
