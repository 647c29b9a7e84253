"""One tidy table of every trial: what the figures and the report are made from."""

from __future__ import annotations

import csv
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm.experiment.protocol import Protocol
from swarm.experiment.runner import completed, trial_dir

log = logging.getLogger("swarm.experiment")

TIDY_COLUMNS = (
    "trial",
    "mode",
    "seed",
    "time",
    "robot",
    "lifetime",
    "performance",
    "total_task_points",
    "deaths",
    "threshold_R",
    "threshold_B",
)


def write_tidy_csv(protocol: Protocol, out: Path, every_s: float = 10.0) -> Path:
    """trials.csv from the completed trials' metrics.csv, one row per robot every ``every_s``."""
    path = out / "trials.csv"
    step = max(1, round(every_s))
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(TIDY_COLUMNS)
        for trial in protocol.all_trials():
            if not completed(out, trial):
                continue
            with (trial_dir(out, trial) / "metrics.csv").open() as src:
                for row in csv.DictReader(src):
                    t = float(row["time"])
                    if round(t) % step or abs(t - round(t)) > 1e-6:
                        continue
                    writer.writerow(
                        [
                            trial.name,
                            trial.mode,
                            trial.seed,
                            row["time"],
                            row["robot"],
                            row["lifetime"],
                            row["performance"],
                            row["total_task_points"],
                            row["deaths"],
                            row["threshold_R"],
                            row["threshold_B"],
                        ]
                    )
    return path


@dataclass
class Series:
    """Per mode: times, and per trial the mean over robots of one column at each time."""

    times: np.ndarray
    values: dict[str, np.ndarray]  # mode -> (trials, times)


# Numbers in every row; the others may be empty (a robot's thresholds before its agent's
# first telemetry, say).
_ALWAYS_NUMBERS = ("seed", "time", "lifetime", "performance", "total_task_points", "deaths")
_NUMBERS_OR_EMPTY = ("threshold_R", "threshold_B")


class TidyError(ValueError):
    """A file that is not a trials.csv."""


def load_tidy(path: Path) -> list[dict[str, str]]:
    """The rows of trials.csv. A malformed row (a cut line, a word or a NaN where a number
    goes) is left out and counted in one warning, so that the figures and the report are
    made from the rows that are whole; a file without the columns is a TidyError."""
    rows, problems = [], []
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in TIDY_COLUMNS if c not in (reader.fieldnames or ())]
            if missing:
                raise TidyError(f"{path} is not a trials.csv: no column {', '.join(missing)}")
            for row in reader:
                problem = _row_problem(row)
                if problem is None:
                    rows.append(row)
                else:
                    problems.append(f"line {reader.line_num}: {problem}")
    except (UnicodeDecodeError, csv.Error) as exc:
        raise TidyError(f"{path} is not a trials.csv: {exc}") from None
    if problems:
        log.warning(
            "%s: left out %d malformed row%s (the first, %s)",
            path,
            len(problems),
            "" if len(problems) == 1 else "s",
            problems[0],
        )
    return rows


def _row_problem(row: dict) -> str | None:
    if None in row:
        return "more fields than columns"
    if any(row[c] is None for c in TIDY_COLUMNS):
        return "fewer fields than columns"
    for column in (*_ALWAYS_NUMBERS, *_NUMBERS_OR_EMPTY):
        text = row[column]
        if text == "" and column in _NUMBERS_OR_EMPTY:
            continue
        try:
            value = float(text)
        except ValueError:
            return f"{column} is {text!r}, not a number"
        if not math.isfinite(value):
            return f"{column} is {text!r}"
    return None


def series(rows: list[dict[str, str]], column: str) -> Series:
    by: dict[tuple[str, str], dict[float, list[float]]] = {}
    modes: dict[str, set[str]] = {}
    times: set[float] = set()
    for r in rows:
        if r[column] == "":
            continue
        t = float(r["time"])
        times.add(t)
        by.setdefault((r["mode"], r["trial"]), {}).setdefault(t, []).append(float(r[column]))
        modes.setdefault(r["mode"], set()).add(r["trial"])
    grid = np.array(sorted(times))
    values = {}
    for mode, trials in modes.items():
        table = np.full((len(trials), len(grid)), np.nan)
        for k, trial in enumerate(sorted(trials)):
            for j, t in enumerate(grid):
                v = by[(mode, trial)].get(t)
                if v:
                    table[k, j] = float(np.mean(v))
        values[mode] = table
    return Series(grid, values)


def trial_summaries(protocol: Protocol, out: Path) -> dict[str, list[dict]]:
    found: dict[str, list[dict]] = {m: [] for m in protocol.trials}
    for trial in protocol.all_trials():
        if completed(out, trial):
            found[trial.mode].append(
                json.loads((trial_dir(out, trial) / "summary.json").read_text())
            )
    return found
