"""RiskRL's acceptance benchmark (issue 3): fresh-seed evaluation against every baseline.

Evaluates RiskRL, BaseRL, (M2x,L), (M3x,L) and a fine threshold-planner sweep on the same
fresh seeds (default 0..199; training used seeds >= 1,000,000 and selection 100,000..100,999),
then checks the bar: RiskRL's failure rate <= c_hat, fewer localizations than every static
planner meeting c_hat, and no more than the best threshold planner meeting it. Also prints the
decision latency of the RL policies on one core and the training curves (failure rate and
localizations of the greedy policy against wall time) from the runs' ``evals.csv``.

    python scripts/bench_riskrl.py                       # shipped policies, 200 episodes
    python scripts/bench_riskrl.py --riskrl runs/riskrl_train/best.pt --run runs/riskrl_train
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uwloc.eval.rollout import evaluate_spec, threshold_range
from uwloc.planners.rl_policy import POLICIES_DIR
from uwloc.sim.env import LocalizeEnv


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--riskrl", default="riskrl", help="planner spec or checkpoint")
    p.add_argument("--baserl", default="baserl", help="planner spec or checkpoint ('' skips)")
    p.add_argument("--map", default="train")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0, help="first fresh seed")
    p.add_argument("--risk", type=float, default=0.4, help="c_hat")
    p.add_argument("--tp", default="0.020:0.050:0.001", help="threshold sweep LOW:HIGH:STEP")
    p.add_argument("--run", action="append", default=None, metavar="DIR",
                   help="training run (or shipped policy) directories whose evals.csv give "
                   "the wall-clock curves (default: the shipped riskrl_train, baserl_train)")
    p.add_argument("--select-seeds", default="100100:900", metavar="FIRST:N",
                   help="held-out seeds on which a threshold is also chosen the way training "
                   "chooses RiskRL's policy (the final selection's seeds; '' skips)")
    p.add_argument("--select-margin", type=float, default=0.02,
                   help="that choice keeps failure <= c_hat - margin (selection.margin)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write all figures here")
    return p.parse_args()


def bootstrap_gap(risk: dict[str, object], tps: list[dict[str, object]], c_hat: float,
                  replicates: int = 4000, seed: int = 0) -> dict[str, float]:
    """RiskRL's mean localizations minus the best threshold planner's within ``c_hat``, with
    the threshold chosen again inside every bootstrap resample of the episodes (the sweep's
    own choice is part of what is uncertain). Paired: one resample serves every planner."""
    def arrays(rows: list[dict[str, object]], key: str) -> np.ndarray:
        return np.array([r["per_episode"][key] for r in rows], dtype=float)  # type: ignore[index]
    loc, fail = arrays([risk, *tps], "localizations"), arrays([risk, *tps], "failed")
    n = loc.shape[1]
    idx = np.random.default_rng(seed).integers(0, n, size=(replicates, n))
    mean_loc, mean_fail = loc[:, idx].mean(-1), fail[:, idx].mean(-1)  # (planners, replicates)
    tp_loc = np.where(mean_fail[1:] <= c_hat, mean_loc[1:], np.inf).min(0)
    ok = np.isfinite(tp_loc)
    gap = mean_loc[0][ok] - tp_loc[ok]
    low, high = np.percentile(gap, [2.5, 97.5])
    return {"low": float(low), "high": float(high),
            "riskrl_not_more": float(np.mean(gap <= 0)),
            "riskrl_feasible": float(np.mean(mean_fail[0] <= c_hat))}


def table(rows: list[dict[str, object]], c_hat: float) -> str:
    out = ["| planner | success | failure [95 % CI] | localizations | meets c_hat |",
           "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['planner']} | {r['success_rate']:.3f} | {r['failure_rate']:.3f} "
                   f"[{r['failure_low']:.3f}, {r['failure_high']:.3f}] | "
                   f"{r['mean_localizations']:.2f} | "
                   f"{'yes' if r['failure_rate'] <= c_hat else 'no'} |")
    return "\n".join(out)


def tp_chosen_like_riskrl(env: LocalizeEnv, tps: list[str], text: str, limit: float
                          ) -> tuple[str | None, dict[str, dict[str, object]]]:
    """The threshold RiskRL's own selection rule would pick on held-out seeds: failure within
    ``limit`` there, then fewest localizations. The sweep on the benchmark seeds picks its best
    threshold with the benchmark's own episodes; this one never sees them."""
    first, n = (int(x) for x in text.split(":"))
    held_out = range(first, first + n)
    rows = {spec: evaluate_spec(env, spec, held_out)
            for spec in tqdm(tps, desc="thresholds on held-out seeds", unit="planner")}
    ok = [k for k in tps if rows[k]["failure_rate"] <= limit]
    best = min(ok, default=None, key=lambda k: (rows[k]["mean_localizations"],
                                                 rows[k]["failure_rate"]))
    return best, rows


def curve(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "evals.csv"
    return list(csv.DictReader(open(path))) if path.is_file() else []


def main() -> None:
    args = parse_args()
    env = LocalizeEnv(map=args.map)
    seeds = range(args.seed, args.seed + args.episodes)
    rl = [s for s in (args.riskrl, args.baserl) if s]
    tps = [f"tp:{t:g}" for t in threshold_range(args.tp)]
    rows = {}
    for spec in tqdm([*rl, "m2xl", "m3xl", *tps], desc="planners", unit="planner"):
        rows[spec] = evaluate_spec(env, spec, seeds)
    c = args.risk
    meets = {k: r for k, r in rows.items() if r["failure_rate"] <= c}
    best_tp = min((rows[k] for k in tps if k in meets), default=None,
                  key=lambda r: (r["mean_localizations"], r["failure_rate"]))
    risk = rows[args.riskrl]
    statics = [rows[k] for k in ("m2xl", "m3xl") if k in meets]
    shown = [*(rows[s] for s in rl), rows["m2xl"], rows["m3xl"]]
    if best_tp is not None:
        shown.append(best_tp)
    print(f"\n## {args.episodes} fresh episodes on {args.map} (seeds {seeds.start}.."
          f"{seeds.stop - 1}), c_hat = {c}\n")
    print(table(shown, c))
    fair = None
    if args.select_seeds:
        limit = c - args.select_margin
        fair, held = tp_chosen_like_riskrl(env, tps, args.select_seeds, limit)
        print(f"\nthreshold chosen like RiskRL (failure <= {limit:g} on held-out seeds "
              f"{args.select_seeds}):")
        print("  held-out: " + ", ".join(f"{k[3:]}: {held[k]['failure_rate']:.3f}/"
                                         f"{held[k]['mean_localizations']:.2f}" for k in tps))
        if fair is not None:
            r = rows[fair]
            print(f"  chose {fair}; on the benchmark seeds: failure {r['failure_rate']:.3f}, "
                  f"localizations {r['mean_localizations']:.2f} (RiskRL: "
                  f"{risk['failure_rate']:.3f}, {risk['mean_localizations']:.2f})")
    if best_tp is not None:
        gap = bootstrap_gap(risk, [rows[k] for k in tps], c)
        print(f"\nRiskRL minus the best threshold within c_hat, localizations: "
              f"{risk['mean_localizations'] - best_tp['mean_localizations']:+.2f} "
              f"[{gap['low']:+.2f}, {gap['high']:+.2f}] (paired bootstrap of the episodes, "
              f"threshold chosen again in each resample); RiskRL no higher in "
              f"{gap['riskrl_not_more']:.0%} of resamples, within c_hat in "
              f"{gap['riskrl_feasible']:.0%}")
    print("\nthreshold sweep (planner, failure, localizations):")
    print("  " + ", ".join(f"{k[3:]}: {rows[k]['failure_rate']:.3f}/"
                           f"{rows[k]['mean_localizations']:.2f}" for k in tps))
    checks = {
        "failure <= c_hat": risk["failure_rate"] <= c,
        "fewer localizations than every static planner meeting c_hat": all(
            risk["mean_localizations"] < s["mean_localizations"] for s in statics),
        "no more localizations than the best threshold planner meeting c_hat": (
            best_tp is None or risk["mean_localizations"] <= best_tp["mean_localizations"]),
    }
    print("\nacceptance:")
    if fair is not None:
        checks["no more localizations than the threshold chosen like RiskRL (held-out)"] = (
            risk["mean_localizations"] <= rows[fair]["mean_localizations"])
    for name, ok in checks.items():
        print(f"  [{'x' if ok else ' '}] {name}")
    print("\ndecision latency on one core (ms per action, over the evaluation episodes):")
    for spec in rl:
        print(f"  {spec}: median {rows[spec]['decision_ms_median']:.3f}, "
              f"p99 {rows[spec]['decision_ms_p99']:.3f}")
    runs = [Path(d) for d in args.run] if args.run else [
        POLICIES_DIR / "riskrl_train", POLICIES_DIR / "baserl_train"]
    curves = {str(d): curve(d) for d in runs}
    for d, points in curves.items():
        if not points:
            continue
        print(f"\ntraining curve of {d} (greedy policy on {points[0]['episodes']} held-out "
              f"episodes):\n\n| wall min | env steps | failure | localizations | lambda |")
        print("|---|---|---|---|---|")
        for p in points:
            print(f"| {float(p['wall_time']) / 60:.1f} | {p['env_steps']} | "
                  f"{float(p['failure_rate']):.3f} | {float(p['localizations']):.2f} | "
                  f"{float(p['lambda']):.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "checks": checks,
                                               "curves": curves}, indent=2, default=str))


if __name__ == "__main__":
    main()
