"""Map images to map files, so users can bring their own harbours.

A map screenshot becomes a grid in four steps, each a small pure function:

1. ``water_mask``: a pixel is water when its RGB distance to the water colour is within a
   tolerance (map renderers paint water one flat colour, shores are anti-aliased).
   ``detect_water_colour`` finds that colour when the user does not give it: the most common
   bluish colour.
2. ``remove_labels``: text and icons drawn on water are small non-water specks entirely
   surrounded by water; those below a size threshold become water, or they would block
   channels. Specks touching land or the image edge (land labels, shores) stay as they are.
3. ``grid_shape`` and ``downsample``: a cell is water when at least a chosen fraction of its
   pixels are water.
4. ``image_to_map``: the above, an optional border of ``W`` walls (the outermost cells), and
   the map text through ``format_map``, parsed back so the result is a validated ``GridMap``.

A file is read by ``load_image``, which resamples a large image to the grid's resolution on
load, so a 20000 x 20000 screenshot costs what its 80-column grid needs after decoding.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.sim.maps import GridMap, format_map, parse_map

RGB = tuple[int, int, int]

# A colour is bluish when blue leads green and beats red by this much (shallow cyan water too).
_BLUE_OVER_RED = 20
# Automatic detection needs its colour on at least this fraction of the image.
_MIN_WATER_SHARE = 0.01
# A large image is resampled on load to this many pixels per cell (each way): plenty to tell
# water from land, and memory bounded by the output grid, not by the image.
LOAD_CELL_PX = 16
# PIL refuses images above twice its limit as decompression bombs; ours allows 20000 x 20000.
MAX_IMAGE_PIXELS = 1 << 29


@dataclass(frozen=True)
class ImportOptions:
    """How to read an image; validated on creation so CLI mistakes fail before any work."""

    water: RGB | None = None  # None: the dominant bluish colour
    tolerance: float = 30.0  # RGB distance still counted as water
    label_px: int = 1000  # enclosed specks of at most this many pixels become water; 0 keeps all
    cols: int | None = None
    rows: int | None = None  # None: keep cells about square
    cell_px: int | None = None  # cells of exactly this many pixels (remainder cropped)
    crop: bool = False  # with cols/rows: integer cell sizes, crop the remainder (right, bottom)
    min_water: float = 0.5  # fraction of a cell's pixels that must be water
    border: bool = False  # turn the outermost cells into W walls
    name: str = "imported"
    cell_size: float = 10.0
    cruise_depth: float = -5.0
    seabed_depth: float = -15.0
    rock_seed: int = 0

    def __post_init__(self) -> None:
        if self.water is not None:
            object.__setattr__(self, "water", _check_rgb(self.water, str(self.water)))
        if not self.tolerance >= 0:
            raise UwlocError(f"tolerance must be >= 0, got {self.tolerance}")
        if self.label_px < 0:
            raise UwlocError(f"label size must be >= 0 pixels, got {self.label_px}")
        for key in ("cols", "rows", "cell_px"):
            value = getattr(self, key)
            if value is not None and value < 1:
                raise UwlocError(f"{key} must be a positive number of cells/pixels, got {value}")
        if self.cell_px is not None and (self.cols is not None or self.rows is not None):
            raise UwlocError("give either cell_px or cols/rows, not both")
        if self.cell_px is None and self.cols is None and self.rows is None:
            raise UwlocError("choose a resolution: cols and/or rows, or cell_px")
        if not 0 < self.min_water <= 1:
            raise UwlocError(f"min_water must be in (0, 1], got {self.min_water}")
        if re.search(r"[\r\n#]", self.name):
            raise UwlocError(f"map name {self.name!r} must not contain '#' or line breaks")


@dataclass(frozen=True)
class ImportedMap:
    """The map and what the import found, for the user to judge the settings by."""

    map: GridMap
    text: str  # the map file's text
    water_colour: RGB
    water_share: float  # fraction of image pixels classified as water, after label removal
    labels_removed: int  # specks turned into water
    label_pixels: int
    cell_px: tuple[float, float]  # (width, height) of a cell in pixels


def parse_colour(text: str) -> RGB:
    """``R,G,B`` (0-255 each) or ``#rrggbb``."""
    raw = text.strip()
    if re.fullmatch(r"#[0-9a-fA-F]{6}", raw):
        return (int(raw[1:3], 16), int(raw[3:5], 16), int(raw[5:7], 16))
    parts = [p.strip() for p in raw.split(",")]
    if len(parts) != 3 or not all(re.fullmatch(r"\d{1,3}", p) for p in parts):
        raise UwlocError(f"bad colour {text!r}: use R,G,B (0-255 each) or #rrggbb")
    return _check_rgb(tuple(int(p) for p in parts), text)


def _check_rgb(value: tuple[int, ...], text: str) -> RGB:
    if len(value) != 3 or not all(0 <= int(v) <= 255 for v in value):
        raise UwlocError(f"bad colour {text!r}: three channels of 0-255 are needed")
    return (int(value[0]), int(value[1]), int(value[2]))


def read_image(path: str | Path) -> np.ndarray:
    """RGB uint8 (H, W, 3) at full resolution; transparent pixels (alpha < 128) become black,
    never water."""
    with _open_image(path) as img:
        return _rgb(img, Path(path))


def load_image(path: str | Path, opts: ImportOptions) -> tuple[np.ndarray, ImportOptions]:
    """The image at the resolution the grid needs, and ``opts`` restated for that resolution.

    An image with more than ``LOAD_CELL_PX`` pixels per cell (either way, twice over) is
    resampled to exactly ``LOAD_CELL_PX`` x ``LOAD_CELL_PX`` pixels per cell over the part the
    grid covers, by nearest pixel, so flat map fills keep their exact colours; the label size is
    scaled to the new pixels. Everything after decoding is then bounded by the output grid, and
    JPEGs are also decoded at reduced size (``Image.draft``); other formats decode once at full
    size in their own mode (1-4 bytes a pixel).
    """
    from PIL import Image

    p = Path(path)
    with _open_image(p) as img:
        width, height = img.size
        rows, cols, used_h, used_w = grid_shape(height, width, opts)
        out_w, out_h = cols * LOAD_CELL_PX, rows * LOAD_CELL_PX
        if used_w <= 2 * out_w and used_h <= 2 * out_h:
            return _rgb(img, p), opts
        try:
            img.draft("RGB", (out_w, out_h))  # JPEG: decode at 1/2 .. 1/8 scale
            sx, sy = img.size[0] / width, img.size[1] / height
            small = img.resize((out_w, out_h), Image.Resampling.NEAREST,
                               box=(0, 0, used_w * sx, used_h * sy))
        except (OSError, ValueError) as exc:
            raise UwlocError(f"{p}: not an image that can be read ({exc})") from None
        scale = (out_w / used_w) * (out_h / used_h)
        label_px = max(1, round(opts.label_px * scale)) if opts.label_px else 0
        restated = replace(opts, cols=cols, rows=rows, cell_px=None, crop=False,
                           label_px=label_px)
        return _rgb(small, p), restated


@contextmanager
def _open_image(path: str | Path) -> Iterator[Any]:
    """A PIL image, opened lazily (header only), with PIL's decompression-bomb limit raised to
    ``MAX_IMAGE_PIXELS`` and any failure to open it as one UwlocError."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise UwlocError(f"image not found: {p}")
    limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = max(limit or 0, MAX_IMAGE_PIXELS)
    try:
        with Image.open(p) as img:
            yield img
    except UwlocError:
        raise
    except Image.DecompressionBombError:
        raise UwlocError(f"{p}: more than {2 * MAX_IMAGE_PIXELS:,} pixels; crop or scale the "
                         "image first") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise UwlocError(f"{p}: not an image that can be read ({exc})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = limit


def _rgb(img: Any, path: Path) -> np.ndarray:
    try:
        rgba = np.asarray(img.convert("RGBA"))
    except (OSError, ValueError) as exc:
        raise UwlocError(f"{path}: not an image that can be read ({exc})") from None
    rgb = rgba[..., :3].copy()
    rgb[rgba[..., 3] < 128] = 0
    return rgb


def detect_water_colour(rgb: np.ndarray, source: str = "<image>") -> RGB:
    """The most common bluish colour: shades are grouped in bins of 8 per channel, and the
    bin's most common exact colour is returned (flat map fills come back exactly)."""
    px = _as_rgb(rgb, source).reshape(-1, 3).astype(np.int32)
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    bluish = (b >= g) & (b >= r + _BLUE_OVER_RED)
    blue_px = px[bluish]
    if len(blue_px) == 0:
        raise UwlocError(f"{source}: no bluish water found; give the water colour as R,G,B")
    bins = (blue_px >> 3) @ np.array([1 << 10, 1 << 5, 1])
    counts = np.bincount(bins)
    best = int(np.argmax(counts))
    if counts[best] < _MIN_WATER_SHARE * len(px):
        raise UwlocError(
            f"{source}: no dominant bluish water colour (the most common covers "
            f"{counts[best] / len(px):.2%} of the image); give the water colour as R,G,B"
        )
    in_bin = blue_px[bins == best]
    codes = in_bin @ np.array([1 << 16, 1 << 8, 1])
    values, n = np.unique(codes, return_counts=True)
    code = int(values[np.argmax(n)])
    return (code >> 16, (code >> 8) & 255, code & 255)


def water_mask(rgb: np.ndarray, colour: RGB, tolerance: float) -> np.ndarray:
    """Bool (H, W): within ``tolerance`` (Euclidean RGB distance) of the water colour."""
    diff = _as_rgb(rgb).astype(np.int32) - np.asarray(colour, dtype=np.int32)
    return np.einsum("ijk,ijk->ij", diff, diff) <= tolerance * tolerance


def remove_labels(water: np.ndarray, max_px: int) -> tuple[np.ndarray, int, int]:
    """Water with enclosed non-water specks of at most ``max_px`` pixels filled in.

    Specks are 8-connected, so a speck's outer neighbours are all water: it is enclosed unless
    it touches the image edge. Returns (water, specks removed, pixels removed).
    """
    if max_px <= 0:
        return water, 0, 0
    labels, n = ndimage.label(~water, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return water, 0, 0
    sizes = np.bincount(labels.ravel())
    fill = sizes <= max_px
    fill[0] = False
    edge = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    fill[np.unique(edge)] = False
    return water | fill[labels], int(fill.sum()), int(sizes[fill].sum())


def grid_shape(height: int, width: int, opts: ImportOptions) -> tuple[int, int, int, int]:
    """(rows, cols, used_height, used_width): the grid and the image part it covers."""
    if opts.cell_px is not None:
        rows, cols = height // opts.cell_px, width // opts.cell_px
        if rows < 1 or cols < 1:
            raise UwlocError(
                f"cells of {opts.cell_px} px do not fit the {width}x{height} px image"
            )
        return rows, cols, rows * opts.cell_px, cols * opts.cell_px
    cols, rows = opts.cols, opts.rows
    if cols is None:
        cols = max(1, round(rows * width / height))  # type: ignore[operator]
    if rows is None:
        rows = max(1, round(cols * height / width))
    if rows > height or cols > width:
        raise UwlocError(
            f"a {cols}x{rows} grid needs at least one pixel per cell; the image is "
            f"{width}x{height} px"
        )
    if opts.crop:
        return rows, cols, rows * (height // rows), cols * (width // cols)
    return rows, cols, height, width


def downsample(water: np.ndarray, rows: int, cols: int, min_water: float) -> np.ndarray:
    """Bool (rows, cols): cells with at least ``min_water`` of their pixels water.

    Cell edges fall at ``floor(i * size / n)``, so cell sizes differ by at most one pixel.
    """
    height, width = water.shape
    row_edges = (np.arange(rows) * height) // rows
    col_edges = (np.arange(cols) * width) // cols
    count = np.add.reduceat(np.add.reduceat(water.astype(np.int64), row_edges, 0), col_edges, 1)
    heights = np.diff(np.append(row_edges, height))
    widths = np.diff(np.append(col_edges, width))
    total = np.outer(heights, widths)
    return count >= min_water * total - 1e-9


def image_to_map(
    image: np.ndarray | str | Path, opts: ImportOptions, source: str | None = None
) -> ImportedMap:
    """A validated map from an image array (H, W, 3) or an image file."""
    if isinstance(image, (str, Path)):
        source = source or str(image)
        rgb, opts = load_image(image, opts)
    else:
        source = source or "<image>"
        rgb = _as_rgb(image, source)
    colour = opts.water or detect_water_colour(rgb, source)
    water = water_mask(rgb, colour, opts.tolerance)
    if not water.any():
        raise UwlocError(
            f"{source}: no water found: no pixel within {opts.tolerance:g} of colour "
            f"{','.join(map(str, colour))}; check the colour or raise the tolerance"
        )
    water, n_labels, label_px = remove_labels(water, opts.label_px)
    rows, cols, used_h, used_w = grid_shape(*water.shape, opts)
    cells = downsample(water[:used_h, :used_w], rows, cols, opts.min_water)
    walls = np.zeros_like(cells)
    if opts.border:
        walls[[0, -1], :] = True
        walls[:, [0, -1]] = True
    if not (cells & ~walls).any():
        raise UwlocError(
            f"{source}: no water cells at {cols}x{rows} (min water fraction "
            f"{opts.min_water:g}); lower the fraction or use more cells"
        )
    draft = GridMap(
        name=opts.name,
        source=source,
        rock=~cells | walls,
        cell_size=opts.cell_size,
        cruise_depth=opts.cruise_depth,
        seabed_depth=opts.seabed_depth,
        rock_seed=opts.rock_seed,
    )
    text = _with_walls(format_map(draft), walls)
    return ImportedMap(
        map=parse_map(text, source=source),
        text=text,
        water_colour=colour,
        water_share=float(water.mean()),
        labels_removed=n_labels,
        label_pixels=label_px,
        cell_px=(used_w / cols, used_h / rows),
    )


def write_map(imported: ImportedMap, out: str | Path) -> GridMap:
    """Write the map text atomically (temporary file, then rename); returns the map as saved."""
    path = Path(out)
    if not path.parent.is_dir():
        raise UwlocError(f"cannot write {path}: folder {path.parent} does not exist")
    try:
        atomic_write_text(path, imported.text)
    except OSError as exc:
        raise UwlocError(f"cannot write {path}: {exc}") from None
    return replace(imported.map, source=str(path))


def _with_walls(text: str, walls: np.ndarray) -> str:
    """``format_map`` writes every rock as ``#``; mark the wall cells ``W``."""
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if not line.startswith(";"))
    for r in range(walls.shape[0]):
        if walls[r].any():
            row = np.array(list(lines[first + r]))
            row[walls[r]] = "W"
            lines[first + r] = "".join(row)
    return "\n".join(lines) + "\n"


def _as_rgb(rgb: np.ndarray, source: str = "<image>") -> np.ndarray:
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise UwlocError(f"{source}: expected an (H, W, 3) RGB image, got shape {arr.shape}")
    return arr[..., :3]
