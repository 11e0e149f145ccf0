"""The reserved seed ranges of generated maps: training, validation and test, in one place.

A planner is judged on worlds it has not seen. Training draws its maps from
:data:`TRAIN_MAP_SEEDS`; everything a run selects on (checkpoints, hyper-parameters, thresholds)
is measured on :data:`VALIDATION_MAP_SEEDS`; :data:`TEST_MAP_SEEDS` are for final figures only,
never for training or selection. The shipped maps (``train``, the harbours) stay what they are:
``train`` is the paper's training map, the harbours are held out like test maps.
"""

from __future__ import annotations

from uwloc.errors import UwlocError
from uwloc.sim.maps import GEN_PREFIX, family_members

TRAIN_MAP_SEEDS = range(0, 1000)
VALIDATION_MAP_SEEDS = range(1000, 2000)
TEST_MAP_SEEDS = range(2000, 3000)
SPLITS = {"train": TRAIN_MAP_SEEDS, "validation": VALIDATION_MAP_SEEDS, "test": TEST_MAP_SEEDS}
HELD_OUT_MAPS = frozenset({"chesapeake", "st_thomas"})


def family(split: str, count: int | None = None) -> str:
    """The map name of a split's first ``count`` seeds (all of them by default), e.g.
    ``family("test", 10) == "gen:2000-2009"``."""
    if split not in SPLITS:
        raise UwlocError(f"unknown seed split {split!r}; choose one of {', '.join(SPLITS)}")
    seeds = SPLITS[split]
    n = len(seeds) if count is None else count
    if not 1 <= n <= len(seeds):
        raise UwlocError(f"{split} split holds {len(seeds)} map seeds, asked for {n}")
    return f"{GEN_PREFIX}{seeds.start}-{seeds.start + n - 1}"


def _seeds(map_name: str) -> list[int]:
    members = family_members(map_name)
    return [int(m[len(GEN_PREFIX):]) for m in members if m.startswith(GEN_PREFIX)]


def split_of(map_name: str) -> str | None:
    """``train``, ``validation`` or ``test`` for a generated map or family wholly inside one
    split, ``mixed`` across splits, ``unreserved`` beyond them; None for a map file or a
    shipped map."""
    seeds = _seeds(map_name)
    if not seeds:
        return None
    found = {name for name, reserved in SPLITS.items() if any(s in reserved for s in seeds)}
    if not found:
        return "unreserved"
    return found.pop() if len(found) == 1 and all(
        any(s in r for r in SPLITS.values()) for s in seeds) else "mixed"


def check_not_held_out(map_name: str, purpose: str) -> None:
    """Refuse test maps (and the harbours) for training or selection (``purpose``)."""
    held = map_name in HELD_OUT_MAPS or any(s in TEST_MAP_SEEDS for s in _seeds(map_name))
    if held:
        raise UwlocError(f"{map_name!r} holds test worlds, which are never used for {purpose}; "
                         f"use {family('train', 64)} (training) or {family('validation', 16)} "
                         "(selection)")
