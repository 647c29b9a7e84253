"""The experiment's figures, as PNG and SVG, from trials.csv alone (``swarm plot``)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from swarm.experiment.results import load_tidy, series  # noqa: E402

COLORS = {"random": "tab:gray", "rl": "tab:blue", "hybrid": "tab:red"}


def _band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials and its 95% confidence band, at each time."""
    n = np.sum(~np.isnan(values), axis=0)
    mean = np.nanmean(values, axis=0)
    sd = np.nanstd(values, axis=0, ddof=1) if values.shape[0] > 1 else np.zeros_like(mean)
    half = np.where(
        n > 1, stats.t.ppf(0.975, np.maximum(n - 1, 1)) * sd / np.sqrt(np.maximum(n, 1)), 0
    )
    return mean, mean - half, mean + half


def _save(fig: plt.Figure, out: Path, name: str) -> list[Path]:
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    fig.tight_layout()
    for p in paths:
        fig.savefig(p, dpi=110)
    plt.close(fig)
    return paths


def over_time(
    rows: list[dict[str, str]], column: str, label: str, out: Path, name: str
) -> list[Path]:
    s = series(rows, column)
    fig, ax = plt.subplots(figsize=(10, 5))
    for mode, values in s.values.items():
        mean, low, high = _band(values)
        color = COLORS.get(mode)
        ax.plot(s.times, mean, color=color, label=f"{mode} (n={values.shape[0]})")
        ax.fill_between(s.times, low, high, color=color, alpha=0.2)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel(label)
    ax.set_title(f"{label}: mean over trials, 95% confidence band")
    ax.legend()
    return _save(fig, out, name)


def thresholds(rows: list[dict[str, str]], out: Path) -> list[Path]:
    hybrid = [r for r in rows if r["mode"] == "hybrid"]
    fig, ax = plt.subplots(figsize=(10, 5))
    drawn = False
    for res, color in (("R", "tab:red"), ("B", "tab:blue")):
        s = series(hybrid, f"threshold_{res}")
        if "hybrid" not in s.values:
            continue
        mean, low, high = _band(s.values["hybrid"])
        ax.plot(s.times, mean, color=color, label=f"threshold {res}")
        ax.fill_between(s.times, low, high, color=color, alpha=0.2)
        drawn = True
    ax.set_ylim(0, 1)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("threshold")
    ax.set_title("hybrid: thresholds over time, mean over trials and robots, 95% band")
    if drawn:
        ax.legend()
    else:  # an experiment without hybrid trials, or none completed yet
        ax.text(0.5, 0.5, "no hybrid trial", transform=ax.transAxes, ha="center")
    return _save(fig, out, "thresholds")


def final_performance(rows: list[dict[str, str]], out: Path) -> list[Path]:
    finals: dict[str, dict[str, float]] = {}
    last: dict[str, float] = {}
    for r in rows:
        t = float(r["time"])
        if t >= last.get(r["trial"], -1):
            last[r["trial"]] = t
    for r in rows:
        if float(r["time"]) == last[r["trial"]]:
            finals.setdefault(r["mode"], {}).setdefault(r["trial"], 0.0)
            finals[r["mode"]][r["trial"]] += float(r["total_task_points"])
    fig, ax = plt.subplots(figsize=(8, 5))
    modes = [m for m in ("random", "rl", "hybrid") if m in finals]
    data = [list(finals[m].values()) for m in modes]
    ax.boxplot(data, tick_labels=modes)
    for k, values in enumerate(data):
        ax.scatter(np.full(len(values), k + 1), values, color=COLORS.get(modes[k]), alpha=0.6)
    ax.set_ylabel("task points of the whole swarm at the end")
    ax.set_title("final performance per trial")
    return _save(fig, out, "final_performance")


def plot_experiment(out: Path) -> list[Path]:
    rows = load_tidy(out / "trials.csv")
    if not rows:
        return []  # no trial has completed yet (an experiment interrupted early)
    paths = thresholds(rows, out)
    paths += over_time(rows, "lifetime", "mean lifetime (s)", out, "lifetime")
    paths += over_time(
        rows, "performance", "mean performance (task points since restart)", out, "performance"
    )
    paths += final_performance(rows, out)
    return paths
