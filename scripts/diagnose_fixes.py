"""Where a planner takes its fixes: the ``p_hat`` of the move each LOCALIZE was chosen before.

With exact fixes a fix taken later, once the risk shows, leaves the same belief as one taken
now, so a fix before a move that risks next to nothing buys next to nothing. The share of
fixes taken at ``p_hat <= S`` says how many ``skip=S`` would save (docs/rl.md; BENCHMARKS.md,
"Fixes that buy nothing"). Run it on validation maps, not on the test maps.

    python scripts/diagnose_fixes.py --planner "riskrl:c=0.4,shield=lm,split=map" \\
        --map gen:1004 --episodes 30
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from uwloc.planners.base import LOCALIZE, make_planner
from uwloc.planners.episode import run_episode
from uwloc.sim.env import LocalizeEnv, make_config


def fix_p_hats(planner_spec: str, map_name: str, seeds: range) -> tuple[np.ndarray, float]:
    """The ``p_hat`` seen at every LOCALIZE decision over ``seeds``, and the mean number of
    localizations per episode."""
    config = make_config(map=map_name, floor_lm=True)
    env = LocalizeEnv(config)
    planner = make_planner(planner_spec, env_config=config)
    seen: list[float] = []
    last: list[float] = [0.0]

    def on_reset(obs: np.ndarray, info: dict[str, Any]) -> None:
        last[0] = float(obs[0])

    def on_step(t: int, obs: np.ndarray, action: int, reward: float,
                info: dict[str, Any]) -> None:
        if action == LOCALIZE:
            seen.append(last[0])
        last[0] = float(obs[0])

    locs = [run_episode(env, planner, s, on_step, on_reset).localizations for s in seeds]
    env.close()
    return np.asarray(seen), float(np.mean(locs))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--planner", default="riskrl:c=0.4,shield=lm,split=map")
    p.add_argument("--map", default="gen:1004")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="the first episode seed")
    p.add_argument("--levels", default="0,0.002,0.005", help="skip levels S to report")
    args = p.parse_args()
    p_hats, locs = fix_p_hats(args.planner, args.map,
                              range(args.seed, args.seed + args.episodes))
    print(f"{args.planner} on {args.map}, seeds {args.seed}..{args.seed + args.episodes - 1}: "
          f"{locs:.1f} localizations per episode, {p_hats.size} fixes")
    if p_hats.size:
        q = np.quantile(p_hats, [0.1, 0.25, 0.5, 0.75, 0.9])
        print("p_hat before a fix, quantiles 10/25/50/75/90 %: "
              + " ".join(f"{v:.4f}" for v in q))
        for level in (float(s) for s in args.levels.split(",")):
            print(f"  fixes at p_hat <= {level:g}: {np.mean(p_hats <= level):.1%}")


if __name__ == "__main__":
    main()
