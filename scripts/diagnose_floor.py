"""Why the budget shields overshoot small budgets: the route's floor against what localizing
before every move really costs, per map (issue 16).

    python scripts/diagnose_floor.py --maps gen:1000-1007,train --episodes 100 --c 0.1

Validation maps only (diagnosing is selecting: the harbours and the test seeds are refused).
On episode seeds 0..N-1 of each map:

1. ``static:1`` (L-M play, what a spent shield does): the floor the env predicts at the start
   (``floor_ahead`` at reset), the ledger (``p_hat`` summed) and the measured failure. The
   ledger minus the start floor is the sum of the floor's revisions at the fixes (each fix's
   new floor minus what the old route still predicted): positive where a drift leaves the
   vehicle beside the route and the route replanned from there costs more. ``E max(c, floor)``
   is what a shield that knew each route's floor exactly would fail on average with a budget
   per episode: above ``max(c, mean floor)`` wherever the routes' floors straddle c.
2. each shielded spec at ``--c``: failure and ledger, and where its budget ran out
   (``c - risk_spent - reserve < 0``; the reserve is ``floor_ahead`` for ``shield=floor``, else
   0) the floor it saw there against the risk it spent afterwards.
3. under ``static:1`` (exact fixes), moves whose ``p_hat`` reads about 0.1 (one drift outcome
   predicted in rock) and how many of them failed: the filter's collision model against the
   world's.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwloc.planners.base import LOCALIZE, MOVE, make_planner
from uwloc.planners.episode import run_episode
from uwloc.seeds import check_not_held_out
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.maps import family_members
from uwloc.stats import wilson_interval


@dataclass
class Decision:
    """What a planner saw when it chose ``action``."""

    action: int
    p_hat: float
    floor: float
    spent: float


@dataclass
class Episode:
    floor0: float
    failed: bool
    ledger: float
    decisions: list[Decision] = field(default_factory=list)


def play(env: LocalizeEnv, spec: str, c_hat: float, episodes: int) -> list[Episode]:
    planner = make_planner(spec, env=env, env_config=env.config, c_hat=c_hat)
    out = []
    for seed in range(episodes):
        seen: dict[str, Any] = {}
        decisions: list[Decision] = []

        def on_reset(obs: np.ndarray, info: dict[str, Any], seen: dict = seen) -> None:
            seen.update(obs=obs, info=info)

        def on_step(t: int, obs: np.ndarray, action: int, reward: float, info: dict[str, Any],
                    seen: dict = seen, decisions: list = decisions) -> None:
            before = seen["info"]
            decisions.append(Decision(action, float(seen["obs"][0]), before["floor_ahead"],
                                      before["risk_spent"]))
            seen.update(obs=obs, info=info)

        result = run_episode(env, planner, seed, on_step=on_step, on_reset=on_reset)
        out.append(Episode(decisions[0].floor, bool(result.failure), result.risk_spent,
                           decisions))
    return out


def revisions(ep: Episode) -> float:
    """The floor's revisions at the fixes of L-M play, summed: each fix's floor minus the
    floor before the move that preceded it less that move's ``p_hat``."""
    d = ep.decisions
    return sum(d[t + 1].floor - (d[t - 1].floor - d[t - 1].p_hat)
               for t in range(1, len(d) - 1)
               if d[t].action == LOCALIZE and d[t - 1].action == MOVE)


def exhaustion(ep: Episode, c_hat: float, reserve: bool) -> tuple[float, float] | None:
    """(floor seen, risk spent afterwards) where the budget first ran out; None if never."""
    for d in ep.decisions:
        if c_hat - d.spent - (d.floor if reserve else 0.0) < 0:
            return d.floor, ep.ledger - d.spent
    return None


def fmt_ci(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k / max(n, 1):.3f} [{lo:.2f}, {hi:.2f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="gen:1000-1007,train")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--c", type=float, default=0.1, help="the shields' budget")
    p.add_argument("--shields", default="riskrl:c={c},shield=floor;riskrl:c={c},shield=1",
                   help="';'-separated shielded specs ({c} is --c)")
    args = p.parse_args()
    maps = [m for ref in args.maps.split(",") for m in family_members(ref.strip())]
    for m in maps:
        check_not_held_out(m, "diagnosing the shields")
    shields = [s.format(c=f"{args.c:g}") for s in args.shields.split(";") if s]

    lm_rows, shield_rows, calib_rows = [], [], []
    for m in maps:
        env = LocalizeEnv(map=m, n_particles=100)
        lm = play(env, "static:1", args.c, args.episodes)
        n = len(lm)
        floor0 = np.mean([e.floor0 for e in lm])
        ledger = np.mean([e.ledger for e in lm])
        revised = np.mean([revisions(e) for e in lm])
        per_episode = np.mean([max(args.c, e.floor0) for e in lm])
        lm_rows.append(f"| {m} | {floor0:.3f} | {per_episode:.3f} | {ledger:.3f} | "
                       f"{revised:+.3f} | {fmt_ci(sum(e.failed for e in lm), n)} |")
        near = [(t == len(e.decisions) - 1 and e.failed)
                for e in lm for t, d in enumerate(e.decisions)
                if d.action == MOVE and 0.05 < d.p_hat < 0.15]
        calib_rows.append(f"| {m} | {len(near)} | {fmt_ci(sum(near), len(near))} |")
        for spec in shields:
            eps = play(env, spec, args.c, args.episodes)
            ran_out = [x for e in eps
                       if (x := exhaustion(e, args.c, "shield=floor" in spec)) is not None]
            seen, after = (np.mean([x[0] for x in ran_out]), np.mean([x[1] for x in ran_out])
                           ) if ran_out else (0.0, 0.0)
            shield_rows.append(
                f"| {m} | {spec} | {fmt_ci(sum(e.failed for e in eps), n)} | "
                f"{np.mean([e.ledger for e in eps]):.3f} | {len(ran_out)} | {seen:.3f} | "
                f"{after:.3f} |")
        print(f"{m} done", flush=True)

    print(f"\nL-M play (static:1), {args.episodes} episodes per map (seeds 0..{args.episodes - 1})")
    print("| map | floor at start | E max(c, floor) | ledger | floor revised at fixes | "
          "failure [95%] |")
    print("|---|---|---|---|---|---|")
    print("\n".join(lm_rows))
    print(f"\nshields at c = {args.c:g}")
    print("| map | spec | failure [95%] | ledger | ran out | floor there | risk spent after |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(shield_rows))
    print("\nstatic:1 moves with p_hat in (0.05, 0.15): how many failed")
    print("| map | moves | failed [95%] |")
    print("|---|---|---|")
    print("\n".join(calib_rows))


if __name__ == "__main__":
    main()
