"""Reading an ``.rrd`` back into numpy with the installed Rerun SDK (``rerun.chunk``).

For analysis scripts and tests: which entities a recording holds, how many rows each has on a
timeline, and the values of one component, row by row, in time order. Needs only the SDK and
pyarrow (no DataFusion, no pandas).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from uwloc.errors import UwlocError


class Recording:
    """One recording store of an ``.rrd`` file, loaded into memory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise UwlocError(f"recording {str(self.path)!r} does not exist")
        try:
            reader = rr.chunk.RrdReader(self.path)
            entries = reader.recordings()
            store = reader.stream().collect()
        except Exception as exc:  # the reader raises several types for unreadable files
            raise UwlocError(f"recording {str(self.path)!r} cannot be read: {exc}") from None
        if not entries:
            raise UwlocError(f"{str(self.path)!r} holds no recording")
        self.application_id = entries[0].application_id
        self.recording_id = entries[0].recording_id
        self._chunks = [(c.entity_path.lstrip("/"), c.is_static, c.to_record_batch())
                        for c in store.stream()]

    def entities(self, static: bool | None = None) -> list[str]:
        """Entity paths (without the leading ``/``); ``static`` filters by kind."""
        return sorted({p for p, s, _ in self._chunks if static is None or s == static})

    def rows(self, entity: str, timeline: str = "step") -> int:
        """Number of temporal rows of an entity on ``timeline``."""
        return len(self.index(entity, timeline))

    def index(self, entity: str, timeline: str = "step") -> np.ndarray:
        """The ``timeline`` values of an entity's temporal rows, sorted."""
        return np.sort(np.concatenate([_index(b, timeline) for b in self._batches(entity)]
                                      or [np.zeros(0, np.int64)]))

    def column(self, entity: str, component: str, timeline: str = "step"
               ) -> tuple[np.ndarray, list[Any]]:
        """``(index, values)`` of a component (e.g. ``Scalars:scalars``) in time order.

        Each value is the row's batch: an (n, k) array for vector components (points,
        translations), a list of such arrays for line strips, (n,) for scalars, str lists for
        text.
        """
        index, values = [], []
        for batch in self._batches(entity):
            if component not in batch.schema.names:
                continue
            index.append(_index(batch, timeline))
            values.extend(_row_values(batch.column(component)))
        if not index:
            raise UwlocError(f"{self.path}: no {component!r} on entity {entity!r}")
        idx = np.concatenate(index)
        order = np.argsort(idx, kind="stable")
        return idx[order], [values[i] for i in order]

    def scalars(self, entity: str, timeline: str = "step") -> tuple[np.ndarray, np.ndarray]:
        """``(index, values)`` of a scalar series such as ``plots/risk/p_hat``."""
        index, values = self.column(entity, "Scalars:scalars", timeline)
        return index, np.array([v[0] if len(v) else np.nan for v in values], dtype=float)

    def static(self, entity: str, component: str) -> Any:
        """The static value of a component (for example ``Mesh3D:vertex_positions``)."""
        for path, is_static, batch in self._chunks:
            if path == entity and is_static and component in batch.schema.names:
                return _row_values(batch.column(component))[-1]
        raise UwlocError(f"{self.path}: no static {component!r} on entity {entity!r}")

    def properties(self, name: str) -> dict[str, Any]:
        """A recording property as a dict (``episode``: planner, map, seed, outcome, ...)."""
        entity = f"__properties/{name}"
        out: dict[str, Any] = {}
        for path, _, batch in self._chunks:
            if path == entity:
                for field in batch.schema.names:
                    if not field.startswith("rerun."):
                        value = _row_values(batch.column(field))[-1]
                        out[field] = value[0] if len(value) == 1 else value
        return out

    def views(self) -> list[tuple[str, str]]:
        """``(kind, origin)`` of every view in the file's default blueprint, e.g.
        ``("3D", "world")``; empty when the file carries no blueprint."""
        reader = rr.chunk.RrdReader(self.path)
        out = []
        for entry in reader.blueprints():
            for chunk in reader.stream(store=entry):
                batch = chunk.to_record_batch()
                if "ViewBlueprint:space_origin" in batch.schema.names:
                    kinds = batch.column("ViewBlueprint:class_identifier").to_pylist()
                    origins = batch.column("ViewBlueprint:space_origin").to_pylist()
                    out.extend((k[0], o[0].lstrip("/")) for k, o in zip(kinds, origins,
                                                                        strict=True))
        return sorted(out)

    def _batches(self, entity: str) -> list[pa.RecordBatch]:
        entity = entity.lstrip("/")
        return [b for p, s, b in self._chunks if p == entity and not s]


def _index(batch: pa.RecordBatch, timeline: str) -> np.ndarray:
    if timeline not in batch.schema.names:
        return np.zeros(0, dtype=np.int64)
    col = batch.column(timeline)
    if pa.types.is_duration(col.type):
        return col.cast(pa.int64()).to_numpy() / 1e9  # seconds
    return col.to_numpy()


def _row_values(column: pa.Array) -> list[Any]:
    """Each row of a component column (a list array) as numpy, see :func:`_as_numpy`."""
    return [_as_numpy(row.values) if row.values is not None else np.zeros(0) for row in column]


def _as_numpy(values: pa.Array) -> Any:
    """Vectors as (n, k) arrays, lists (line strips) as lists of those, text as str lists."""
    kind = values.type
    if pa.types.is_fixed_size_list(kind):
        return values.flatten().to_numpy(zero_copy_only=False).reshape(-1, kind.list_size)
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        return [_as_numpy(item.values) for item in values]
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return values.to_pylist()
    return values.to_numpy(zero_copy_only=False)
