"""``uwloc maps``: list the shipped maps, show one, generate one, or import a map image."""

from __future__ import annotations

import argparse

import numpy as np

from uwloc.commands.common import check_writable, show_help
from uwloc.errors import UwlocError
from uwloc.sim.maps import GridMap


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maps", help="list, show, generate or import maps",
                       description="List the shipped maps, show a map (also gen:SEED), "
                       "generate a map file from a seed, or turn a map image into a map file "
                       "(see docs/maps.md).")
    maps_sub = p.add_subparsers(dest="maps_command", metavar="ACTION")
    p.set_defaults(func=lambda args: show_help(p))

    lp = maps_sub.add_parser("list", help="the shipped maps")
    lp.set_defaults(func=run_list)

    sp = maps_sub.add_parser("show", help="size, water bodies, task, depths and a preview")
    sp.add_argument("map", metavar="MAP",
                    help="shipped map name, generated map (gen:7) or path to a map file")
    sp.add_argument("--width", type=int, default=100,
                    help="preview at most this many characters wide (default 100; 0: none)")
    sp.set_defaults(func=run_show)

    gp = maps_sub.add_parser(
        "generate", help="seed -> map file (the same seed gives the same map)",
        description="Write a generated map in the map file format. With the default size and "
        "kind, --seed S writes the map that gen:S names.")
    gp.add_argument("--seed", type=int, required=True, help="map seed (>= 0)")
    gp.add_argument("--out", required=True, metavar="MAP.txt", help="map file to write")
    gp.add_argument("--size", default="80x60", metavar="WxH",
                    help="columns x rows (default 80x60, the harbours' size)")
    gp.add_argument("--kind", default="mix",
                    choices=("coast", "channels", "rockfield", "tunnels", "mix"),
                    help="coast with islands, narrow channels, open water with rock fields, "
                    "tunnels like train, or mix (default: one of the four from the seed)")
    gp.set_defaults(func=run_generate)

    ip = maps_sub.add_parser(
        "import", help="map image -> map file",
        description="Classify water by colour, remove labels drawn on the water, and downsample "
        "to a grid. Choose the resolution with --cols/--rows or --cell-px.")
    ip.add_argument("image", metavar="IMAGE", help="map image (PNG, JPEG, ...)")
    ip.add_argument("--out", required=True, metavar="MAP.txt", help="map file to write")
    ip.add_argument("--water", default="auto", metavar="R,G,B",
                    help="water colour as R,G,B or #rrggbb (default auto: the dominant bluish "
                    "colour)")
    ip.add_argument("--tolerance", type=float, default=30.0,
                    help="RGB distance from the water colour still counted as water (default 30)")
    ip.add_argument("--label-px", type=int, default=1000,
                    help="specks of non-water enclosed by water up to this many pixels are "
                    "labels and become water (default 1000; 0 keeps them)")
    ip.add_argument("--cols", type=int, help="grid columns (rows follow the aspect if not given)")
    ip.add_argument("--rows", type=int, help="grid rows (columns follow the aspect if not given)")
    ip.add_argument("--cell-px", type=int,
                    help="square cells of this many pixels; the remainder is cropped")
    ip.add_argument("--crop", action="store_true",
                    help="with --cols/--rows: whole-pixel cells, crop the remainder at the right "
                    "and bottom (how the shipped harbour grids were made)")
    ip.add_argument("--min-water", type=float, default=0.5, metavar="FRACTION",
                    help="a cell is water when at least this fraction of its pixels are water "
                    "(default 0.5; 1 = all pixels)")
    ip.add_argument("--border", action="store_true",
                    help="make the outermost cells W walls")
    ip.add_argument("--name", help="map name (default: the output file's stem)")
    ip.add_argument("--cell-size", type=float, default=10.0, help="metres per cell (default 10)")
    ip.add_argument("--cruise-depth", type=float, default=-5.0)
    ip.add_argument("--seabed-depth", type=float, default=-15.0)
    ip.add_argument("--rock-seed", type=int, default=0)
    ip.set_defaults(func=run_import)


def run_list(args: argparse.Namespace) -> int:
    from uwloc.sim.maps import available_maps, load_map

    for name in available_maps():
        gmap = load_map(name)
        rows, cols = gmap.shape
        task = "fixed start/goal" if gmap.goal is not None else "start/goal drawn per episode"
        print(f"{name:<16} {cols:>4}x{rows:<4} {int(gmap.water.sum()):>6} water cells  "
              f"{gmap.cell_size:g} m cells  {task}")
    print("gen:SEED           generated maps (gen:7; families gen:0-63); "
          "see uwloc maps generate --help")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from uwloc.sim.maps import load_map

    if args.width < 0:
        raise UwlocError(f"--width must be >= 0, got {args.width}")
    gmap = load_map(args.map)
    for line in describe(gmap):
        print(line)
    if args.width:
        print()
        for line in preview(gmap, args.width):
            print(line)
    return 0


def run_generate(args: argparse.Namespace) -> int:
    from uwloc.atomic import atomic_write_text
    from uwloc.sim.mapgen import generate

    cols, rows = _size(args.size)
    made = generate(args.seed, cols, rows, args.kind)
    try:
        atomic_write_text(args.out, made.text())
    except OSError as exc:
        raise UwlocError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    gmap = made.map
    print(f"wrote {args.out}: {made.kind} map of seed {made.seed}, {cols} x {rows} cells, "
          f"{int(gmap.water.sum())} water cells"
          + (f" (attempt {made.attempt}: earlier draws offered no long routes)"
             if made.attempt else ""))
    print(f"  check it with: uwloc maps show {args.out}")
    return 0


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise UwlocError(f"--size must read WIDTHxHEIGHT in cells, e.g. 80x60; got {text!r}")
    return int(parts[0]), int(parts[1])


def describe(gmap: GridMap) -> list[str]:
    """The facts a user checks before training on a map."""
    rows, cols = gmap.shape
    width, height = gmap.size_m
    water = int(gmap.water.sum())
    sizes = np.bincount(gmap.components().ravel())[1:]
    return [
        f"map        {gmap.name} ({gmap.source})",
        f"size       {cols} x {rows} cells = {width:g} m x {height:g} m",
        f"water      {water} cells ({water / gmap.rock.size:.1%})",
        f"bodies     {len(sizes)} water bod{'y' if len(sizes) == 1 else 'ies'}; "
        f"largest {int(sizes.max())} cells",
        f"start      {_cell(gmap.start)}",
        f"goal       {_cell(gmap.goal)}",
        f"cell size  {gmap.cell_size:g} m",
        f"depths     cruise {gmap.cruise_depth:g} m, seabed {gmap.seabed_depth:g} m",
        f"rock seed  {gmap.rock_seed}",
    ]


def preview(gmap: GridMap, width: int) -> list[str]:
    """The grid as text; wider maps are shrunk by whole blocks (water where most cells are)."""
    rows, cols = gmap.shape
    if cols <= width:
        grid = np.array([list(line) for line in gmap.text.splitlines()])
        for cell, ch in ((gmap.start, "S"), (gmap.goal, "G")):
            if cell is not None:
                grid[cell] = ch
        return ["".join(row) for row in grid]
    k = -(-cols // width)  # cells per character, rounded up
    pad_r, pad_c = -rows % k, -cols % k
    water = np.pad(gmap.water, ((0, pad_r), (0, pad_c)))
    share = water.reshape((rows + pad_r) // k, k, (cols + pad_c) // k, k).mean(axis=(1, 3))
    return [f"(1 character = {k}x{k} cells)"] + [
        "".join("." if s >= 0.5 else "#" for s in row) for row in share
    ]


def _cell(cell: tuple[int, int] | None) -> str:
    return "drawn per episode" if cell is None else f"row {cell[0]}, column {cell[1]}"


def run_import(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uwloc.sim.map_import import ImportOptions, image_to_map, parse_colour, write_map

    check_writable(args.out)
    water = None if args.water.strip().lower() == "auto" else parse_colour(args.water)
    opts = ImportOptions(
        water=water, tolerance=args.tolerance, label_px=args.label_px, cols=args.cols,
        rows=args.rows, cell_px=args.cell_px, crop=args.crop, min_water=args.min_water,
        border=args.border, name=args.name or Path(args.out).stem, cell_size=args.cell_size,
        cruise_depth=args.cruise_depth, seabed_depth=args.seabed_depth,
        rock_seed=args.rock_seed,
    )
    imported = image_to_map(args.image, opts)
    gmap = write_map(imported, args.out)
    rows, cols = gmap.shape
    cw, ch = imported.cell_px
    sizes = np.bincount(gmap.components().ravel())[1:]
    print(f"wrote {args.out}: {cols} x {rows} cells of {cw:.4g} x {ch:.4g} px")
    print(f"  water colour {','.join(map(str, imported.water_colour))} "
          f"(tolerance {opts.tolerance:g}): {imported.water_share:.1%} of the pixels")
    print(f"  labels removed: {imported.labels_removed} ({imported.label_pixels} px)")
    print(f"  {int(gmap.water.sum())} water cells in {len(sizes)} bodies, "
          f"largest {int(sizes.max())}")
    print(f"  check it with: uwloc maps show {args.out}")
    return 0
