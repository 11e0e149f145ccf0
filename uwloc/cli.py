"""The ``uwloc`` command: parses arguments and delegates to one module per subcommand.

Each module in ``uwloc.commands`` defines ``add_parser(subparsers)`` (which sets ``func`` on its
parser) and may import heavy rooms lazily inside ``func``. User errors raise ``UwlocError``:
the message is printed and the exit status is 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from uwloc.errors import UwlocError

SUBCOMMANDS = ("rollout", "maps", "train", "eval", "record", "plot")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uwloc",
        description="When should an underwater robot surface to localize? "
        "Train, run and compare high-level planners (RiskRL, BaseRL, heuristics, CC-POMCP).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"uwloc.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        result = args.func(args)
    except UwlocError as exc:
        print(f"uwloc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uwloc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        sys.stderr.close()
        return 0
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
