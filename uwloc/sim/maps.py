"""Map files: the authoring format of the one geometry.

A map is a text grid, one character per cell: ``#`` rock or land, ``W`` wall (rock), ``.`` open
water, ``S`` start and ``G`` goal (both open water, optional). Optional header lines before the
grid start with ``;`` and set ``key = value`` metadata::

    ; name = train
    ; cell_size = 10.0      # metres per cell
    ; cruise_depth = -5.0   # z of the vehicle while submerged (sea surface is z = 0)
    ; seabed_depth = -15.0
    ; rock_seed = 0         # seeds the rock meshes built from the grid

Generated maps are taken by name wherever a map is: ``gen:7`` is the map of generator seed 7
(:mod:`uwloc.sim.mapgen`), and ``gen:0-63`` is a *family*: each episode plays the member chosen
by its episode seed (:func:`member_index`), so paired seeds stay paired across planners.

Row 0 of the grid is the northern edge. A cell (row, col) has its centre at
``x = (col + 0.5) * cell_size`` (east) and ``y = (rows - row - 0.5) * cell_size`` (north).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage

from uwloc.errors import UwlocError
from uwloc.seeds import GEN_PREFIX, gen_seeds

MAPS_DIR = Path(__file__).resolve().parent.parent / "assets" / "maps"
ROCK_CHARS = frozenset("#W")
WATER_CHARS = frozenset(".SG")
HEADER_DEFAULTS: dict[str, float | int | str] = {
    "name": "",
    "cell_size": 10.0,
    "cruise_depth": -5.0,
    "seabed_depth": -15.0,
    "rock_seed": 0,
}

Cell = tuple[int, int]
MAX_FAMILY = 4096  # members; a family's assets are built per member, this bounds a typo


@dataclass(frozen=True)
class GridMap:
    """A validated map: rock mask, metadata and optional fixed start and goal cells."""

    name: str
    source: str
    rock: np.ndarray = field(repr=False)  # bool (rows, cols), True where rock or wall
    cell_size: float = 10.0
    cruise_depth: float = -5.0
    seabed_depth: float = -15.0
    rock_seed: int = 0
    start: Cell | None = None
    goal: Cell | None = None
    text: str = field(default="", repr=False)  # the canonical grid text, for cache keys

    @property
    def shape(self) -> tuple[int, int]:
        return self.rock.shape  # type: ignore[return-value]

    @property
    def water(self) -> np.ndarray:
        return ~self.rock

    @property
    def size_m(self) -> tuple[float, float]:
        """Extent (width east, height north) in metres."""
        rows, cols = self.shape
        return cols * self.cell_size, rows * self.cell_size

    def cell_center(self, cell: Cell) -> np.ndarray:
        row, col = cell
        rows = self.shape[0]
        return np.array([(col + 0.5) * self.cell_size, (rows - row - 0.5) * self.cell_size])

    def cell_centers(self, rows_cols: np.ndarray) -> np.ndarray:
        """Centres (n, 2) of cells given as an (n, 2) integer array of (row, col)."""
        rc = np.asarray(rows_cols)
        x = (rc[:, 1] + 0.5) * self.cell_size
        y = (self.shape[0] - rc[:, 0] - 0.5) * self.cell_size
        return np.stack([x, y], axis=1)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer (row, col) of points (..., 2); may fall outside the grid."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor(xy[..., 0] / self.cell_size).astype(np.int64)
        row = self.shape[0] - 1 - np.floor(xy[..., 1] / self.cell_size).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def in_bounds(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        w, h = self.size_m
        return (xy[..., 0] >= 0) & (xy[..., 0] <= w) & (xy[..., 1] >= 0) & (xy[..., 1] <= h)

    def is_water(self, cell: Cell) -> bool:
        row, col = cell
        rows, cols = self.shape
        return 0 <= row < rows and 0 <= col < cols and not self.rock[row, col]

    def components(self) -> np.ndarray:
        """Label array of 4-connected water bodies (0 = rock).

        4-connectivity equals 8-connectivity without corner cutting, which is how the
        navigator moves, so two cells share a label exactly when a path joins them.
        """
        labels, _ = ndimage.label(self.water)
        return labels

    def main_component(self) -> np.ndarray:
        """Mask of the largest water body: where random starts and goals are drawn."""
        labels = self.components()
        counts = np.bincount(labels.ravel())
        counts[0] = 0
        return labels == int(np.argmax(counts))

    def with_task(self, start: Cell | None, goal: Cell | None) -> GridMap:
        """This map with another fixed start and goal, validated."""
        from dataclasses import replace

        new = replace(self, start=start, goal=goal)
        _validate_task(new)
        return new


def available_maps() -> list[str]:
    """Names of the maps shipped in ``uwloc/assets/maps``."""
    return sorted(p.stem for p in MAPS_DIR.glob("*.txt"))


def load_map(name_or_path: str | Path) -> GridMap:
    """Load a shipped map by name (``train``, ``chesapeake``, ``st_thomas``), a generated one
    (``gen:7``) or any map file. A family (``gen:0-63``) is not one map: see
    :func:`family_members`."""
    text = str(name_or_path)
    if text.startswith(GEN_PREFIX):
        members = family_members(text)
        if len(members) > 1:
            raise UwlocError(f"{text!r} is a family of {len(members)} maps, not one map; "
                             f"name a member such as {members[0]!r}")
        return _generated(int(members[0][len(GEN_PREFIX):]))
    text_path = Path(name_or_path)
    if not text_path.suffix and not text_path.exists():
        shipped = MAPS_DIR / f"{name_or_path}.txt"
        if not shipped.exists():
            raise UwlocError(
                f"unknown map {str(name_or_path)!r}: not a shipped map "
                f"({', '.join(available_maps())}), not gen:SEED and no such file"
            )
        text_path = shipped
    if not text_path.exists():
        raise UwlocError(f"map file not found: {text_path}")
    if text_path.is_dir():
        raise UwlocError(f"{text_path}: is a folder, not a map file")
    try:
        text = text_path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UwlocError(f"{text_path}: not a map text file (byte offset {exc.start} is not "
                         "UTF-8 text); a map is a grid of '#', 'W', '.', 'S' and 'G'") from None
    return parse_map(text, source=str(text_path))


def family_members(name: str) -> tuple[str, ...]:
    """The map names behind a map reference: ``gen:0-3`` -> ``gen:0 .. gen:3``; any other
    name (a shipped map, a file, ``gen:7``) is a family of one."""
    seeds = gen_seeds(name)
    if seeds is None:
        return (str(name),)
    if len(seeds) > MAX_FAMILY:
        raise UwlocError(f"{name!r}: {len(seeds)} maps; a family holds at most {MAX_FAMILY}")
    return tuple(f"{GEN_PREFIX}{s}" for s in seeds)


def member_index(size: int, seed: int | None, rng: np.random.Generator) -> int:
    """Which member of a family of ``size`` an episode plays: ``seed mod size`` when seeded (so
    consecutive seeds visit every member in turn and paired seeds meet the same map), else a
    draw from the env's generator."""
    if seed is not None:
        return int(seed) % size
    return int(rng.integers(size))


def check_map_name(name: str) -> None:
    """Fail fast on a map reference that cannot load (a family checks its first member)."""
    load_map(family_members(name)[0])


@lru_cache(maxsize=256)
def _generated(seed: int) -> GridMap:
    from uwloc.sim.mapgen import generate_map

    return generate_map(seed)


def parse_map(text: str, source: str = "<string>") -> GridMap:
    """Parse and validate map text; errors name ``source``, line and column."""
    meta: dict[str, float | int | str] = dict(HEADER_DEFAULTS)
    rows: list[tuple[int, str]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r\n").rstrip()
        if not line:
            if rows:
                rows.append((lineno, ""))  # a blank line inside the grid is an error below
            continue
        if line.startswith(";"):
            if rows:
                raise UwlocError(f"{source}:{lineno}: header line after the grid started")
            _parse_header_line(line, lineno, source, meta)
            continue
        rows.append((lineno, line))
    while rows and rows[-1][1] == "":
        rows.pop()
    if not rows:
        raise UwlocError(f"{source}: the map has no grid rows")

    width = len(rows[0][1])
    start: Cell | None = None
    goal: Cell | None = None
    rock = np.zeros((len(rows), width), dtype=bool)
    for r, (lineno, line) in enumerate(rows):
        if len(line) != width:
            raise UwlocError(
                f"{source}:{lineno}: ragged row: {len(line)} columns, expected {width} "
                f"(as on line {rows[0][0]})"
            )
        for c, ch in enumerate(line):
            if ch in ROCK_CHARS:
                rock[r, c] = True
            elif ch in WATER_CHARS:
                if ch in "SG":
                    prev = start if ch == "S" else goal
                    if prev is not None:
                        raise UwlocError(
                            f"{source}:{lineno}:{c + 1}: a second {ch!r} cell "
                            f"(the first is at row {prev[0]}, column {prev[1]})"
                        )
                    if ch == "S":
                        start = (r, c)
                    else:
                        goal = (r, c)
            else:
                raise UwlocError(
                    f"{source}:{lineno}:{c + 1}: unknown character {ch!r} "
                    "(use '#' rock, 'W' wall, '.' water, 'S' start, 'G' goal)"
                )
    if not (~rock).any():
        raise UwlocError(f"{source}: the map has no open water ('.', 'S' or 'G' cells)")

    name = str(meta["name"]) or Path(source).stem
    grid_text = "\n".join(line for _, line in rows).replace("S", ".").replace("G", ".")
    gmap = GridMap(
        name=name,
        source=source,
        rock=rock,
        cell_size=float(meta["cell_size"]),
        cruise_depth=float(meta["cruise_depth"]),
        seabed_depth=float(meta["seabed_depth"]),
        rock_seed=int(meta["rock_seed"]),
        start=start,
        goal=goal,
        text=grid_text,
    )
    _validate_geometry(gmap)
    _validate_task(gmap, line_of_row={r: ln for r, (ln, _) in enumerate(rows)})
    return gmap


def format_map(gmap: GridMap) -> str:
    """Map text (header and grid) that ``parse_map`` reads back to an equal map."""
    lines = [
        f"; name = {gmap.name}",
        f"; cell_size = {gmap.cell_size:g}",
        f"; cruise_depth = {gmap.cruise_depth:g}",
        f"; seabed_depth = {gmap.seabed_depth:g}",
        f"; rock_seed = {gmap.rock_seed}",
    ]
    grid = np.where(gmap.rock, "#", ".").astype("<U1")
    if gmap.start is not None:
        grid[gmap.start] = "S"
    if gmap.goal is not None:
        grid[gmap.goal] = "G"
    lines += ["".join(row) for row in grid]
    return "\n".join(lines) + "\n"


def _parse_header_line(
    line: str, lineno: int, source: str, meta: dict[str, float | int | str]
) -> None:
    body = line[1:].split("#", 1)[0].strip()
    if not body:
        return  # a plain comment
    if "=" not in body:
        raise UwlocError(f"{source}:{lineno}: header line must read '; key = value', got {line!r}")
    key, value = (part.strip() for part in body.split("=", 1))
    if key not in HEADER_DEFAULTS:
        raise UwlocError(
            f"{source}:{lineno}: unknown header key {key!r} "
            f"(known: {', '.join(HEADER_DEFAULTS)})"
        )
    default = HEADER_DEFAULTS[key]
    try:
        meta[key] = type(default)(value)
    except ValueError:
        raise UwlocError(
            f"{source}:{lineno}: header {key!r} needs a {type(default).__name__}, got {value!r}"
        ) from None


def _validate_geometry(gmap: GridMap) -> None:
    where = gmap.source
    if not gmap.cell_size > 0:
        raise UwlocError(f"{where}: cell_size must be positive, got {gmap.cell_size}")
    if not gmap.cruise_depth < 0:
        raise UwlocError(f"{where}: cruise_depth must be below the surface (< 0)")
    if not gmap.seabed_depth < gmap.cruise_depth:
        raise UwlocError(f"{where}: seabed_depth must be below cruise_depth")


def _validate_task(gmap: GridMap, line_of_row: dict[int, int] | None = None) -> None:
    def at(cell: Cell) -> str:
        if line_of_row is not None and cell[0] in line_of_row:
            return f"{gmap.source}:{line_of_row[cell[0]]}:{cell[1] + 1}"
        return f"{gmap.source}: row {cell[0]}, column {cell[1]}"

    for label, cell in (("start", gmap.start), ("goal", gmap.goal)):
        if cell is not None and not gmap.is_water(cell):
            raise UwlocError(f"{at(cell)}: the {label} is in rock or outside the map")
    if gmap.start is not None and gmap.goal is not None:
        labels = gmap.components()
        if labels[gmap.start] != labels[gmap.goal]:
            raise UwlocError(
                f"{at(gmap.goal)}: the goal is unreachable from the start at {at(gmap.start)} "
                "(they lie in different bodies of water)"
            )
