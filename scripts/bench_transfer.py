"""Does RiskRL keep its failure budget on maps it never saw, for any budget (issue 16)?

    python scripts/bench_transfer.py --episodes 200 --workers 2 --out results/transfer

Three stages, each an ordinary ``uwloc.eval`` run (resumable, paired seeds 0..N-1):

1. *validation*: a grid of fixed thresholds on the validation maps (``uwloc.seeds``), which is
   how a deployed robot would choose its threshold for a budget: the threshold with the
   fewest localizations whose failure is within c_hat there;
2. *test*: on the harbours and five generated TEST maps, the one shipped policy at every
   c_hat (``riskrl:c=X``, and with the shield), the baselines, the threshold grid (whose best
   member per map and budget is an oracle no deployed robot has) and each map's floor;
3. a verdict per map and budget against the issue's bars, as a Markdown table, a JSON summary
   and a plot of measured failure against c_hat with the diagonal.

``--shields-only`` runs just the shielded policy at every c_hat and mode, and each map's floor
(one plan, ``OUT/shields``), and prints each cell against the issue's bound (a few minutes
where the whole benchmark takes about 13):

    python scripts/bench_transfer.py --shields-only --episodes 200 --workers 2 \
        --out results/transfer_shields

``--against DIR`` (with ``--shields-only``) also scores those cells by the issue's other bars,
against the baselines and the threshold grid of a whole run in ``DIR`` on the same maps and
seeds, so variants of the policy's spec are compared without rerunning the baselines (on the
validation maps: a whole run there with ``--maps gen:1000,...`` first). With ``--shields ''``
the spec plays as given, so any planner is scored that way, e.g. the calibrated threshold:

    python scripts/bench_transfer.py --shields-only --shields '' --riskrl "ctp:c={c}" \
        --maps gen:1000,gen:1001 --episodes 100 --against results/valfull --out results/v_ctp

``--target-error RUN=DIR ...`` plays nothing: for a calibrated planner's judged runs (each a
``--shields-only --shields ''`` run RUN scored against the whole run DIR), how far each cell's
judged failure lies from the target its calibration aimed at, ``max(c_hat - margin, floor +
over)`` (the spec's ``margin`` and ``over``, else the calibration's defaults; the judged floor
standing in for the imagined one), against the spread two independent samples of the cell's
episodes would make, and which bars the kept cells miss:

    python scripts/bench_transfer.py --riskrl "ctp:c={c}" --target-error \
        results/test200_ctpmix=results/test200 results/fresh200_ctpmix=results/fresh200

``--ceiling-seed SEED`` (with ``--against DIR``) scores no policy but what the bars leave to
a fixed threshold: per map and budget the grid threshold that meets the bound with the fewest
localizations on ``--ceiling-episodes`` fresh seeds from SEED, judged on DIR's seeds:

    python scripts/bench_transfer.py --ceiling-seed 200 --ceiling-episodes 1000 \
        --episodes 200 --against results/transfer_final --out results/ceiling_test

``--ceiling-specs SPEC ...`` picks from other specs instead (``sched:price=P`` at a few
prices; with the thresholds among them, a ceiling per planner, one over all, and each
planner's localizations against the threshold's at matched failure on the fresh episodes).

``--bar-odds DRAWS`` (with ``--against DIR``) plays nothing: it judges every cell again on
bootstrap draws of the judged seeds, for the ``--riskrl`` planner (its episodes in DIR or in
``--odds-runs RUN ...``) and for each grid threshold as if it were the planner, so a count of
cells on the bars comes with its spread under the judge's luck:

    python scripts/bench_transfer.py --bar-odds 2000 --maps gen:2000,gen:2001 \
        --against results/seed20k --odds-runs results/seed20k_ctp --riskrl "ctp:c={c}"
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from uwloc.commands.common import env_kwargs
from uwloc.eval.bars import (
    UCB_SLACK,
    bar_counts,
    budget_kept,
    budget_specs,
    cell_bound,
    choose_threshold,
    drawn_bars,
    drawn_table,
    judge_draws,
    read_episodes,
    shielded_spec,
    spread,
    verdicts,
)
from uwloc.seeds import family

BUDGETS = (0.1, 0.2, 0.3, 0.4)
TEST_MAPS = ("chesapeake", "st_thomas", "gen:2000", "gen:2001", "gen:2002", "gen:2003",
             "gen:2004")
THRESHOLDS = (0.002, 0.004, 0.008, 0.012, 0.02, 0.03, 0.05)

def seed_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The judged seeds, as a run's summary records them (``--against`` checks the first)."""
    last = args.first_seed + args.episodes - 1
    return {"episodes": args.episodes, "first_seed": args.first_seed,
            "seeds": f"{args.first_seed}..{last}"}


def run_cells(cells: list[tuple[str, str, float]], episodes: int, out: Path, workers: int,
              env: dict[str, Any], floor: bool = True,
              first_seed: int = 0) -> list[dict[str, Any]]:
    """Evaluate (map, spec, c_hat) cells (and each map's floor) on envs configured by
    ``env`` (``--particles``, ``--env``), episode seeds from ``first_seed``; the
    aggregates."""
    from uwloc.eval.evaluate import evaluate
    from uwloc.eval.plan import Cell, EvalPlan, Setting

    # shield=lm and split=map read info["floor_lm"], which the env computes only when asked
    lm = {"floor_lm": True} if any("shield=lm" in spec or "split=map" in spec
                                   for _, spec, _ in cells) else {}
    settings = {m: Setting(m.replace(":", "_"), {**env, "map": m, **lm})
                for m, _, _ in cells}
    plan = EvalPlan(tuple(Cell(settings[m], spec, c) for m, spec, c in cells), episodes,
                    first_seed)
    report = evaluate(plan, out, workers=workers, resume=(out / "plan.json").exists(),
                      plots=False, floor=floor)
    return report.aggregates


def markdown(rows: list[dict[str, Any]], shields: tuple[str, ...]) -> str:
    head = ("| map | c_hat | floor | failure (bound) | ucb95 | ledger | locs | "
            + "".join(f"shield={m}: failure / locs | " for m in shields)
            + "kept | fewest | oracle (locs) |")
    lines = [head, "|---" * (10 + len(shields)) + "|"]
    for r in rows:
        oracle = f"{r['oracle']} ({r['oracle_localizations']:.1f})" if r["oracle"] else "-"
        shielded = "".join(f"{r[f'shield_{m}']:.2f} / {r[f'shield_{m}_localizations']:.1f} | "
                           for m in shields)
        lines.append(
            f"| {r['map']} | {r['c_hat']:g} | {r['floor']:.2f} | {r['failure']:.2f} "
            f"({r['bound']:.2f}) | {r['failure_ucb95']:.2f} | {r['ledger']:.2f} | "
            f"{r['localizations']:.1f} | {shielded}"
            f"{'yes' if r['budget_kept'] else 'NO'} | "
            f"{'yes' if r['fewer_than_baselines'] else 'no: ' + ', '.join(r['beaten_by'])} | "
            f"{oracle} |")
    return "\n".join(lines)


def shield_rows(aggs: list[dict[str, Any]], rl: str, budgets: tuple[float, ...],
                shields: tuple[str, ...]) -> list[dict[str, Any]]:
    """Per map, budget and shield mode: failure (its 95 % upper bound), localizations and the
    ledger against the issue's bound max(c_hat, floor + 0.03)."""
    by = {(a["map"], a["spec"]): a for a in aggs}
    rows = []
    for m in dict.fromkeys(a["map"] for a in aggs):
        floor = by[m, "static:1"]["failure_rate"]
        for spec, c in budget_specs(rl, budgets):
            bound = cell_bound(c, floor)
            for mode in shields:
                a = by[m, shielded_spec(spec, mode)]
                rows.append({"map": m, "c_hat": c, "floor": floor, "bound": bound,
                             "shield": mode or "none", "failure": a["failure_rate"],
                             "failure_ucb95": a["failure_ucb95"],
                             "localizations": a["mean_localizations"],
                             "ledger": a["predicted_failure_rate"],
                             "within_bound": bool(a["failure_rate"] <= bound),
                             "budget_kept": budget_kept(a, bound)})
    return rows


def shield_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| map | c_hat | floor | bound | shield | failure | ucb95 | ledger | locs | within |",
             "|---" * 10 + "|"]
    lines += [f"| {r['map']} | {r['c_hat']:g} | {r['floor']:.2f} | {r['bound']:.2f} | "
              f"{r['shield']} | {r['failure']:.3f} | {r['failure_ucb95']:.2f} | "
              f"{r['ledger']:.3f} | {r['localizations']:.1f} | "
              f"{'yes' if r['within_bound'] else 'NO'} |" for r in rows]
    return "\n".join(lines)


def run_shields_only(args: argparse.Namespace, budgets: tuple[float, ...],
                     shields: tuple[str, ...]) -> None:
    maps = args.maps.split(",")
    shields = shields or ("",)  # --shields "": the spec as given
    cells = [(m, shielded_spec(spec, mode), c) for m in maps for mode in shields
             for spec, c in budget_specs(args.riskrl, budgets)]
    aggs = run_cells(cells, args.episodes, args.out / "shields", args.workers, env_kwargs(args),
                     first_seed=args.first_seed)
    rows = shield_rows(aggs, args.riskrl, budgets, shields)
    table = shield_markdown(rows)
    print(table)
    (args.out / "shields_summary.json").write_text(json.dumps(
        {**seed_fields(args), "rows": rows}, indent=1))
    (args.out / "shields_summary.md").write_text(table + "\n")
    if len(shields) == 1 and args.plot_shields is not None:
        plot(rows, args.plot_shields, title=args.riskrl.replace("{c}", "X"))
    for mode in shields:
        mine = [r for r in rows if r["shield"] == (mode or "none")]
        within = sum(r["within_bound"] for r in mine)
        print(f"shield={mode or 'none'}: within the bound in {within} of {len(mine)} (map, c_hat), "
              f"{sum(r['budget_kept'] for r in mine)} with the 95 % "
              f"upper bound within {UCB_SLACK:g} of it")
        if args.against is not None:
            verdict = against(aggs, mode, args.against, args.riskrl, budgets, args.episodes,
                              args.first_seed)
            print(bar_counts(verdict))
            by_maps(verdict, args.by_maps or ())


def by_maps(rows: list[dict[str, Any]], groups: list[str] | tuple[str, ...]) -> None:
    """The bars counted again over each named subset of the maps (``NAME=MAP,MAP``)."""
    for group in groups:
        name, _, members = group.partition("=")
        part = [r for r in rows if r["map"] in members.split(",")]
        within = sum(r["failure"] <= r["bound"] for r in part)
        print(f"  {name}: within the bound in {within} of {len(part)};"
              + bar_counts(part).removeprefix("  against the whole run:"))


def against(aggs: list[dict[str, Any]], mode: str, full: Path, rl: str,
            budgets: tuple[float, ...], episodes: int,
            first_seed: int = 0) -> list[dict[str, Any]]:
    """The verdicts of this run's ``shield=mode`` cells against the baselines, the threshold
    grid (the oracle) and the chosen thresholds of a whole benchmark run ``full`` on the same
    maps, seeds and episodes: a variant scored by the issue's bars without rerunning them."""
    summary = json.loads((full / "summary.json").read_text())
    if summary.get("first_seed", 0) != first_seed:
        raise SystemExit(f"--against {full}: its episodes start at seed "
                         f"{summary.get('first_seed', 0)}, these at {first_seed}")
    if summary["episodes"] != episodes:
        raise SystemExit(f"--against {full}: {summary['episodes']} episodes per cell, not "
                         f"{episodes}")
    theirs = json.loads((full / "test" / "results.json").read_text())["aggregates"]
    maps = {a["map"] for a in aggs}
    missing = maps - {a["map"] for a in theirs}
    if missing:
        raise SystemExit(f"--against {full}: no baselines on {', '.join(sorted(missing))}")
    ours = {shielded_spec(spec, mode) for spec, _ in budget_specs(rl, budgets)}
    test = [a for a in theirs if a["map"] in maps
            and not a["spec"].startswith(("riskrl", "baserl", "rl:")) and a["spec"] not in ours]
    test += [{**a, "spec": a["spec"].removesuffix(f",shield={mode}" if mode else "")}
             for a in aggs if a["spec"] in ours]  # as verdicts reads them
    chosen = {float(c): spec for c, spec in summary["chosen_thresholds"].items()}
    return verdicts(test, chosen, rl, budgets, ())


def run_ceiling(args: argparse.Namespace, budgets: tuple[float, ...]) -> None:
    """What the bars leave to any planner that localizes as one of ``--ceiling-specs`` (by
    default the grid of fixed thresholds): per map and budget the spec with the fewest
    localizations within the bound on fresh seeds (``--ceiling-seed``,
    ``--ceiling-episodes``), scored on the judged seeds of ``--against`` by the same verdicts,
    its oracle picked on those judged seeds as for every planner. Specs that the whole run did
    not judge (``sched:price=P``) are played on the judged seeds too, in ``OUT/judged``. Specs
    of several planners give a ceiling per planner and one over all of them, from the same
    episodes."""
    maps = args.maps.split(",")
    specs = args.ceiling_specs or [f"tp:{t:g}" for t in THRESHOLDS]
    fresh = run_cells([(m, s, 0.4) for m in maps for s in specs], args.ceiling_episodes,
                      args.out / "ceiling", args.workers, env_kwargs(args),
                      first_seed=args.ceiling_seed)
    by = {(a["map"], a["spec"]): a for a in fresh}
    judged = json.loads((args.against / "test" / "results.json").read_text())["aggregates"]
    theirs = {(a["map"], a["spec"]): a for a in judged}
    families = list(dict.fromkeys(s.partition(":")[0] for s in specs))
    groups = {"all": specs} if len(families) == 1 else {
        **{f: [s for s in specs if s.partition(":")[0] == f] for f in families}, "all": specs}
    rl = "ceiling:c={c}"
    picks = {name: ceiling_picks(maps, group, by, rl, budgets) for name, group in groups.items()}
    unjudged = sorted({(m, s) for group in picks.values() for m, s, _ in group
                       if (m, s) not in theirs})
    if unjudged:
        theirs.update({(a["map"], a["spec"]): a for a in run_cells(
            [(m, s, 0.4) for m, s in unjudged], args.episodes, args.out / "judged",
            args.workers, env_kwargs(args), floor=False, first_seed=args.first_seed)})
    if "tp" in groups and len(groups) > 2:
        for name, group in groups.items():
            if name not in ("tp", "all"):
                frontier_ratios(maps, groups["tp"], group, by, name)
    for name, group in picks.items():
        rows = against([{**theirs[m, s], "spec": spec} for m, s, spec in group], "",
                       args.against, rl, budgets, args.episodes, args.first_seed)
        within = sum(r["failure"] <= r["bound"] for r in rows)
        print(f"ceiling over {len(groups[name])} specs"
              f"{'' if name == 'all' else f' of {name}'} (chosen on seeds {args.ceiling_seed}.."
              f"{args.ceiling_seed + args.ceiling_episodes - 1}, judged on {args.first_seed}.."
              f"{args.first_seed + args.episodes - 1}): "
              f"within the bound in {within} of {len(rows)}")
        print(bar_counts(rows))
        by_maps(rows, args.by_maps or ())


def frontier_ratios(maps: list[str], tps: list[str], specs: list[str],
                    by: dict[tuple[str, str], dict[str, Any]], name: str) -> None:
    """Per map, ``specs``' localizations over the thresholds' at each threshold's failure on
    the fresh episodes (read linearly along ``specs``' curve, its failure made monotone in
    the localizations), and their median: below 1, a family below the threshold's frontier."""
    import numpy as np

    ratios = []
    for m in maps:
        curve = sorted(((by[m, s]["failure_rate"], by[m, s]["mean_localizations"])
                        for s in specs), key=lambda p: -p[1])  # the most fixes first
        fail = np.maximum.accumulate([f for f, _ in curve])
        locs = np.array([lo for _, lo in curve])
        mine = [float(np.interp(by[m, t]["failure_rate"], fail, locs))
                / by[m, t]["mean_localizations"] for t in tps
                if fail[0] <= by[m, t]["failure_rate"] <= fail[-1]]
        ratios += mine
        print(f"{m}: {name}'s localizations / the threshold's at matched failure: "
              + " ".join(f"{r:.2f}" for r in mine))
    if ratios:
        print(f"{name} at matched failure: median {np.median(ratios):.2f} of the threshold's "
              f"localizations, below 1 at {sum(r < 1 for r in ratios)} of {len(ratios)} points")


def ceiling_picks(maps: list[str], specs: list[str], by: dict[tuple[str, str], dict[str, Any]],
                  rl: str, budgets: tuple[float, ...]) -> list[tuple[str, str, str]]:
    """Per map and budget: (map, the spec with the fewest fresh localizations within the
    bound, else the first of ``specs``, the cell's name)."""
    picks = []
    for m in maps:
        floor = by[m, "static:1"]["failure_rate"]  # the fresh seeds' floor: all it knows
        for name, c in budget_specs(rl, budgets):
            bound = cell_bound(c, floor)
            within = [s for s in specs if by[m, s]["failure_rate"] <= bound]
            pick = (min(within, key=lambda s: by[m, s]["mean_localizations"]) if within
                    else specs[0])  # none within: the first, the most cautious
            picks.append((m, pick, name))
            print(f"{m} c_hat {c:g}: {pick} (fresh failure {by[m, pick]['failure_rate']:.3f}, "
                  f"{by[m, pick]['mean_localizations']:.1f} localizations)")
    return picks


def bar_odds(args: argparse.Namespace, budgets: tuple[float, ...]) -> None:
    """How much of a cell's verdict is the judged seeds' luck: the bars of every cell judged
    again on ``--bar-odds`` bootstrap draws of the judged seeds (:mod:`uwloc.eval.bars`), for
    the ``--riskrl`` planner (its episodes in the whole run or in ``--odds-runs``) and for
    each grid threshold as if it were the planner. A cell's odds are the share of draws on
    which it meets the bars; draw 0, the judged seeds, must give the verdicts (checked)."""
    import numpy as np

    summary = json.loads((args.against / "summary.json").read_text())
    seeds = list(range(summary["first_seed"], summary["first_seed"] + summary["episodes"]))
    chosen = {float(c): spec for c, spec in summary["chosen_thresholds"].items()}
    logs = [args.against / "test" / "episodes.jsonl"]
    logs += [p for run in args.odds_runs or () if (p := run / "shields" / "episodes.jsonl")
             .is_file()]
    episodes = read_episodes(logs)
    weights = judge_draws(len(seeds), args.bar_odds, args.odds_seed)
    tps = [f"tp:{t:g}" for t in THRESHOLDS]
    maps = args.maps.split(",")
    mine, kept_counts, grid_counts = [], [], []
    scales = args.odds_frontiers or []
    scaled_counts: dict[float, list[Any]] = {f: [] for f in scales}
    print(f"the bars' odds over {args.bar_odds} draws of the judged seeds {seeds[0]}.."
          f"{seeds[-1]} (draw seed {args.odds_seed}): the planner's, and the best grid "
          "threshold's as if it were the planner, chosen with hindsight per cell")
    for m in maps:
        table = drawn_table({s: rows for (mm, s), rows in episodes.items() if mm == m}, seeds,
                            weights)
        for spec, c in budget_specs(args.riskrl, budgets):
            bound = cell_bound(c, float(table["static:1"].failure[0]))
            line = f"{m} c_hat {c:g} (bound {bound:.3f}): "
            if spec in table:
                kept, ok = drawn_bars(table, table[spec], c, chosen)
                mine.append(ok)
                kept_counts.append(kept)
                line += (f"planner kept {kept[1:].mean():.2f}, both bars {ok[1:].mean():.2f} "
                         f"(judged: {'yes' if ok[0] else 'no'}); ")
            grid = {t: drawn_bars(table, table[t], c, chosen)[1] for t in tps}
            pick = max(tps, key=lambda t: grid[t][1:].mean())
            grid_counts.append(grid[pick])
            line += f"best grid threshold {pick}: both bars {grid[pick][1:].mean():.2f}"
            for factor in scales:  # a frontier below the threshold's: fewer fixes, same risk
                bars = {t: drawn_bars(table, table[t].fewer_fixes(factor), c, chosen)
                        for t in tps}
                best = max(tps, key=lambda t: bars[t][1][1:].mean())
                scaled_counts[factor].append(bars[best][1])
                line += (f"; at {factor:g} times its fixes {bars[best][1][1:].mean():.2f} (kept "
                         f"{bars[best][0][1:].mean():.2f})")
            print(line)
    if mine:
        counts, kept = np.sum(mine, axis=0), np.sum(kept_counts, axis=0)
        ours = {sc for sc, _ in budget_specs(args.riskrl, budgets)}
        aggs = [a for log in logs  # the runs' own aggregates, beside their episode logs
                for a in json.loads((log.parent / "results.json").read_text())["aggregates"]
                if a["map"] in maps and a["spec"] in ours]
        verdict = against(aggs, "", args.against, args.riskrl, budgets, len(seeds), seeds[0])
        judged = sum(r["budget_kept"] and r["fewer_than_baselines"]
                     and r["within_10pct_of_oracle"] for r in verdict)
        if judged != counts[0]:
            raise SystemExit(f"--bar-odds: draw 0 counts {counts[0]} cells on both bars, the "
                             f"verdicts {judged}")
        print(f"{args.riskrl}: both bars in {counts[0]} of {len(mine)} cells on the judged "
              f"seeds; over the draws {spread(counts[1:])}; kept {spread(kept[1:])}")
    print(f"best grid threshold per cell, with hindsight: both bars over the draws "
          f"{spread(np.sum(grid_counts, axis=0)[1:])}")
    for factor, counts in scaled_counts.items():
        print(f"  the same at {factor:g} times its localizations (a frontier that much below "
              f"the threshold's): {spread(np.sum(counts, axis=0)[1:])}")


def target_error(pairs: list[str], rl: str, budgets: tuple[float, ...], episodes: int,
                 first_seed: int = 0, margin: float | None = None) -> None:
    """:func:`against` of each judged run ``RUN=DIR`` (``--target-error``), pooled: the judged
    failure minus the calibration's target per cell, its spread beside the one two samples of
    ``episodes`` episodes make at the cell's failure, and the kept cells' misses."""
    import numpy as np

    from uwloc.planners.base import parse_args
    from uwloc.planners.calibration import CALIBRATION_MARGIN, CALIBRATION_OVER
    from uwloc.planners.schedule import SCHED_MARGIN, SCHED_OVER

    _, keys = parse_args(rl.partition(":")[2] or None, rl)
    sched = rl.startswith("sched")  # the spec's own keys, else its planner's defaults
    if margin is None:
        margin = float(keys.get("margin", SCHED_MARGIN if sched else CALIBRATION_MARGIN))
    over = float(keys.get("over", SCHED_OVER if sched else CALIBRATION_OVER))
    rows: list[dict[str, Any]] = []
    for pair in pairs:
        run, sep, full = pair.partition("=")
        if not sep:
            raise SystemExit(f"--target-error takes RUN=DIR pairs, got {pair!r}")
        aggs = json.loads((Path(run) / "shields" / "results.json").read_text())["aggregates"]
        rows += against(aggs, "", Path(full), rl, budgets, episodes, first_seed)
    error = np.array([r["failure"] - max(r["c_hat"] - margin, r["floor"] + over)
                      for r in rows])
    sampling = np.sqrt(np.mean([2 * r["failure"] * (1 - r["failure"]) / episodes
                                for r in rows]))
    kept = [r for r in rows if r["budget_kept"]]
    beaten: dict[str, int] = {}
    for r in kept:
        for spec in r["beaten_by"]:
            name = ("bp:2" if spec.startswith("bp:") else
                    "the validation maps' threshold" if spec.startswith("tp:") else spec)
            beaten[name] = beaten.get(name, 0) + 1
    ratio = np.array([r["localizations"] / r["oracle_localizations"] for r in kept
                      if r["oracle_localizations"]])
    print(f"{rl}: {len(rows)} cells; judged failure minus target: mean {error.mean():+.4f}, "
          f"median {np.median(error):+.4f}, sd {error.std(ddof=1):.4f} (two independent "
          f"samples of {episodes} episodes at each cell's failure: sd {sampling:.4f})")
    budgeted = np.array([r["c_hat"] - margin > r["floor"] + over for r in rows])
    for label, part in (("c_hat - margin", error[budgeted]), ("floor + over", error[~budgeted])):
        if len(part) > 1:
            print(f"  where the target is {label}: {len(part)} cells, mean {part.mean():+.4f} "
                  f"(se {part.std(ddof=1) / np.sqrt(len(part)):.4f}), sd "
                  f"{part.std(ddof=1):.4f}")
    print(f"  budget kept in {len(kept)}; among those, beaten on localizations by "
          + (", ".join(f"{k} in {v}" for k, v in sorted(beaten.items())) or "none")
          + f"; localizations over the oracle's: median {np.median(ratio):.3f}, quartiles "
          f"{np.percentile(ratio, 25):.3f}-{np.percentile(ratio, 75):.3f}, "
          f"within 1.1 in {int((ratio <= 1.1).sum())} of {len(ratio)}")


def plot(rows: list[dict[str, Any]], out: Path,
         title: str = "One RiskRL policy on maps it never saw") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uwloc.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m in dict.fromkeys(r["map"] for r in rows):
        mine = [r for r in rows if r["map"] == m]
        ax.plot([r["c_hat"] for r in mine], [r["failure"] for r in mine], "o-", label=m)
    cs = sorted({r["c_hat"] for r in rows})
    ax.plot([0, max(cs) + 0.05], [0, max(cs) + 0.05], "k--", lw=1, label="failure = c_hat")
    ax.set_xlabel("c_hat (the budget the policy is given)")
    ax.set_ylabel("measured failure rate")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--particles", type=int, default=100)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override, repeatable (e.g. --env propagation=stratified); "
                   "every planner plays on the same env")
    p.add_argument("--riskrl", default="riskrl:c={c}",
                   help="the budget-aware planner's spec, {c} for each budget (any planner: "
                   "--shields-only --shields '' scores e.g. ctp:c={c} as given)")
    p.add_argument("--maps", default=",".join(TEST_MAPS))
    p.add_argument("--budgets", default=",".join(f"{c:g}" for c in BUDGETS))
    p.add_argument("--shields", default="1,floor",
                   help="shield modes of the policy to measure (riskrl:c=X,shield=MODE); '': "
                   "none")
    p.add_argument("--shields-only", action="store_true",
                   help="only the shielded policy (every c_hat and --shields mode) and each "
                   "map's floor, against the issue's bound")
    p.add_argument("--validation", default=family("validation", 16))
    p.add_argument("--against", type=Path, default=None, metavar="DIR",
                   help="with --shields-only: score the cells against the baselines and the "
                   "oracle of the whole benchmark run in DIR (same maps, seeds, episodes)")
    p.add_argument("--ceiling-seed", type=int, default=None, metavar="SEED",
                   help="with --against: instead of a policy, score the threshold grid's best "
                   "member per map and budget chosen on fresh seeds from SEED (what the bars "
                   "leave to a fixed threshold)")
    p.add_argument("--ceiling-episodes", type=int, default=1000,
                   help="with --ceiling-seed: the fresh episodes per threshold and map")
    p.add_argument("--ceiling-specs", nargs="+", default=None, metavar="SPEC",
                   help="with --ceiling-seed: the planners the ceiling picks from per map and "
                   "budget, the most cautious first (default: the fixed thresholds' grid; e.g. "
                   "sched:price=P at a few prices: what the bars leave to a schedule at its "
                   "best price)")
    p.add_argument("--first-seed", type=int, default=0, metavar="SEED",
                   help="the judged episodes' first seed (test stage and --shields-only; the "
                   "validation stage, which chooses the baseline threshold, keeps seeds from "
                   "0): a seed's motion draws are the same on every map, so judging on the "
                   "seeds a choice was made on shares its luck")
    p.add_argument("--target-error", nargs="+", default=None, metavar="RUN=DIR",
                   help="play nothing: the judged runs RUN (scored against DIR) of a "
                   "calibrated --riskrl spec, their failure against the calibration's target")
    p.add_argument("--target-margin", type=float, default=None, metavar="M",
                   help="with --target-error: the margin the runs were played at (default: "
                   "the spec's margin=, else its planner's default)")
    p.add_argument("--bar-odds", type=int, default=None, metavar="DRAWS",
                   help="play nothing: with --against, the bars judged again on DRAWS "
                   "bootstrap draws of the judged seeds, for --riskrl's cells (episodes in the "
                   "whole run or --odds-runs) and each grid threshold as the planner")
    p.add_argument("--odds-runs", nargs="+", type=Path, default=None, metavar="RUN",
                   help="with --bar-odds: --shields-only runs whose episodes hold --riskrl's "
                   "cells")
    p.add_argument("--odds-frontiers", nargs="+", type=float, default=None, metavar="F",
                   help="with --bar-odds: also the best grid threshold per cell as if it "
                   "needed F times its localizations at the same failure (how far below "
                   "the threshold's frontier a planner must lie to meet the bars)")
    p.add_argument("--odds-seed", type=int, default=0,
                   help="with --bar-odds: the seed of the draws")
    p.add_argument("--out", type=Path, default=Path("results/transfer"))
    p.add_argument("--plot", type=Path, default=None,
                   help="where the failure-against-c_hat plot goes (default: in --out; the "
                   "README's figures are written with an explicit path into docs/images)")
    p.add_argument("--plot-shields", type=Path, default=None, metavar="PNG",
                   help="with --shields-only and one mode: plot its failure against c_hat")
    p.add_argument("--by-maps", nargs="+", default=None, metavar="NAME=MAP,MAP",
                   help="with --shields-only --against: the bars counted again over each "
                   "named subset of the maps (a resumed run plays nothing)")
    p.add_argument("--replot", type=Path, default=None, metavar="DIR",
                   help="play nothing: draw the rows of the --shields-only run in DIR on "
                   "--maps only into --plot-shields, titled by --riskrl (the README's figures "
                   "show the default maps of the 68-cell runs)")
    args = p.parse_args()
    budgets = tuple(float(c) for c in args.budgets.split(","))
    if args.replot is not None:
        if args.plot_shields is None:
            p.error("--replot draws into --plot-shields; add it")
        maps = set(args.maps.split(","))
        rows = json.loads((args.replot / "shields_summary.json").read_text())["rows"]
        rows = [r for r in rows if r["map"] in maps]
        if not rows:
            p.error(f"--replot: {args.replot} has no rows on {args.maps}")
        plot(rows, args.plot_shields, title=args.riskrl.replace("{c}", "X"))
        return
    if args.bar_odds is not None:
        if args.against is None or args.bar_odds < 1:
            p.error("--bar-odds needs --against (the whole run) and at least one draw")
        bar_odds(args, budgets)
        return
    if args.target_error is not None:
        target_error(args.target_error, args.riskrl, budgets, args.episodes, args.first_seed,
                     args.target_margin)
        return
    if args.ceiling_seed is not None:
        if args.against is None:
            p.error("--ceiling-seed scores against a whole run's judged seeds; add --against")
        judged = range(args.first_seed, args.first_seed + args.episodes)
        fresh = range(args.ceiling_seed, args.ceiling_seed + args.ceiling_episodes)
        if fresh.start < judged.stop and judged.start < fresh.stop:
            p.error(f"--ceiling-seed must leave the judged seeds {judged.start}.."
                    f"{judged.stop - 1} alone")
        run_ceiling(args, budgets)
        return
    if args.against is not None and not args.shields_only:
        p.error("--against scores a --shields-only run; add --shields-only")
    shields = tuple(m for m in args.shields.split(",") if m)
    if args.shields_only:
        run_shields_only(args, budgets, shields)
        return
    tps = [f"tp:{t:g}" for t in THRESHOLDS]

    val = run_cells([(args.validation, s, 0.4) for s in tps], args.episodes,
                    args.out / "validation", args.workers, env_kwargs(args))
    chosen = {c: choose_threshold(val, c) for c in budgets}
    print("thresholds chosen on the validation maps:", chosen)

    cells: list[tuple[str, str, float]] = []
    maps = args.maps.split(",")
    for m in maps:
        for spec, c in budget_specs(args.riskrl, budgets):
            cells += [(m, spec, c), (m, f"bp:2,c={c:g}", c)]
        cells += [(m, s, 0.4) for s in ("m2xl", "m3xl", *tps)]
    test = run_cells(cells, args.episodes, args.out / "test", args.workers, env_kwargs(args),
                     first_seed=args.first_seed)
    for mode in shields:  # one folder each, so a new mode does not void the runs before it
        shielded = [(m, f"{spec},shield={mode}", c) for m in maps
                    for spec, c in budget_specs(args.riskrl, budgets)]
        test += run_cells(shielded, args.episodes, args.out / f"shield_{mode}", args.workers,
                          env_kwargs(args), floor=False, first_seed=args.first_seed)
    rows = verdicts(test, chosen, args.riskrl, budgets, shields)
    table = markdown(rows, shields)
    print(table)
    summary = {**seed_fields(args), "validation": args.validation, "chosen_thresholds": chosen,
               "rows": rows, "all_kept": all(r["budget_kept"] for r in rows)}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    (args.out / "summary.md").write_text(table + "\n")
    plot(rows, args.plot or args.out / "failure_vs_budget.png")
    print(f"budget kept in {sum(r['budget_kept'] for r in rows)} of {len(rows)} (map, c_hat)")


if __name__ == "__main__":
    main()
