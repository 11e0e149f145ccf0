"""``uwloc eval``: planners x maps x paired seeds, with a table, plots and recordings.

With no arguments it is the README's first command: the shipped RiskRL and BaseRL policies and
the heuristics on the three maps, a modest episode count, one recording.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from uwloc.commands.common import (
    MAP_FORMS,
    add_eval_args,
    check_at_least,
    check_writable,
    env_kwargs,
    split_specs,
)
from uwloc.errors import UwlocError

DEFAULT_PLANNERS = ("riskrl", "baserl", "m2xl", "m3xl", "tp:0.02")
DEFAULT_MAPS = ("train", "chesapeake", "st_thomas")
DEFAULT_EPISODES = 50


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval", help="compare planners on maps (paired seeds, table, plots, recordings)",
        description="Evaluate planners on maps with the same episode seeds for every planner; "
        "writes episodes.jsonl (as episodes finish), results.json, episodes.csv, aggregates.csv, "
        "results.md and PNG bar charts to --out.")
    add_eval_args(p, ",".join(DEFAULT_PLANNERS), DEFAULT_EPISODES, None,
                  "output folder (default: results/eval-YYYYmmdd-HHMMSS)")
    p.add_argument("--maps", default=",".join(DEFAULT_MAPS),
                   help=f"comma-separated maps: {MAP_FORMS}")
    p.add_argument("--record-episodes", default=None, metavar="LIST",
                   help="episode indices to record as Rerun .rrd files under OUT/recordings, or "
                   "'none' (default: episode 0 of the first planner on the first map)")
    for axis in ("planners", "maps"):  # resolved alike, by _pick
        p.add_argument(f"--record-{axis}", default=None, metavar="LIST",
                       help=f"{axis} whose episodes are recorded, or 'all' (default: the first)")
    p.add_argument("--no-floor", action="store_true",
                   help="skip each map's floor: static:1 (localize before every move) on the "
                   "same seeds, against which a c_hat below it is marked infeasible")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG charts")
    p.add_argument("--per-episode", action="store_true",
                   help="run every episode on its own env, each decision timed alone (by "
                   "default a chunk of episodes of a planner that acts on observations alone "
                   "runs on the vector env: the same rows, decision ms then a share of each "
                   "batched call)")
    p.set_defaults(func=run)


def _pick(text: str | None, choices: list[str], what: str) -> list[str]:
    if text is None:
        return choices[:1]
    if text.strip() == "all":
        return choices
    picked = split_specs(text, what)
    unknown = [p for p in picked if p not in choices]
    if unknown:
        raise UwlocError(f"{what}: {', '.join(unknown)} not evaluated in this run "
                         f"(evaluated: {', '.join(choices)})")
    return picked


def run(args: argparse.Namespace) -> int:
    from uwloc.eval.evaluate import evaluate
    from uwloc.eval.plan import Setting, grid_plan
    from uwloc.eval.recording import parse_indices, record_cells
    from uwloc.eval.table import TABLE_NOTE
    from uwloc.sim.maps import check_map_name

    check_at_least(args.episodes, 1, "--episodes")
    if args.address and args.backend != "ray":
        raise UwlocError("--address is for --backend ray")
    if args.resume and args.out is None:
        raise UwlocError("--resume needs the --out folder of the run to complete")
    check_at_least(args.seed, 0, "--seed")
    out = check_writable(args.out or time.strftime("results/eval-%Y%m%d-%H%M%S"), folder=True)
    maps = split_specs(args.maps, "--maps")
    settings = []
    for name in maps:
        check_map_name(name)  # an unknown map fails here, before any work
        settings.append(Setting(Path(name).stem, {"map": name, **env_kwargs(args)}))
    planners = split_specs(args.planners, "--planners")
    plan = grid_plan(planners, settings, args.episodes, args.seed, args.c_hat,
                     meta={"command": "uwloc eval"})

    record_text = "0" if args.record_episodes is None else args.record_episodes
    indices = [] if record_text.strip() == "none" else parse_indices(record_text, args.episodes)
    rec_planners = _pick(args.record_planners, planners, "--record-planners")
    rec_settings = _pick(args.record_maps, [s.name for s in settings], "--record-maps")

    report = evaluate(plan, out, workers=args.workers, backend=args.backend,
                      address=args.address, resume=args.resume, overwrite=args.overwrite,
                      progress=not args.quiet, plots=not args.no_plots,
                      floor=not args.no_floor, batched=not args.per_episode)
    print(report.table)
    print(TABLE_NOTE)
    cells = [c for c in plan.cells if c.planner in rec_planners and c.setting.name in rec_settings]
    recordings = record_cells(plan, cells, indices, out)
    print(f"\n{report.ran} episodes run in {report.wall_s:.1f} s "
          f"({len(report.rows) - report.ran} from an earlier run); results in {out}/")
    for path in [*report.files, *recordings]:
        print(f"  {path}")
    if recordings:
        print(f"view a recording: rerun {recordings[0]}")
    return 0
