"""Where expensive derived artefacts are cached: on disk (compiled scenes, collision fields)
and in memory (:class:`Memo`).

Caches are keyed by a hash of everything they derive from, so a stale entry is never read.
Entries are written with :mod:`uwloc.atomic`, so a crash never leaves a half-written one.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, Generic, TypeVar

CACHE_VERSION = "1"


def cache_dir() -> Path:
    """The cache root: ``$UWLOC_CACHE_DIR`` or ``~/.cache/uwloc``."""
    root = os.environ.get("UWLOC_CACHE_DIR")
    path = Path(root) if root else Path.home() / ".cache" / "uwloc"
    path.mkdir(parents=True, exist_ok=True)
    return path


def cache_key(**parts: Any) -> str:
    """A short stable hash of JSON-serialisable parts (plus the cache format version)."""
    blob = json.dumps({"v": CACHE_VERSION, **parts}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class Memo(Generic[K, V]):
    """A small in-memory cache that keeps the ``size`` most recently used entries.

    For artefacts keyed by a content hash (map assets, converted Rerun chunks, worker envs)
    whose arguments are not hashable themselves, so ``functools.lru_cache`` cannot key them.
    An evicted entry that is still alive elsewhere (an env holding a family member's assets)
    is handed out again rather than rebuilt, so envs in one process share one copy.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[K, V] = OrderedDict()
        self._alive: weakref.WeakValueDictionary[K, Any] = weakref.WeakValueDictionary()

    def get(self, key: K, build: Callable[[], V]) -> V:
        """The entry of ``key``, built by ``build()`` the first time (evicting the oldest)."""
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        value = self._alive.get(key)
        if value is None:
            value = build()
            with contextlib.suppress(TypeError):  # not every value can be weakly referenced
                self._alive[key] = value
        self._items[key] = value
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        self._items.clear()
        self._alive.clear()

    def __len__(self) -> int:
        return len(self._items)
