"""Why the budget shields overshoot small budgets: the route's floor against what localizing
before every move really costs, per map (issue 16).

    python scripts/diagnose_floor.py --maps gen:1000-1007,train --episodes 100 --c 0.1

Validation maps only (diagnosing is selecting: the harbours and the test seeds are refused).
On episode seeds 0..N-1 of each map:

1. ``static:1`` (L-M play, what a spent shield does): the floors the env predicts at the start
   (``floor_ahead`` and ``floor_lm`` at reset), the ledger (``p_hat`` summed) and the measured
   failure. ``floor_lm`` is L-M play's own failure probability under the filter's model (the
   navigator's replanning after each drift included): its mean should match the ledger's. The
   ledger minus the start floor is the sum of the floor's revisions at the fixes (each fix's
   new floor minus what the old route still predicted): positive where a drift leaves the
   vehicle beside the route and the route replanned from there costs more. ``E max(c, floor)``
   is what a shield that knew each route's floor exactly would fail on average with a budget
   per episode: above ``max(c, mean floor)`` wherever the routes' floors straddle c.
2. each shielded spec at ``--c``: failure and ledger, and where its budget ran out
   (``c - risk_spent - reserve < 0``; the reserve is ``floor_ahead`` for ``shield=floor``,
   ``floor_lm`` for ``shield=lm``, else 0) the reserve it saw there against the risk it spent
   afterwards.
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
    floor: float  # info["floor_ahead"]
    floor_lm: float  # info["floor_lm"]
    spent: float


@dataclass
class Episode:
    floor0: float
    lm0: float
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
                                      before["floor_lm"], before["risk_spent"]))
            seen.update(obs=obs, info=info)

        result = run_episode(env, planner, seed, on_step=on_step, on_reset=on_reset)
        out.append(Episode(decisions[0].floor, decisions[0].floor_lm, bool(result.failure),
                           result.risk_spent, decisions))
    return out


def revisions(ep: Episode) -> float:
    """The floor's revisions at the fixes of L-M play, summed: each fix's floor minus the
    floor before the move that preceded it less that move's ``p_hat``."""
    d = ep.decisions
    return sum(d[t + 1].floor - (d[t - 1].floor - d[t - 1].p_hat)
               for t in range(1, len(d) - 1)
               if d[t].action == LOCALIZE and d[t - 1].action == MOVE)


def exhaustion(ep: Episode, c_hat: float, mode: str) -> tuple[float, float] | None:
    """(reserve seen, risk spent afterwards) where the budget first ran out, the reserve
    being the shield's (``floor_ahead`` for ``floor``, ``floor_lm`` for ``lm``, else
    ``floor_ahead``, reserved or not); None if never."""
    for d in ep.decisions:
        seen = d.floor_lm if mode == "lm" else d.floor
        if c_hat - d.spent - (seen if mode in ("floor", "lm") else 0.0) < 0:
            return seen, ep.ledger - d.spent
    return None


def shield_mode(spec: str) -> str:
    """The shield of a spec: ``floor``, ``lm`` or ``1``."""
    return spec.rsplit("shield=", 1)[-1].split(",")[0] if "shield=" in spec else "0"


def fmt_ci(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k / max(n, 1):.3f} [{lo:.2f}, {hi:.2f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="gen:1000-1007,train")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--c", type=float, default=0.1, help="the shields' budget")
    p.add_argument("--shields", default="riskrl:c={c},shield=lm;riskrl:c={c},shield=floor",
                   help="';'-separated shielded specs ({c} is --c)")
    args = p.parse_args()
    maps = [m for ref in args.maps.split(",") for m in family_members(ref.strip())]
    for m in maps:
        check_not_held_out(m, "diagnosing the shields")
    shields = [s.format(c=f"{args.c:g}") for s in args.shields.split(";") if s]

    lm_rows, shield_rows, calib_rows = [], [], []
    for m in maps:
        env = LocalizeEnv(map=m, n_particles=100, floor_lm=True)
        lm = play(env, "static:1", args.c, args.episodes)
        n = len(lm)
        floor0 = np.mean([e.floor0 for e in lm])
        lm0 = np.mean([e.lm0 for e in lm])
        ledger = np.array([e.ledger for e in lm])
        revised = np.mean([revisions(e) for e in lm])
        per_episode = np.mean([max(args.c, e.floor0) for e in lm])
        per_episode_lm = np.mean([max(args.c, e.lm0) for e in lm])
        # the ledger's mean is the failure probability L-M play spends (filter's model)
        se = ledger.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
        lm_rows.append(f"| {m} | {floor0:.3f} | {lm0:.3f} | {per_episode:.3f} / "
                       f"{per_episode_lm:.3f} | {ledger.mean():.3f} +- {se:.3f} | "
                       f"{revised:+.3f} | {fmt_ci(sum(e.failed for e in lm), n)} |")
        near = [(t == len(e.decisions) - 1 and e.failed)
                for e in lm for t, d in enumerate(e.decisions)
                if d.action == MOVE and 0.05 < d.p_hat < 0.15]
        calib_rows.append(f"| {m} | {len(near)} | {fmt_ci(sum(near), len(near))} |")
        for spec in shields:
            eps = play(env, spec, args.c, args.episodes)
            ran_out = [x for e in eps
                       if (x := exhaustion(e, args.c, shield_mode(spec))) is not None]
            seen, after = (np.mean([x[0] for x in ran_out]), np.mean([x[1] for x in ran_out])
                           ) if ran_out else (0.0, 0.0)
            shield_rows.append(
                f"| {m} | {spec} | {fmt_ci(sum(e.failed for e in eps), n)} | "
                f"{np.mean([e.ledger for e in eps]):.3f} | "
                f"{np.mean([sum(d.action == LOCALIZE for d in e.decisions) for e in eps]):.1f} | "
                f"{len(ran_out)} | {seen:.3f} | {after:.3f} |")
        print(f"{m} done", flush=True)

    print(f"\nL-M play (static:1), {args.episodes} episodes per map (seeds 0..{args.episodes - 1})")
    print("| map | floor_ahead at start | floor_lm at start | E max(c, floor): ahead / lm | "
          "ledger +- se | floor revised at fixes | failure [95%] |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(lm_rows))
    print(f"\nshields at c = {args.c:g}")
    print("| map | spec | failure [95%] | ledger | localizations | ran out | reserve there | "
          "risk spent after |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(shield_rows))
    print("\nstatic:1 moves with p_hat in (0.05, 0.15): how many failed")
    print("| map | moves | failed [95%] |")
    print("|---|---|---|")
    print("\n".join(calib_rows))


if __name__ == "__main__":
    main()
