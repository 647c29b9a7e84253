"""Pictures of one run: resource levels and actions over time, and paths over the arena."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from swarm.config import WorldConfig  # noqa: E402

ACTION_COLORS = {"refuel_R": "tab:red", "refuel_B": "tab:blue", "work": "tab:green"}
RESOURCE_COLORS = {"R": "tab:red", "B": "tab:blue"}


def _by_robot(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault(str(row["robot"]), []).append(row)
    return out


def _num(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def plot_levels(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Per robot: both levels, both thresholds, the action as a colour band, deaths."""
    robots = _by_robot(rows)
    fig, axes = plt.subplots(
        max(1, len(robots)), 1, figsize=(11, 2.4 * max(1, len(robots))), sharex=True, squeeze=False
    )
    for ax, (name, rs) in zip(axes[:, 0], robots.items()):
        t = [_num(r["time"]) for r in rs]
        for res in ("R", "B"):
            color = RESOURCE_COLORS[res]
            ax.plot(
                t, [_num(r[f"level_{res}"]) for r in rs], color=color, lw=1, label=f"level {res}"
            )
            ax.plot(
                t,
                [_num(r[f"threshold_{res}"]) for r in rs],
                color=color,
                lw=1,
                ls="--",
                label=f"threshold {res}",
            )
        for i in range(len(rs) - 1):
            color = ACTION_COLORS.get(str(rs[i]["action"]))
            if color:
                ax.axvspan(t[i], t[i + 1], ymin=0, ymax=0.06, color=color, lw=0)
        deaths = [
            t[i] for i in range(1, len(rs)) if int(rs[i]["deaths"]) > int(rs[i - 1]["deaths"])
        ]
        for d in deaths:
            ax.axvline(d, color="black", lw=0.6, alpha=0.5)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(f"{name}\nlevel")
    axes[-1, 0].set_xlabel("simulated time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for action, color in ACTION_COLORS.items():
        handles.append(Rectangle((0, 0), 1, 1, color=color))
        labels.append(f"action {action}")
    handles.append(plt.Line2D([0], [0], color="black", lw=0.6))
    labels.append("death")
    fig.legend(handles, labels, loc="upper center", ncol=8, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_arena(ax: Any, world: WorldConfig) -> None:
    ax.add_patch(Rectangle((0, 0), world.width, world.height, fill=False, lw=2, color="black"))
    for s in world.stations:
        color = RESOURCE_COLORS.get(s.resource, "gray")
        ax.add_patch(Circle((s.x, s.y), s.radius, color=color, alpha=0.3))
        ax.annotate(f"station {s.resource}", (s.x, s.y), fontsize=8, ha="center", va="center")
    ta = world.task_area
    ax.add_patch(Circle((ta.x, ta.y), ta.radius, color="tab:green", alpha=0.3))
    ax.annotate("task", (ta.x, ta.y), fontsize=8, ha="center", va="center")
    ax.set_xlim(-0.2, world.width + 0.2)
    ax.set_ylim(-0.2, world.height + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_paths(path: Path, rows: Sequence[dict[str, Any]], world: WorldConfig) -> None:
    """Every robot's path over the arena map; a restart breaks the line."""
    fig, ax = plt.subplots(figsize=(9, 7))
    draw_arena(ax, world)
    for k, (name, rs) in enumerate(_by_robot(rows).items()):
        color = f"C{k % 10}"
        segment_x: list[float] = []
        segment_y: list[float] = []
        last_deaths = None
        first = True
        for r in rs:
            deaths = int(r["deaths"])
            if last_deaths is not None and deaths != last_deaths:
                ax.plot(
                    segment_x,
                    segment_y,
                    color=color,
                    lw=0.7,
                    alpha=0.7,
                    label=name if first else None,
                )
                first = False
                segment_x, segment_y = [], []
            segment_x.append(_num(r["x"]))
            segment_y.append(_num(r["y"]))
            last_deaths = deaths
        ax.plot(segment_x, segment_y, color=color, lw=0.7, alpha=0.7, label=name if first else None)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("robot paths (1 Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_performance(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Task points since the start and lifetime since the last restart, per robot."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for name, rs in _by_robot(rows).items():
        t = [_num(r["time"]) for r in rs]
        top.plot(t, [_num(r["total_task_points"]) for r in rs], lw=1, label=name)
        bottom.plot(t, [_num(r["lifetime"]) for r in rs], lw=1, label=name)
    top.set_ylabel("task points (total)")
    bottom.set_ylabel("lifetime (s)")
    bottom.set_xlabel("simulated time (s)")
    top.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_thresholds(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Every robot's thresholds t_R and t_B over time (they move only in hybrid mode)."""
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for k, (name, rs) in enumerate(_by_robot(rows).items()):
        t = [_num(r["time"]) for r in rs]
        for ax, res in zip(axes, ("R", "B")):
            ax.plot(
                t, [_num(r[f"threshold_{res}"]) for r in rs], lw=1, color=f"C{k % 10}", label=name
            )
    for ax, res in zip(axes, ("R", "B")):
        ax.set_ylabel(f"threshold {res}")
        ax.set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("simulated time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run(out: Path, rows: Sequence[dict[str, Any]], world: WorldConfig) -> list[Path]:
    """Write every picture of a run into ``out``; return their paths."""
    paths = [out / "levels.png", out / "paths.png", out / "performance.png", out / "thresholds.png"]
    plot_levels(paths[0], rows)
    plot_paths(paths[1], rows, world)
    plot_performance(paths[2], rows)
    plot_thresholds(paths[3], rows)
    return paths
