"""`uwloc maps import` of large images: wall time and peak memory (issue 14: bounded by the grid).

    python scripts/bench_map_import.py                     # 8000 and 20000 px squares, 80 columns
    python scripts/bench_map_import.py --sizes 4000 --cols 120

Writes a flat-colour chart (land, a channel, an island) of each size as a PNG in a temporary
folder, then runs `uwloc maps import` on it in a fresh process and prints that process's wall
time and peak resident memory (its own ``VmHWM``: ``ru_maxrss`` would count the parent's pages
that a forked child starts with).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

WATER, LAND = (133, 213, 235), (205, 247, 222)
# `uwloc maps import ...`, then the peak resident memory of this process alone, in kB
CHILD = ("import sys; from uwloc.cli import main; rc = main(sys.argv[1:]); "
         "print(next(line.split()[1] for line in open('/proc/self/status') "
         "if line.startswith('VmHWM'))); sys.exit(rc)")


def chart(path: Path, size: int) -> None:
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = LAND
    img[size // 4: size * 3 // 4] = WATER
    img[size * 2 // 5: size // 2, size // 3: size // 2] = LAND
    Image.fromarray(img).save(path, compress_level=1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="8000,20000", help="image sides in pixels")
    p.add_argument("--cols", type=int, default=80, help="grid columns")
    args = p.parse_args()
    print(f"{'image px':>12} {'grid':>8} {'wall s':>7} {'peak MB':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in (int(s) for s in args.sizes.split(",")):
            png, out = Path(tmp) / f"chart{size}.png", Path(tmp) / f"chart{size}.txt"
            chart(png, size)
            tic = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", CHILD, "maps", "import", str(png),
                                   "--cols", str(args.cols), "--out", str(out)],
                                  check=True, capture_output=True, text=True)
            wall = time.perf_counter() - tic
            peak_mb = int(done.stdout.split()[-1]) / 1024
            print(f"{size:>5} x {size:<5} {args.cols:>8} {wall:7.1f} {peak_mb:8.0f}", flush=True)


if __name__ == "__main__":
    main()
