"""PNG figures of an evaluation, after the paper's: bars per setting and planner, sweep curves,
and localization heatmaps. matplotlib runs headless (Agg); figures are saved atomically."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.atomic import atomic_write_bytes


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    _pyplot().close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _rate_err(aggs: list[dict[str, Any]], rate_name: str = "success") -> np.ndarray:
    """Asymmetric error bars of a rate from its Wilson intervals."""
    rate = np.array([a[f"{rate_name}_rate"] for a in aggs])
    lo = np.array([a[f"{rate_name}_ci95"][0] for a in aggs])
    hi = np.array([a[f"{rate_name}_ci95"][1] for a in aggs])
    return np.clip(np.vstack([rate - lo, hi - rate]), 0.0, None)  # rounding can dip below 0


def comparison_plots(aggregates: list[dict[str, Any]], out: Path) -> list[Path]:
    """``localizations.png`` and ``success.png``: grouped bars, one group per setting (map)."""
    plt = _pyplot()
    settings = list(dict.fromkeys(a["setting"] for a in aggregates))
    planners = list(dict.fromkeys(a["spec"] for a in aggregates))
    by = {(a["setting"], a["spec"]): a for a in aggregates}
    width = 0.8 / len(planners)
    x = np.arange(len(settings))
    panels = [("localizations.png", "localizations per episode (mean, bars: ±1 sd)", False),
              ("success.png", "success rate (bars: 95% Wilson interval)", True)]
    files = []
    for name, ylabel, success in panels:
        fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(settings) + 2), 3.4))
        for j, spec in enumerate(planners):
            aggs = [by[(s, spec)] for s in settings if (s, spec) in by]
            xs = [x[i] for i, s in enumerate(settings) if (s, spec) in by]
            pos = np.array(xs) + (j - (len(planners) - 1) / 2) * width
            if success:
                ax.bar(pos, [a["success_rate"] for a in aggs], width, yerr=_rate_err(aggs),
                       capsize=2, label=spec)
            else:
                ax.bar(pos, [a["mean_localizations"] for a in aggs], width,
                       yerr=[a["std_localizations"] for a in aggs], capsize=2, label=spec)
        ax.set_xticks(x, settings)
        ax.set_ylabel(ylabel)
        if success:
            ax.set_ylim(0, 1.05)
        ax.legend(fontsize=8, loc="upper left",
                  bbox_to_anchor=(1.0, 1.0))
        ax.grid(axis="y", alpha=0.3)
        files.append(_save(fig, out / name))
    return files


def sweep_plot(aggregates: list[dict[str, Any]], levels: dict[str, float], xlabel: str,
               path: Path, group_key: str = "spec") -> Path:
    """Localizations, success and failure rates (with intervals) against a swept level.

    ``levels`` maps a setting name to its x value; lines are grouped by ``group_key`` (the
    planner, or a label such as matched / mismatched); the failure panel draws c_hat.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(5.5, 7.5), sharex=True)
    groups = list(dict.fromkeys(a[group_key] for a in aggregates))
    for group in groups:
        aggs = sorted((a for a in aggregates if a[group_key] == group and a["setting"] in levels),
                      key=lambda a: levels[a["setting"]])
        xs = [levels[a["setting"]] for a in aggs]
        axes[0].errorbar(xs, [a["mean_localizations"] for a in aggs],
                         yerr=[a["std_localizations"] for a in aggs], marker="o", capsize=3,
                         label=str(group))
        axes[1].errorbar(xs, [a["success_rate"] for a in aggs], yerr=_rate_err(aggs),
                         marker="o", capsize=3)
        axes[2].errorbar(xs, [a["failure_rate"] for a in aggs],
                         yerr=_rate_err(aggs, "failure"), marker="o", capsize=3)
    c_hats = sorted({a["c_hat"] for a in aggregates})
    if len(c_hats) == 1:
        axes[2].axhline(c_hats[0], color="k", ls="--", lw=1, label=f"c_hat = {c_hats[0]:g}")
    else:  # each setting has its own budget (the risk sweep)
        target = sorted({(levels[a["setting"]], a["c_hat"]) for a in aggregates
                         if a["setting"] in levels})
        axes[2].plot(*zip(*target, strict=True), "k--", lw=1, label="c_hat (target)")
    axes[2].legend(fontsize=8)
    axes[0].set_ylabel("localizations (±1 sd)")
    axes[1].set_ylabel("success (95% CI)")
    axes[2].set_ylabel("failure (95% CI)")
    for ax in axes[1:]:
        ax.set_ylim(0, 1.05)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].set_xlabel(xlabel)
    order = list(levels.values())
    if len(order) > 1 and order[0] > order[-1]:
        axes[2].invert_xaxis()  # keep the caller's order: the paper runs from low noise to high
    return _save(fig, path)


def heatmap_plot(rock: np.ndarray, prob: np.ndarray, visits: np.ndarray,
                 start: Sequence[int], goal: Sequence[int], title: str, path: Path,
                 margin: int = 3) -> Path:
    """Probability of localizing per belief-mean cell, cropped to where the vehicle went.

    Rock is drawn grey, unvisited water white; start yellow, goal green (as in the paper).
    """
    plt = _pyplot()
    rows, cols = np.nonzero(visits)
    r0, r1 = max(0, rows.min() - margin), min(rock.shape[0], rows.max() + margin + 1)
    c0, c1 = max(0, cols.min() - margin), min(rock.shape[1], cols.max() + margin + 1)
    fig, ax = plt.subplots(figsize=(max(4.0, 0.18 * (c1 - c0) + 1.5),
                                    max(3.0, 0.18 * (r1 - r0) + 0.8)))
    ax.imshow(np.where(rock[r0:r1, c0:c1], 0.55, 1.0), cmap="gray", vmin=0, vmax=1,
              interpolation="nearest")
    shown = np.ma.masked_where(visits[r0:r1, c0:c1] == 0, prob[r0:r1, c0:c1])
    im = ax.imshow(shown, cmap="viridis", vmin=0, vmax=max(0.05, float(prob.max())),
                   interpolation="nearest")
    for (r, c), colour in ((start, "gold"), (goal, "limegreen")):
        for lw, edge in ((4.5, "black"), (2.5, colour)):  # a dark rim keeps it visible on any cell
            ax.add_patch(plt.Rectangle((c - c0 - 0.5, r - r0 - 0.5), 1, 1, fill=False, lw=lw,
                                       edgecolor=edge))
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.colorbar(im, ax=ax, fraction=0.04, label="P(localize | belief mean in cell)")
    return _save(fig, path)
