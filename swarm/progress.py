"""The progress bar of ``swarm run``, in simulated time, with the live points and deaths."""

from __future__ import annotations

from swarm.metrics import Metrics


class RunProgress:
    """A progress bar in simulated time with the live task points and deaths."""

    def __init__(self, duration: float) -> None:
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("[bold]sim"),
            BarColumn(),
            TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
            TextColumn("points {task.fields[points]:.0f}"),
            TextColumn("deaths {task.fields[deaths]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        )
        self._task = self._progress.add_task("sim", total=duration, points=0.0, deaths=0)
        self._progress.start()

    def update(self, metrics: Metrics) -> None:
        self._progress.update(
            self._task,
            completed=metrics.sim_time,
            points=metrics.live_points(),
            deaths=metrics.live_deaths(),
        )

    def close(self) -> None:
        self._progress.stop()
