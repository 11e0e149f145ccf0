"""Arguments shared by the experiment scripts in ``scripts/``, so each script stays a few lines.

Scripts print a UwlocError's message and exit 2, like the CLI.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uwloc.commands.common import add_eval_args, env_kwargs, split_specs
from uwloc.errors import UwlocError
from uwloc.eval.evaluate import EvalReport
from uwloc.eval.experiments import RunOptions


def experiment_parser(description: str, out: str, episodes: int,
                      planners: str | None = "riskrl,baserl,m2xl,m3xl,tp:0.02"
                      ) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    add_eval_args(p, planners, episodes, out)
    return p


def options(args: argparse.Namespace, sub: str | None = None) -> RunOptions:
    out = Path(args.out) / sub if sub else Path(args.out)
    return RunOptions(out, args.workers, args.backend, args.address, args.resume,
                      args.overwrite, not args.quiet)


def planners(args: argparse.Namespace) -> list[str]:
    """The planner specs of ``--planners`` (split as ``uwloc eval`` splits them)."""
    return split_specs(args.planners, "--planners")


def env(args: argparse.Namespace) -> dict[str, Any]:
    """Env keyword configuration of ``--particles``, ``--max-steps`` and ``--env``."""
    return env_kwargs(args)


def show(report: EvalReport) -> None:
    """The table and where everything went."""
    print(report.table)
    print(f"{report.ran} episodes run in {report.wall_s:.1f} s; results in {report.out}/")
    for path in report.files:
        print(f"  {path}")


def script_main(body: Callable[[], object]) -> None:
    """Run ``body``; a user error prints its message and exits 2, without a traceback."""
    try:
        body()
    except UwlocError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted; rerun with --resume to complete", file=sys.stderr)
        sys.exit(130)
