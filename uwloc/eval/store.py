"""An evaluation's output folder: episodes appended as they finish, summaries written at the end.

``episodes.jsonl`` gets one line per finished episode, flushed at once, so an interrupted run
keeps what it finished and ``--resume`` runs only the rest. ``plan.json`` records what the
folder is for; resuming with a different plan is refused rather than mixing two experiments.
Summary files are written with :mod:`uwloc.atomic`, so a crash never leaves half a table.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.eval.plan import EvalPlan

EPISODES = "episodes.jsonl"
PLAN = "plan.json"


def csv_text(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _plan_cells(description: dict[str, Any]) -> Any:
    return json.loads(json.dumps(
        {k: description[k] for k in ("seed", "cells")}, sort_keys=True, default=str))


class ResultStore:
    """The folder ``out``: open it for a plan, append rows, read them back."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.episodes_path = self.out / EPISODES
        self._fh: io.TextIOWrapper | None = None

    @property
    def holds_rows(self) -> bool:
        """Whether an earlier run left episode rows here (``open`` refuses them unless told)."""
        return self.episodes_path.exists() and self.episodes_path.stat().st_size > 0

    def open(self, plan: EvalPlan, resume: bool, overwrite: bool = False
             ) -> list[dict[str, Any]]:
        """Prepare the folder and return the rows already finished (only with ``resume``)."""
        if self.out.exists() and not self.out.is_dir():
            raise UwlocError(f"--out {self.out} exists and is not a folder")
        description = plan.describe()
        have_rows = self.holds_rows
        done: list[dict[str, Any]] = []
        if resume and have_rows:
            plan_path = self.out / PLAN
            if plan_path.exists():
                old = json.loads(plan_path.read_text())
                if _plan_cells(old) != _plan_cells(description):
                    raise UwlocError(
                        f"--resume: {plan_path} was written for other planners, settings or "
                        "seeds; resume with the same arguments (only --episodes may grow) or "
                        "choose another --out"
                    )
            done = self._read_rows()
        elif have_rows and not overwrite:
            raise UwlocError(
                f"{self.episodes_path} already holds results; pass --resume to complete that "
                "run, --overwrite to start again, or choose another --out"
            )
        elif have_rows:
            self.episodes_path.unlink()
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out / PLAN, json.dumps(description, indent=2, default=str) + "\n")
        return done

    def _read_rows(self) -> list[dict[str, Any]]:
        """Rows of the episode log; a torn last line (a crash mid-write) is cut off."""
        raw = self.episodes_path.read_bytes()
        lines = raw.split(b"\n")
        rows = []
        for lineno, line in enumerate(lines[:-1], start=1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                raise UwlocError(f"{self.episodes_path}:{lineno}: not a JSON record; "
                                 "the log is damaged, remove the line or start again") from None
        if lines[-1]:  # no newline at the end: the last write did not complete
            with open(self.episodes_path, "r+b") as fh:
                fh.truncate(len(raw) - len(lines[-1]))
        return rows

    def append(self, rows: list[dict[str, Any]]) -> None:
        if self._fh is None:
            self._fh = open(self.episodes_path, "a")  # kept open while running
        for row in rows:
            self._fh.write(json.dumps(row, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
