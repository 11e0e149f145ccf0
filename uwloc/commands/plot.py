"""``uwloc plot episode``: a top-down PNG of one episode, like the paper's qualitative figure."""

from __future__ import annotations

import argparse

from uwloc.commands.common import show_help
from uwloc.commands.record import add_episode_args, episode_setup


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="pictures of episodes (PNG)",
                       description="Static pictures for papers and READMEs.")
    what = p.add_subparsers(dest="plot_command", metavar="WHAT")
    p.set_defaults(func=lambda args: show_help(p))
    ep = what.add_parser("episode", help="top-down map with the true and estimated paths",
                         description="Run one episode and draw the map (rock cross-sections at "
                         "cruise depth), the true path (blue), the estimated path and the "
                         "localization fixes (red), start and goal.")
    add_episode_args(ep, ".png")
    ep.set_defaults(func=run_episode_plot)


def run_episode_plot(args: argparse.Namespace) -> int:
    from uwloc.record.figures import episode_title, plot_episode

    env, planner = episode_setup(args, ".png")
    result = plot_episode(env, planner, args.seed, args.out)
    print(episode_title(result))
    print(f"wrote {args.out}")
    return 0
