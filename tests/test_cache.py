"""The in-memory memo: bounded, and one shared copy while anyone still holds an entry."""

from __future__ import annotations

from uwloc.cache import Memo


class Asset:
    def __init__(self, key: int) -> None:
        self.key = key


def test_keeps_the_most_recent_and_rebuilds_what_nobody_holds():
    built: list[int] = []
    memo: Memo[int, Asset] = Memo(2)

    def get(k: int) -> Asset:
        return memo.get(k, lambda: (built.append(k), Asset(k))[1])

    get(1), get(2), get(1), get(3)  # 2 is the least recently used: evicted and unreferenced
    assert len(memo) == 2 and built == [1, 2, 3]
    get(2)
    assert built == [1, 2, 3, 2]


def test_an_evicted_entry_still_held_elsewhere_is_shared_not_rebuilt():
    memo: Memo[int, Asset] = Memo(1)
    held = memo.get(1, lambda: Asset(1))
    memo.get(2, lambda: Asset(2))  # evicts 1 from the memo; `held` keeps it alive
    assert memo.get(1, lambda: Asset(-1)) is held


def test_values_without_weak_references_still_work():
    memo: Memo[str, int] = Memo(1)
    assert memo.get("a", lambda: 5) == 5 and memo.get("b", lambda: 6) == 6
    assert memo.get("a", lambda: 7) == 7
