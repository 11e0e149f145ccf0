"""Where training metrics go: the ``MetricsSink`` protocol and the run's own CSV files.

The CSV files are the primary record (``episodes.csv``, ``updates.csv``, ``evals.csv``), each
row flushed as it is written, so a crash loses no metrics. Other sinks (a Rerun training
recording) receive the same rows. A checkpoint remembers how many bytes of each CSV it covers,
so a resumed run first cuts off rows written after that checkpoint (a torn last row included)
and the files read as if the run had never stopped.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Protocol, runtime_checkable

EPISODE_FIELDS = ("episode", "return", "success", "failure", "timeout", "localizations", "steps",
                  "env_steps", "wall_time", "lambda", "success_rate", "failure_rate",
                  "localizations_mean", "greedy", "c_hat", "ledger")
UPDATE_FIELDS = ("update", "env_steps", "wall_time", "critic_loss", "actor_loss", "alpha_loss",
                 "cost_loss", "alpha", "entropy", "lambda", "q", "q_target", "q_cost",
                 "q_cost_start", "p_localize", "update_ms")
EVAL_FIELDS = ("eval", "env_steps", "wall_time", "episodes", "success_rate", "failure_rate",
               "failure_low", "failure_high", "localizations", "timeout_rate", "lambda",
               "feasible", "best")


@runtime_checkable
class MetricsSink(Protocol):
    """Receives training metrics (``uwloc.record.training.TrainingRecorder`` is one)."""

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None: ...

    def log_update(self, update: int, metrics: dict[str, float]) -> None: ...

    def log_eval(self, index: int, metrics: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class CsvLog:
    """Append-only CSV with a fixed header; ``offset`` is the byte length written so far."""

    def __init__(self, path: Path, fields: tuple[str, ...], truncate_to: int | None = None
                 ) -> None:
        self.path, self.fields = path, fields
        if truncate_to is not None and path.exists():
            with open(path, "r+b") as fh:
                fh.truncate(truncate_to)
        fresh = not path.exists() or path.stat().st_size == 0
        self._fh = open(path, "a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=fields, extrasaction="ignore")
        if fresh:
            self._writer.writeheader()

    def write(self, row: dict[str, object]) -> None:
        self._writer.writerow({k: _fmt(v) for k, v in row.items()})
        self._fh.flush()

    @property
    def offset(self) -> int:
        self._fh.flush()
        return self._fh.tell()

    def close(self) -> None:
        self._fh.close()


class CsvSink:
    """The run directory's CSV files as a :class:`MetricsSink`."""

    def __init__(self, run_dir: Path, offsets: dict[str, int] | None = None) -> None:
        offsets = offsets or {}
        self.logs = {
            name: CsvLog(run_dir / f"{name}.csv", fields, offsets.get(name))
            for name, fields in (("episodes", EPISODE_FIELDS), ("updates", UPDATE_FIELDS),
                                 ("evals", EVAL_FIELDS))
        }

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None:
        self.logs["episodes"].write({"episode": episode, **metrics})

    def log_update(self, update: int, metrics: dict[str, float]) -> None:
        self.logs["updates"].write({"update": update, **metrics})

    def log_eval(self, index: int, metrics: dict[str, float]) -> None:
        self.logs["evals"].write({"eval": index, **metrics})

    def offsets(self) -> dict[str, int]:
        return {name: log.offset for name, log in self.logs.items()}

    def close(self) -> None:
        for log in self.logs.values():
            log.close()


def _fmt(value: object) -> object:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, bool):
        return int(value)
    return value
