"""A training run as a Rerun ``.rrd``: every numeric metric the trainer reports, as a series.

The trainer owns what it measures; this only files it. ``log_episode`` metrics go under
``episode/<key>`` and ``log_update`` metrics under ``update/<key>``, each on its own timeline,
and every row also carries the other timeline at its latest value, so losses can be plotted
against episodes and returns against updates; ``log_eval`` (the held-out screenings) goes
under ``eval/<key>`` at both timelines' latest values. Keys with ``/`` become nested entities
(``loss/actor`` -> ``update/loss/actor``). Optionally the recorder adds windowed rates: for an
episode key in ``rate_keys`` (0/1 values such as ``success``) it also logs
``episode/<key>_rate``, the mean over the last ``window`` episodes, unless the trainer already
sends that key itself.

The file is streamed while training runs (``rerun runs/NAME/train.rrd`` shows it as it grows)
and is complete after :meth:`close`.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from types import TracebackType

import rerun as rr

from uwloc.errors import UwlocError
from uwloc.record import entities as E
from uwloc.record import streams
from uwloc.record.blueprint import training_blueprint
from uwloc.record.files import output_path

DEFAULT_RATE_KEYS = ("success", "failure", "timeout")
EVAL_ROOT = "eval"  # held-out screenings, logged at the episode and update they came after


class TrainingRecorder:
    """A :class:`uwloc.rl.metrics.MetricsSink`: ``log_episode``, ``log_update``,
    ``log_eval``, ``close``."""

    def __init__(self, path: str | Path, window: int = 100,
                 rate_keys: tuple[str, ...] = DEFAULT_RATE_KEYS, name: str = "") -> None:
        if window < 1:
            raise UwlocError(f"TrainingRecorder window must be at least 1, got {window}")
        self.path = output_path(path, ".rrd", "training recording")
        self.window = window
        self.rate_keys = rate_keys
        self._recent: dict[str, deque[float]] = {k: deque(maxlen=window) for k in rate_keys}
        self._episode = 0
        self._update = 0
        self._closed = False
        self._rec = streams.open_file(E.TRAINING_APP, self.path, training_blueprint())
        if name:
            self._rec.send_recording_name(name)

    def log_episode(self, episode: int, metrics: dict[str, float]) -> None:
        """Metrics of one finished training episode (return, success, localizations, ...)."""
        self._episode = int(episode)
        values = _numeric(metrics)
        for key in self.rate_keys:
            if key in values and f"{key}_rate" not in values:
                self._recent[key].append(values[key])
                values[f"{key}_rate"] = sum(self._recent[key]) / len(self._recent[key])
        self._log(E.EPISODE, values)

    def log_update(self, update: int, metrics: dict[str, float]) -> None:
        """Metrics of one gradient update (losses, lambda, temperature, ...)."""
        self._update = int(update)
        self._log(E.UPDATE, _numeric(metrics))

    def log_eval(self, index: int, metrics: dict[str, float]) -> None:
        """Metrics of one held-out screening (failure rate, localizations, lambda, ...)."""
        self._log(EVAL_ROOT, {"index": float(index), **_numeric(metrics)})

    def close(self) -> None:
        """Flush and finish the file; later calls do nothing."""
        if self._closed:
            return
        self._closed = True
        streams.close(self._rec)
        del self._rec
        streams.sweep()

    def __enter__(self) -> TrainingRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _log(self, root: str, values: dict[str, float]) -> None:
        if self._closed:
            raise UwlocError(f"training recording {str(self.path)!r} is already closed")
        rec = self._rec
        rec.set_time(E.EPISODE, sequence=self._episode)
        rec.set_time(E.UPDATE, sequence=self._update)
        for key, value in values.items():
            rec.log(f"{root}/{_entity(key)}", rr.Scalars(value))


def _numeric(metrics: dict[str, float]) -> dict[str, float]:
    """The numeric entries as floats: numbers, bools, 0-d arrays and tensors; strings, None
    and arrays with elements are skipped (they are not one series)."""
    out = {}
    for key, value in metrics.items():
        if value is None or isinstance(value, (str, bytes)) or getattr(value, "ndim", 0) != 0:
            continue
        try:
            out[str(key)] = float(value)
        except (TypeError, ValueError):
            continue
    return out


def _entity(key: str) -> str:
    """A metric key as an entity path: ``/`` nests, every part is escaped."""
    parts = [p for p in key.split("/") if p]
    return "/".join(rr.escape_entity_path_part(p) for p in parts) or "_"
