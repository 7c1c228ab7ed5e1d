"""A picture of a run, like the paper's Figures 10 and 11.

Known obstacles grey, hidden ones (ground truth) hatched, what the robots
discovered outlined red (dashed, unfilled: taken off the map again, a robot having
seen free space through it); each robot's trail solid, each of its plans dashed in
turn (first plan blue, replans warmer), start and goal marked.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from shapely.geometry.base import BaseGeometry

from nrobotic.planner.scenario import Scenario
from nrobotic.platform.rundata import RunData, discovered

PLAN_COLOURS = ["tab:blue", "gold", "tab:orange", "tab:red", "tab:purple", "tab:brown"]
ROBOT_COLOURS = ["tab:green", "tab:cyan", "tab:olive", "tab:pink", "tab:gray", "navy", "teal"]


def _fill(ax: Axes, geom: BaseGeometry, **kw: object) -> None:
    for g in getattr(geom, "geoms", [geom]):
        if g.is_empty or not hasattr(g, "exterior"):
            continue
        x, y = g.exterior.xy
        ax.fill(x, y, **kw)  # type: ignore[arg-type]


def draw_scenario(ax: Axes, scenario: Scenario) -> None:
    """The bounds, known obstacles (grey), hidden ones (hatched), moving ones' routes."""
    xmin, ymin, xmax, ymax = scenario.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    for ob in scenario.obstacles:
        _fill(ax, ob.geometry(), color="0.6", zorder=1)
    for ob in scenario.hidden_obstacles:
        _fill(ax, ob.geometry(), facecolor="none", edgecolor="0.3", hatch="//", zorder=1)
    for ob in scenario.dynamic_obstacles:
        xs = [p[0] for p in ob.waypoints]
        ys = [p[1] for p in ob.waypoints]
        ax.plot(xs, ys, color="0.5", lw=1, ls=":", zorder=1)


def plot_run(scenario: Scenario, data: RunData, out: Path, title: str | None = None) -> Path:
    fig, ax = plt.subplots(figsize=(8, 6), dpi=100)
    draw_scenario(ax, scenario)
    for g in discovered(data):
        _fill(ax, g, facecolor=(1, 0, 0, 0.15), edgecolor="red", lw=1.5, zorder=2)
    for g in data.cleared.values():
        _fill(ax, g, facecolor="none", edgecolor="red", lw=1.0, ls="--", zorder=2)
    for k, spec in enumerate(scenario.fleet()):
        colour = ROBOT_COLOURS[k % len(ROBOT_COLOURS)]
        for j, plan in enumerate(data.plans.get(spec.id, [])):
            xs = [p[0] for p in plan.points]
            ys = [p[1] for p in plan.points]
            ax.plot(xs, ys, ls="--", lw=1.2, color=PLAN_COLOURS[min(j, len(PLAN_COLOURS) - 1)],
                    alpha=0.8, zorder=3)
        trail = data.trails.get(spec.id, [])
        if trail:
            ax.plot([t[1] for t in trail], [t[2] for t in trail], color=colour, lw=2.2,
                    zorder=4, label=spec.id)
        ax.plot(*spec.start, marker="o", color=colour, zorder=5)
    for m in data.missions.values():
        ax.plot(*m.goal, marker="*", ms=12, color="black", zorder=5)
    ax.set_title(title or f"{scenario.name}: trails (solid), plans (dashed), discovered (red; "
                 "dashed: cleared)")
    if scenario.fleet():
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
