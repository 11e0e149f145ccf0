"""Arguments shared by several subcommands (map, env overrides, seeds) and the checks on them
that must pass before any work starts."""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

from uwloc.config import parse_override
from uwloc.errors import UwlocError
from uwloc.eval.plan import DEFAULT_C_HAT

# What a planner spec or a map argument may be, said once for every subcommand's help.
PLANNER_SPECS = ("riskrl[:c=0.2,shield=1,skip=0.002], riskrl:paper, "
                 "riskrl:name=priced,c=0.2,calibrate=map, baserl, ctp:c=0.2, "
                 "sched:c=0.2[,vs=ctp], bp:2,c=0.2, tp:0.02, m2xl, m3xl, static:K, "
                 "ccpomcp[:sims=N], never, always, or a checkpoint path")
MAP_FORMS = ("train, chesapeake, st_thomas, a generated map gen:N or family gen:A-B, or a "
             "map file")


def add_env_args(parser: argparse.ArgumentParser, with_map: bool = True) -> None:
    """``--map`` (unless the command names its maps itself), ``--particles``, ``--max-steps``
    and repeatable ``--env KEY=VALUE`` overrides."""
    if with_map:
        parser.add_argument("--map", default="train",
                            help=f"map: {MAP_FORMS}")
    parser.add_argument("--particles", type=int, default=100, help="particles in the filter")
    parser.add_argument("--max-steps", type=int, default=None, help="step limit per episode")
    parser.add_argument(
        "--env", action="append", default=[], metavar="KEY=VALUE",
        help="env config override, repeatable, e.g. --env world_fix.kind=pattern "
        "--env world_motion.forward_prob=0.7",
    )


def add_eval_args(parser: argparse.ArgumentParser, planners: str | None, episodes: int,
                  out: str | None, out_help: str = "output folder") -> None:
    """What every evaluation takes (``uwloc eval`` and the experiment scripts): ``--planners``
    (unless ``planners`` is None), episodes, seeds and budget, the env arguments but ``--map``,
    the output folder and how to run (workers, Ray, resume)."""
    if planners is not None:
        parser.add_argument("--planners", default=planners,
                            help=f"comma-separated planner specs: {PLANNER_SPECS} "
                            f"(default: {planners})")
    parser.add_argument("--episodes", type=int, default=episodes,
                        help="episodes per planner and map")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of episode 0 (then seed+1, ...)")
    parser.add_argument("--c-hat", type=float, default=DEFAULT_C_HAT,
                        help="failure budget the risk-constraint column is judged against")
    add_env_args(parser, with_map=False)
    parser.add_argument("--out", default=out, help=out_help)
    parser.add_argument("--resume", action="store_true",
                        help="complete the run in --out, skipping finished episodes")
    parser.add_argument("--overwrite", action="store_true",
                        help="discard earlier results in --out")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local worker processes (default: all cores)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="local process pool, or Ray tasks (pip install 'uwloc[ray]')")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (e.g. auto or ray://host:10001); default: "
                        "start a local Ray instance")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def split_specs(text: str, what: str) -> list[str]:
    """Comma-separated specs; a ``k=v`` piece belongs to the planner before it, so
    ``ccpomcp:sims=500,depth=30,m3xl`` is two planners."""
    items: list[str] = []
    for piece in (t.strip() for t in text.split(",")):
        if not piece:
            continue
        if "=" in piece and ":" not in piece and items and ":" in items[-1]:
            items[-1] = f"{items[-1]},{piece}"
        else:
            items.append(piece)
    if not items:
        raise UwlocError(f"{what} is empty")
    return items


def show_help(parser: argparse.ArgumentParser) -> int:
    """What a command group does without its action: its help, exit status 2."""
    parser.print_help()
    return 2


def env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Env keyword configuration from the shared arguments (dotted overrides nested)."""
    kwargs: dict[str, Any] = {"n_particles": args.particles}
    if getattr(args, "map", None) is not None:
        kwargs["map"] = args.map
    if args.max_steps is not None:
        kwargs["max_steps"] = args.max_steps
    for text in args.env:
        key, value = parse_override(text)
        node = kwargs
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return kwargs


def check_at_least(value: int, low: int, what: str) -> int:
    """A count or a seed as given, refused below ``low`` (seeds: 0, as numpy and gymnasium)."""
    if value < low:
        raise UwlocError(f"{what} must be at least {low}, got {value}")
    return value


def check_writable(path: str | Path, what: str = "--out", folder: bool = False) -> Path:
    """Fail now, in one line, when ``path`` cannot be written, rather than after the work.

    ``folder``: ``path`` is a folder that files go into (it may not exist yet); otherwise it
    is a file. Nothing is left behind: the nearest existing folder on the way is probed by
    creating and removing a temporary file, which catches read-only folders and file systems
    as well as a path that runs through a regular file.
    """
    target = Path(path)
    if folder and target.exists() and not target.is_dir():
        raise UwlocError(f"{what} {target}: exists and is not a folder")
    if not folder and target.is_dir():
        raise UwlocError(f"{what} {target}: is a folder, not a file")
    base = target if folder else target.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise UwlocError(f"{what} {target}: cannot be written, {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".uwloc-write-check-")
    except OSError as exc:
        raise UwlocError(f"{what} {target}: cannot write in {base} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    return target
