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


def add_env_args(parser: argparse.ArgumentParser, with_map: bool = True) -> None:
    """``--map`` (unless the command names its maps itself), ``--particles``, ``--max-steps``
    and repeatable ``--env KEY=VALUE`` overrides."""
    if with_map:
        parser.add_argument("--map", default="train",
                            help="map name (train, chesapeake, st_thomas) or path to a map file")
    parser.add_argument("--particles", type=int, default=100, help="particles in the filter")
    parser.add_argument("--max-steps", type=int, default=None, help="step limit per episode")
    parser.add_argument(
        "--env", action="append", default=[], metavar="KEY=VALUE",
        help="env config override, repeatable, e.g. --env world_fix.kind=pattern "
        "--env world_motion.forward_prob=0.7",
    )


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


def check_seed(seed: int, what: str = "--seed") -> int:
    """Episode seeds are non-negative (numpy and gymnasium refuse others)."""
    if seed < 0:
        raise UwlocError(f"{what} must be 0 or more, got {seed}")
    return seed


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
