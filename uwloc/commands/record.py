"""``uwloc record``: one episode of a planner as a Rerun ``.rrd`` (and optionally a PNG).

Open the file with ``rerun episode.rrd``; ``docs/recording.md`` says what is logged where.
"""

from __future__ import annotations

import argparse
from typing import Any

from uwloc.commands.common import (
    PLANNER_SPECS,
    add_env_args,
    check_at_least,
    check_writable,
    env_kwargs,
)


def add_episode_args(p: argparse.ArgumentParser, suffix: str) -> None:
    """The arguments that pick one episode (planner, map and env overrides, seed) and the
    ``--out`` file (ending in ``suffix``) it goes to."""
    p.add_argument("--planner", required=True, metavar="NAME_OR_CHECKPOINT",
                   help=f"planner spec: {PLANNER_SPECS}")
    add_env_args(p)
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--out", default=f"episode{suffix}", metavar=f"FILE{suffix}",
                   help=f"file to write (default episode{suffix})")


def episode_setup(args: argparse.Namespace, suffix: str) -> tuple[Any, Any]:
    """The env and planner the episode arguments describe, once ``--out`` is known to be
    writable (before the episode, not after)."""
    from uwloc.planners.base import make_planner
    from uwloc.record.files import output_path
    from uwloc.sim.env import LocalizeEnv

    output_path(check_writable(args.out, "--out"), suffix, "--out")
    check_at_least(args.seed, 0, "--seed")
    env = LocalizeEnv(**env_kwargs(args))
    return env, make_planner(args.planner, env_config=env.config, env=env)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record one episode as a Rerun .rrd file",
                       description="Run one episode and write everything it did (scene, true "
                       "and believed poses, particles, paths, surfacings, risk features) to a "
                       "Rerun recording; open it with `rerun FILE.rrd`.")
    add_episode_args(p, ".rrd")
    p.add_argument("--png", default=None, metavar="FILE.png",
                   help="also write the top-down picture of the same episode")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uwloc.record.episode import record_episode
    from uwloc.record.figures import episode_title, save_episode_figure
    from uwloc.record.files import output_path
    from uwloc.record.trace import EpisodeTrace

    png = output_path(check_writable(args.png, "--png"), ".png", "--png") if args.png else None
    env, planner = episode_setup(args, ".rrd")
    trace = EpisodeTrace(planner)
    result = record_episode(env, planner, args.seed, args.out, trace=trace)
    print(f"{episode_title(result)}")
    print(f"wrote {args.out}  (open it with: rerun {args.out})")
    if png is not None:
        save_episode_figure(trace, env, png, title=episode_title(result))
        print(f"wrote {png}")
    return 0
