"""The reserved seed ranges of generated maps: training, validation and test, in one place.

A planner is judged on worlds it has not seen. Training draws its maps from
:data:`TRAIN_MAP_SEEDS`; everything a run selects on (checkpoints, hyper-parameters, thresholds)
is measured on :data:`VALIDATION_MAP_SEEDS`; :data:`TEST_MAP_SEEDS` are for final figures only,
never for training or selection. The shipped maps (``train``, the harbours) stay what they are:
``train`` is the paper's training map, the harbours are held out like test maps.

A shared leaf (no simulator import), so ``uwloc.rl`` guards its configs with the same ranges;
it also reads generated map names (``gen:7``, ``gen:0-63``), which :mod:`uwloc.sim.maps` uses.
"""

from __future__ import annotations

import re

from uwloc.errors import UwlocError

TRAIN_MAP_SEEDS = range(0, 1000)
VALIDATION_MAP_SEEDS = range(1000, 2000)
TEST_MAP_SEEDS = range(2000, 3000)
SPLITS = {"train": TRAIN_MAP_SEEDS, "validation": VALIDATION_MAP_SEEDS, "test": TEST_MAP_SEEDS}
HELD_OUT_MAPS = frozenset({"chesapeake", "st_thomas"})
GEN_PREFIX = "gen:"
_GEN_RANGE = re.compile(r"^gen:(\d+)(?:-(\d+))?$")


def gen_seeds(name: str) -> range | None:
    """The generator seeds behind a map name: ``gen:7`` -> 7..7, ``gen:0-63`` -> 0..63; None
    for any other name (a shipped map, a file)."""
    text = str(name)
    if not text.startswith(GEN_PREFIX):
        return None
    match = _GEN_RANGE.match(text)
    if match is None:
        raise UwlocError(f"bad generated map name {text!r}: use gen:SEED (gen:7) or a family "
                         "gen:FIRST-LAST (gen:0-63)")
    first = int(match.group(1))
    last = int(match.group(2)) if match.group(2) is not None else first
    if last < first:
        raise UwlocError(f"{text!r}: the family's last seed {last} is below its first {first}")
    return range(first, last + 1)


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


def _overlaps(a: range, b: range) -> bool:
    return a.start < b.stop and b.start < a.stop


def split_of(map_name: str) -> str | None:
    """``train``, ``validation`` or ``test`` for a generated map or family wholly inside one
    split, ``mixed`` across splits, ``unreserved`` beyond them; None for a map file or a
    shipped map."""
    seeds = gen_seeds(map_name)
    if seeds is None:
        return None
    found = [name for name, reserved in SPLITS.items() if _overlaps(seeds, reserved)]
    if not found:
        return "unreserved"
    inside = seeds.start >= TRAIN_MAP_SEEDS.start and seeds.stop <= TEST_MAP_SEEDS.stop
    return found[0] if len(found) == 1 and inside else "mixed"


def check_not_held_out(map_name: str, purpose: str) -> None:
    """Refuse test maps (and the harbours, by name or file, any case) for training or
    selection (``purpose``)."""
    stem = str(map_name).strip().lower().rsplit("/", 1)[-1].removesuffix(".txt")
    seeds = gen_seeds(str(map_name).strip())
    if stem in HELD_OUT_MAPS or (seeds is not None and _overlaps(seeds, TEST_MAP_SEEDS)):
        raise UwlocError(f"{map_name!r} is a test map (the harbours and "
                         f"{family('test')} hold test worlds), never used for {purpose}; use "
                         f"{family('train', 64)} (training) or {family('validation', 16)} "
                         "(selection)")
