"""Where a planner takes its fixes and spends its risk, along the route and by ``p_hat``.

With exact fixes a fix taken later, once the risk shows, leaves the same belief as one taken
now, so a fix before a move that risks next to nothing buys next to nothing. The share of
fixes taken at ``p_hat <= S`` says how many ``skip=S`` would save (docs/rl.md; BENCHMARKS.md,
"Fixes that buy nothing").

The route profile splits each episode by progress (1 - d_hat / d_hat at the start, from the
belief) into ``--bins`` parts and prints, per part, the risk spent (``p_hat`` summed over the
moves made there) and the fixes taken. A fixed threshold spends and fixes about evenly along a
route; a planner that spends early and then pays with many late fixes buys the same failure
with more localizations (BENCHMARKS.md, "Where the policy spends its risk"). Run it on
validation maps, not on the test maps.

    python scripts/diagnose_fixes.py --planner "riskrl:c=0.4" --planner tp:0.02 \\
        --map gen:1001 --episodes 60
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

import numpy as np

from uwloc.planners.base import LOCALIZE, make_planner
from uwloc.planners.episode import run_episode
from uwloc.sim.env import LocalizeEnv, make_config


@dataclass
class FixProfile:
    """What one planner did over some episodes (per-episode means where it says so)."""

    p_hats: np.ndarray  # the p_hat seen before every LOCALIZE
    risk: np.ndarray  # (bins,) p_hat summed over the moves in each part of the route, per episode
    fixes: np.ndarray  # (bins,) fixes taken in each part, per episode
    failure: float  # the failure rate

    @property
    def localizations(self) -> float:
        return float(self.fixes.sum())

    @property
    def ledger(self) -> float:
        return float(self.risk.sum())


def fix_profile(planner_spec: str, map_name: str, seeds: range, bins: int = 5) -> FixProfile:
    """Run ``planner_spec`` on ``map_name`` for ``seeds`` and profile its fixes and risk."""
    config = make_config(map=map_name, floor_lm=True)
    env = LocalizeEnv(config)
    planner = make_planner(planner_spec, env_config=config)
    seen: list[float] = []
    risk, fixes = np.zeros(bins), np.zeros(bins)
    last = {"obs": np.zeros(2), "d0": 1.0}

    def on_reset(obs: np.ndarray, info: dict[str, Any]) -> None:
        last["obs"], last["d0"] = obs, max(float(obs[1]), 1.0)

    def on_step(t: int, obs: np.ndarray, action: int, reward: float,
                info: dict[str, Any]) -> None:
        before = last["obs"]  # the observation the action was chosen on
        progress = min(max(1.0 - float(before[1]) / last["d0"], 0.0), 1.0 - 1e-9)
        part = int(progress * bins)
        if action == LOCALIZE:
            seen.append(float(before[0]))
            fixes[part] += 1
        else:
            risk[part] += float(before[0])
        last["obs"] = obs

    failed = [run_episode(env, planner, s, on_step, on_reset).failure != "" for s in seeds]
    env.close()
    n = max(len(seeds), 1)
    return FixProfile(np.asarray(seen), risk / n, fixes / n, float(np.mean(failed)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--planner", action="append",
                   help="a planner spec, repeatable (default riskrl:c=0.4,shield=lm,split=map)")
    p.add_argument("--map", default="gen:1004")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="the first episode seed")
    p.add_argument("--levels", default="0,0.002,0.005", help="skip levels S to report")
    p.add_argument("--bins", type=int, default=5, help="parts of the route in the profile")
    args = p.parse_args()
    if args.episodes < 1 or args.bins < 1:
        p.error("--episodes and --bins must be at least 1")
    seeds = range(args.seed, args.seed + args.episodes)
    for spec in args.planner or ["riskrl:c=0.4,shield=lm,split=map"]:
        prof = fix_profile(spec, args.map, seeds, args.bins)
        print(f"{spec} on {args.map}, seeds {seeds.start}..{seeds.stop - 1}: failure "
              f"{prof.failure:.3f}, ledger {prof.ledger:.3f}, {prof.localizations:.1f} "
              f"localizations per episode, {prof.p_hats.size} fixes")
        print("  along the route, risk spent: " + " ".join(f"{v:.3f}" for v in prof.risk)
              + "   fixes: " + " ".join(f"{v:.1f}" for v in prof.fixes))
        if prof.p_hats.size:
            q = np.quantile(prof.p_hats, [0.1, 0.25, 0.5, 0.75, 0.9])
            print("  p_hat before a fix, quantiles 10/25/50/75/90 %: "
                  + " ".join(f"{v:.4f}" for v in q))
            for level in (float(s) for s in args.levels.split(",")):
                print(f"  fixes at p_hat <= {level:g}: {np.mean(prof.p_hats <= level):.1%}")


if __name__ == "__main__":
    main()
