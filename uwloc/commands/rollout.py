"""``uwloc rollout``: run one planner on one map and print its metrics.

``--json`` prints one object; everything in it but ``timing`` (measured decision latency) is
the same for the same arguments and seed. A planner that acts on observations alone plays up to
16 episodes at once on the vector env (the same episodes; the latency is then each env's share
of a batched call, ``timing.decision_ms_shared`` envs per call); ``--per-episode`` plays them
one by one, each decision timed alone.
"""

from __future__ import annotations

import argparse
import json

from uwloc.commands.common import PLANNER_SPECS, add_env_args, check_at_least, env_kwargs

# what --json keeps under "timing"
TIMING_KEYS = ("decision_ms_median", "decision_ms_p99", "decision_ms_shared")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rollout", help="run a planner for some episodes and print metrics",
                       description="Run a planner on a map for some episodes.")
    p.add_argument("--planner", default="m3xl", help=f"planner spec: {PLANNER_SPECS}")
    add_env_args(p)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="first episode seed (then seed+1, ...)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (identical for the same seed, apart from the "
                   "measured latencies under 'timing')")
    p.add_argument("--per-episode", action="store_true",
                   help="play the episodes one by one, each decision timed alone (by default "
                   "a planner acting on observations alone plays up to 16 at once on the "
                   "vector env: the same episodes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uwloc.eval.metrics import STALL_TIMEOUT_RATE, ledger, stalls
    from uwloc.eval.rollout import BATCH_ENVS, run_episodes, summarize
    from uwloc.planners.base import make_batch, make_planner
    from uwloc.sim.env import LocalizeEnv

    check_at_least(args.episodes, 1, "--episodes")
    check_at_least(args.seed, 0, "--seed")
    kwargs = env_kwargs(args)
    env = LocalizeEnv(**kwargs)
    planner = make_planner(args.planner, env_config=env.config, env=env)
    batch = None
    if not args.per_episode and args.episodes > 1:
        batch = make_batch(args.planner, min(BATCH_ENVS, args.episodes),
                           env_config=env.config, env=env)
    results = run_episodes(env, planner, range(args.seed, args.seed + args.episodes),
                           progress=not args.json, batch=batch)
    summary = summarize(results)
    summary.update(ledger([r.risk_spent for r in results], [bool(r.failure) for r in results]))
    summary["stalls"] = stalls(summary["timeout_rate"])
    if args.json:
        timing = {key: summary.pop(key) for key in TIMING_KEYS}
        print(json.dumps({**summary, "timing": timing}))
        return 0
    print(f"planner {planner.name} on {env.map.name}: {summary['episodes']} episodes")
    print(f"  success rate      {summary['success_rate']:.3f}")
    print(f"  failure rate      {summary['failure_rate']:.3f}  {summary['failure_reasons']}")
    flag = "  (disagree beyond the paired 95% interval)" if summary["ledger_flag"] != "ok" else ""
    print(f"  predicted failure {summary['predicted_failure_rate']:.3f}  "
          f"(the ledger: mean p_hat summed over the moves){flag}")
    print(f"  timeout rate      {summary['timeout_rate']:.3f}")
    if summary["stalls"]:
        print(f"  warning: more than {100 * STALL_TIMEOUT_RATE:g}% of episodes timed out: the "
              "planner stalls (a policy that never arrives is not feasible)")
    print(f"  localizations     {summary['mean_localizations']:.2f} "
          f"(sd {summary['std_localizations']:.2f})")
    print(f"  steps             {summary['mean_steps']:.1f}")
    shared = summary["decision_ms_shared"]
    how = (f" (each env's share of batched calls for {shared:.1f} envs; --per-episode times "
           f"each alone)" if shared > 1 else "")
    print(f"  decision latency  median {summary['decision_ms_median']:.4f} ms, "
          f"p99 {summary['decision_ms_p99']:.4f} ms{how}")
    return 0
