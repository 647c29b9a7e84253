"""The experiment from start to report, with a progress display; resumable."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.table import Table

from swarm.experiment.figures import plot_experiment
from swarm.experiment.protocol import Protocol
from swarm.experiment.report import write_reports
from swarm.experiment.results import write_tidy_csv
from swarm.experiment.runner import Progress, run_trials
from swarm.files import make_folder


class ExperimentError(ValueError):
    """The folder holds another experiment, or the options cannot be run."""


def _check_folder(protocol: Protocol, out: Path) -> None:
    saved = out / "protocol.json"
    if saved.exists():
        before = json.loads(saved.read_text())
        if before != protocol.as_dict():
            raise ExperimentError(f"{out} holds another experiment ({before}); use a new --out")
    make_folder(out, ExperimentError, "the experiment")
    saved.write_text(json.dumps(protocol.as_dict(), indent=2) + "\n")


def _view(progress: Progress, jobs: int) -> Table:
    table = Table(title="experiment")
    for col in ("mode", "done", "of"):
        table.add_column(col, justify="right")
    for mode, total in progress.total.items():
        table.add_row(mode, str(progress.done.get(mode, 0)), str(total))
    elapsed = time.monotonic() - progress.started
    left = sum(progress.total.values()) - sum(progress.done.values()) - len(progress.failed)
    eta = "?"
    if progress.run_walls:
        eta = f"{sum(progress.run_walls) / len(progress.run_walls) * left / jobs:.0f} s"
    table.caption = (
        f"running: {', '.join(progress.running) or '-'} | failed: "
        f"{len(progress.failed)} | elapsed {elapsed:.0f} s | ETA {eta}"
    )
    return table


def run_experiment(protocol: Protocol, out: Path, jobs: int) -> int:
    _check_folder(protocol, out)
    stop = {"now": False}

    def on_signal(*_: Any) -> None:
        stop["now"] = True

    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    started = time.monotonic()
    console = Console()
    try:
        with Live(console=console, refresh_per_second=2, transient=False) as live:
            progress = run_trials(
                protocol,
                out,
                jobs,
                on_progress=lambda p: live.update(_view(p, jobs)),
                should_stop=lambda: stop["now"],
            )
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    write_tidy_csv(protocol, out)
    plot_experiment(out)
    write_reports(protocol, out, progress.failed, time.monotonic() - started)
    console.print(f"results in {out}/ (trials.csv, report.md, report.html, figures)")
    if stop["now"]:
        console.print("interrupted: run the same command again to finish the experiment")
        return 130
    return 1 if progress.failed else 0
