"""The README's picture of maps: the imported harbours beside generated maps of each kind.

    python scripts/fig_maps.py [--out docs/images/maps_generated.png]

The generated maps are the first seed of each kind in the training range (gen:SEED names them).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/images/maps_generated.png")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from uwloc.atomic import atomic_path
    from uwloc.seeds import TRAIN_MAP_SEEDS
    from uwloc.sim.mapgen import KINDS, generate
    from uwloc.sim.maps import load_map

    first: dict[str, int] = {}
    for seed in TRAIN_MAP_SEEDS:
        first.setdefault(generate(seed).kind, seed)
        if len(first) == len(KINDS):
            break
    panels = [(load_map(n), n) for n in ("chesapeake", "st_thomas")]
    panels += [(load_map(f"gen:{first[k]}"), f"gen:{first[k]} ({k})") for k in KINDS]
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.2))
    cmap = ListedColormap(["#a9d4ee", "#5b4a3a"])  # water, rock
    for ax, (gmap, title) in zip(axes.ravel(), panels, strict=True):
        ax.imshow(gmap.rock, cmap=cmap, interpolation="nearest", vmin=0, vmax=1)
        ax.set_title(title, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("imported harbours (top left) and generated maps, 80 x 60 cells of 10 m")
    fig.tight_layout()
    with atomic_path(Path(args.out)) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
