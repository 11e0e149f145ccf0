"""PNG figures of an evaluation, after the paper's: bars per setting and planner, sweep curves,
localization heatmaps, and beyond the paper a trade-off plot per setting (failure against
localizations, with the c_hat line). matplotlib runs headless (Agg); figures are saved
atomically."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.atomic import atomic_write_bytes
from uwloc.eval.recording import slug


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


def _title(aggregates: list[dict[str, Any]], what: str) -> str:
    """``what``, then the settings, episodes per bar and budgets the figure shows."""
    settings = ", ".join(dict.fromkeys(a["setting"] for a in aggregates))
    ns = sorted({a["episodes"] for a in aggregates})
    c_hats = sorted({a["c_hat"] for a in aggregates})
    n_text = f"n = {ns[0]}" if len(ns) == 1 else f"n = {ns[0]}-{ns[-1]}"
    c_text = ", ".join(f"{c:g}" for c in c_hats)
    return f"{what}: {settings}\n{n_text} episodes per planner, c_hat = {c_text}"


def _grouped(aggregates: list[dict[str, Any]]
             ) -> tuple[list[str], list[str], dict[tuple[str, str], dict[str, Any]]]:
    settings = list(dict.fromkeys(a["setting"] for a in aggregates))
    planners = list(dict.fromkeys(a["spec"] for a in aggregates))
    return settings, planners, {(a["setting"], a["spec"]): a for a in aggregates}


def comparison_plots(aggregates: list[dict[str, Any]], out: Path) -> list[Path]:
    """``localizations.png`` and ``success.png`` (grouped bars, one group per setting), then
    one :func:`tradeoff_plot` per setting.

    The outcome bars stack success, timeout (hatched) and failure (dark), so a planner that
    never fails because it never arrives reads as what it is."""
    plt = _pyplot()
    settings, planners, by = _grouped(aggregates)
    width = 0.8 / len(planners)
    x = np.arange(len(settings))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    files = []
    for name, success in (("localizations.png", False), ("success.png", True)):
        fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(settings) + 2), 3.6))
        for j, spec in enumerate(planners):
            aggs = [by[(s, spec)] for s in settings if (s, spec) in by]
            xs = [x[i] for i, s in enumerate(settings) if (s, spec) in by]
            pos = np.array(xs) + (j - (len(planners) - 1) / 2) * width
            colour = colours[j % len(colours)]
            if success:
                ok = np.array([a["success_rate"] for a in aggs])
                timeout = np.array([a["timeout_rate"] for a in aggs])
                fail = np.array([a["failure_rate"] for a in aggs])
                ax.bar(pos, ok, width, yerr=_rate_err(aggs), capsize=2, color=colour,
                       label=spec)
                ax.bar(pos, timeout, width, bottom=ok, color=colour, alpha=0.35, hatch="///",
                       edgecolor="k", lw=0.3)
                ax.bar(pos, fail, width, bottom=ok + timeout, color="0.25", alpha=0.8)
            else:
                ax.bar(pos, [a["mean_localizations"] for a in aggs], width,
                       yerr=[a["std_localizations"] for a in aggs], capsize=2, color=colour,
                       label=spec)
        if success:
            from matplotlib.patches import Patch

            handles, _ = ax.get_legend_handles_labels()
            handles += [Patch(facecolor="w", edgecolor="k", hatch="///", label="timeout"),
                        Patch(facecolor="0.25", label="failure")]
            ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
            ax.set_ylim(0, 1.05)
            ax.set_ylabel("success (95% Wilson), timeout, failure")
            ax.set_title(_title(aggregates, "outcome of each episode"), fontsize=9)
        else:
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
            ax.set_ylabel("localizations per episode (mean, ±1 sd)")
            ax.set_title(_title(aggregates, "localizations"), fontsize=9)
        ax.set_xticks(x, settings)
        ax.grid(axis="y", alpha=0.3)
        files.append(_save(fig, out / name))
    for setting in settings:
        files.append(tradeoff_plot([a for a in aggregates if a["setting"] == setting],
                                   out / f"tradeoff_{slug(setting)}.png"))
    return files


def cheapest_within_budget(aggregates: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The planner that keeps c_hat with the fewest mean localizations: among those whose
    constraint verdict is ``holds`` (95 % upper bound within c_hat), else among those whose
    measured failure is within c_hat; None when no planner meets it at all."""
    for ok in (lambda a: a["constraint_verdict"] == "holds",
               lambda a: a["failure_rate"] <= a["c_hat"]):
        meeting = [a for a in aggregates if ok(a)]
        if meeting:
            return min(meeting, key=lambda a: a["mean_localizations"])
    return None


def localization_ci95(agg: dict[str, Any]) -> tuple[float, float]:
    """A normal 95 % interval of the mean localizations of one cell."""
    half = 1.96 * agg["std_localizations"] / np.sqrt(max(1, agg["episodes"] - 1))
    return agg["mean_localizations"] - half, agg["mean_localizations"] + half


def tradeoff_plot(aggregates: list[dict[str, Any]], path: Path) -> Path:
    """Failure rate (x, 95 % Wilson) against mean localizations (y, 95 % normal) on one
    setting, with the c_hat line: the best planner is the lowest point left of the line, and
    it is drawn filled and labelled (see :func:`cheapest_within_budget`)."""
    plt = _pyplot()
    best = cheapest_within_budget(aggregates)
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, agg in enumerate(aggregates):
        lo, hi = localization_ci95(agg)
        f_lo, f_hi = agg["failure_ci95"]
        y, fx = agg["mean_localizations"], agg["failure_rate"]
        star = agg is best
        colour = colours[j % len(colours)]
        ax.errorbar([fx], [y], xerr=[[max(0.0, fx - f_lo)], [max(0.0, f_hi - fx)]],
                    yerr=[[max(0.0, y - lo)], [max(0.0, hi - y)]], fmt="*" if star else "o",
                    ms=14 if star else 7, mfc=colour if star else "white", mec=colour,
                    ecolor=colour, capsize=3, lw=1, label=agg["spec"] + (" (best)" if star
                                                                         else ""))
        ax.annotate(agg["spec"], (fx, y), textcoords="offset points",  # alternate: no overlap
                    xytext=(5, 4 if j % 2 == 0 else -11),
                    fontsize=8, fontweight="bold" if star else "normal")
    c_hats = sorted({a["c_hat"] for a in aggregates})
    for c in c_hats:
        ax.axvline(c, color="k", ls="--", lw=1)
        ax.text(c, 1.0, f" c_hat {c:g}", transform=ax.get_xaxis_transform(), fontsize=8,
                va="top")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("failure rate (95% Wilson interval)")
    ax.set_ylabel("mean localizations (95% CI)")
    verdict = (f"best within budget: {best['spec']}" if best is not None
               else "no planner keeps c_hat")
    ax.set_title(f"{_title(aggregates, 'trade-off')}; {verdict}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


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
