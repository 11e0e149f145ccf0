"""A top-down PNG of one episode, after the paper's qualitative example figure.

The rocks are their cross-sections at cruise depth (what the vehicle can hit), the true path is
blue, the estimated path (belief mean) and the localization fixes are red. Drawn with
matplotlib's object API on an Agg canvas, so importing this never touches pyplot's global state
or needs a display.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from uwloc.atomic import atomic_path
from uwloc.planners.base import Planner
from uwloc.planners.episode import EpisodeResult, run_episode
from uwloc.record import style
from uwloc.record.files import output_path
from uwloc.record.trace import EpisodeTrace
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.scene import LAND_RGBA, ROCK_RGBA

FIGURE_WIDTH_IN = 10.0
DPI = 150


def plot_episode(env: LocalizeEnv, planner: Planner, seed: int, path: str | Path
                 ) -> EpisodeResult:
    """Run one episode and write its top-down picture to ``path`` (``.png``)."""
    out = output_path(path, ".png", "figure")
    trace = EpisodeTrace(planner, particles=False)
    with env.full_info():  # the trace reads the path and sweeps from info
        result = run_episode(env, planner, seed, **trace.hooks())
    save_episode_figure(trace, env, out, title=episode_title(result))
    return result


def episode_title(result: EpisodeResult) -> str:
    outcome = "success" if result.success else (result.failure or "timeout")
    return (f"{result.planner} on {result.map}, seed {result.seed}: {outcome}, "
            f"{result.localizations} localizations in {result.steps} steps")


def save_episode_figure(trace: EpisodeTrace, env: LocalizeEnv, path: str | Path,
                        title: str = "") -> None:
    """Write the picture of a recorded trace (temporary name, then renamed)."""
    width, height = env.map.size_m
    fig = Figure(figsize=(FIGURE_WIDTH_IN, FIGURE_WIDTH_IN * height / width + 1.2),
                 layout="constrained")
    FigureCanvasAgg(fig)
    draw_episode(fig.add_subplot(), trace, env, title)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=DPI)


def draw_episode(ax: Axes, trace: EpisodeTrace, env: LocalizeEnv, title: str = "") -> None:
    """Draw the map, paths and fixes of ``trace`` on a matplotlib Axes."""
    gmap = env.map
    width, height = gmap.size_m
    ax.add_patch(Rectangle((0, 0), width, height, color=style.unit(style.WATER), zorder=0))
    rocks = env.assets.scene.rocks
    ax.add_collection(PolyCollection(
        env.assets.scene.sections,
        facecolors=[ROCK_RGBA if r.kind == "boulder" else LAND_RGBA for r in rocks],
        edgecolors="none", zorder=1))
    if len(trace.initial_path):
        ax.plot(*trace.initial_path.T, color=style.unit(style.INITIAL_PATH), lw=1.0, ls="--",
                zorder=2, label="initial plan")
    poses, means, fixes = trace.poses, trace.means, trace.fix_positions
    ax.plot(poses[:, 0], poses[:, 1], color=style.unit(style.TRUE_PATH), lw=2.0, marker=".",
            ms=4, zorder=4, label="actual path")
    ax.plot(means[:, 0], means[:, 1], color=style.unit(style.ESTIMATE), lw=1.5, marker=".",
            ms=3, zorder=5, label="estimated path")
    if len(fixes):
        ax.scatter(fixes[:, 0], fixes[:, 1], s=60, marker="o", facecolors="none",
                   edgecolors=[style.unit(style.FIX)], linewidths=1.8, zorder=6,
                   label=f"localizations ({len(fixes)})")
    ax.add_patch(Circle(tuple(trace.goal), env.goal.radius, color=style.unit(style.GOAL),
                        alpha=0.6, zorder=3, label="goal region"))
    half = 0.4 * gmap.cell_size
    ax.add_patch(Rectangle(tuple(trace.start - half), 2 * half, 2 * half,
                           color=style.unit(style.START), zorder=3, label="start"))
    if trace.outcome not in ("success", "running"):
        ax.scatter(*poses[-1, :2], s=160, marker="X", color=style.unit(style.COLLIDED),
                   zorder=7, label=trace.outcome.replace("_", " "))
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    if title:
        ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, frameon=False,
              fontsize="small")
    ax.margins(0)
