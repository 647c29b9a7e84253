"""What a run measured: robot status, agent telemetry and events, joined per simulated
second, and written as ``metrics.csv`` and ``summary.json``.

Rows go to ``metrics.csv`` as the run goes (:meth:`Metrics.flush`), once they are
:data:`FLUSH_LAG_S` simulated seconds old, so that a run of hours keeps only a few
minutes of samples in memory; by then every sample of that second has come (status and
telemetry arrive on separate subscriptions, a little apart).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm.messages import ExchangeEvent, RobotEvent, RobotStatus, Telemetry

FLUSH_LAG_S = 120.0

METRIC_COLUMNS = (
    "time",
    "robot",
    "level_R",
    "level_B",
    "threshold_R",
    "threshold_B",
    "state",
    "action",
    "lifetime",
    "performance",
    "total_task_points",
    "deaths",
    "x",
    "y",
    "yaw",
    "expert",
    "epsilon",
    "q_updates",
    "exchanges",
    "commanded",
)


@dataclass
class RobotRecord:
    status: dict[int, RobotStatus] = field(default_factory=dict)  # by tick, not yet written
    telemetry: dict[int, Telemetry] = field(default_factory=dict)  # by tick, not yet written
    decisions: int = 0
    lives: list[float] = field(default_factory=list)  # lengths of the lives that ended, s
    exchanges: list[ExchangeEvent] = field(default_factory=list)
    final_status: RobotStatus | None = None
    final_telemetry: Telemetry | None = None


class _CsvLines:
    """Rows as csv.writer writes them (its default dialect: the str of each field, a
    comma between, CRLF), made by one format of the fields, which is twice as fast as the
    csv module; a row with a field that needs quotes (one that holds a comma, a quote or
    a line break), a None or only one field goes through the module."""

    def __init__(self) -> None:
        self._writer = csv.writer(self)
        self._line = ""
        self._formats: dict[int, str] = {}  # "%s,%s...\r\n", by the number of fields

    def write(self, line: str) -> None:  # the csv module's output, one row at a time
        self._line = line

    def line(self, row: tuple) -> str:
        form = self._formats.get(len(row))
        if form is None:
            form = self._formats[len(row)] = ",".join(["%s"] * len(row)) + "\r\n"
        line = form % row  # the str of each field, as the csv module writes it
        end = len(line) - 2
        # No field holds a comma, a quote or a line break: one of them would show here.
        # (The csv module writes None as an empty field, and a lone empty field quoted.)
        if (
            len(row) > 1
            and None not in row
            and line.count(",") == len(row) - 1
            and '"' not in line
            and line.find("\r") == end
            and line.find("\n") == end + 1
        ):
            return line
        self._writer.writerow(row)
        return self._line


class Metrics:
    """Collects a run's samples; the same seed in lockstep collects the same numbers."""

    def __init__(self, names: tuple[str, ...], dt: float, csv_path: Path | None = None) -> None:
        self.names = names
        self.dt = dt
        self.robots: dict[str, RobotRecord] = {n: RobotRecord() for n in names}
        self.csv_path = csv_path
        self.rows_written = 0
        self._csv: Any = None
        self._lines = _CsvLines()
        self._written_upto = -1  # tick
        self._kept: list[dict[str, Any]] = []  # rows, when there is no file to write
        self._closed = False

    def _tick(self, t: float) -> int:
        return round(t / self.dt)

    def add_status(self, robot: str, status: RobotStatus) -> None:
        rec = self.robots.get(robot)
        if rec is None:
            return
        rec.status[self._tick(status.time)] = status
        if rec.final_status is None or status.time >= rec.final_status.time:
            rec.final_status = status

    def add_telemetry(self, robot: str, telemetry: Telemetry) -> None:
        rec = self.robots.get(robot)
        if rec is None:
            return
        if telemetry.decision:
            rec.decisions += 1
        if telemetry.final or telemetry.tick % round(1 / self.dt) == 0:
            rec.telemetry.setdefault(telemetry.tick, telemetry)
        if rec.final_telemetry is None or telemetry.time >= rec.final_telemetry.time:
            rec.final_telemetry = telemetry

    def add_exchange(self, robot: str, event: ExchangeEvent) -> None:
        rec = self.robots.get(robot)
        if rec is not None:
            rec.exchanges.append(event)

    def add_event(self, robot: str, event: RobotEvent) -> None:
        rec = self.robots.get(robot)
        if rec is not None and event.event == "death":
            rec.lives.append(event.lifetime)

    def complete(self, end_time: float, agents: set[str]) -> bool:
        """Every robot's status at ``end_time`` and the final telemetry of ``agents`` are in."""
        for name, rec in self.robots.items():
            st = rec.final_status
            if st is None or st.time < end_time - 1e-9:
                return False
            if name in agents and (rec.final_telemetry is None or not rec.final_telemetry.final):
                return False
        return True

    @property
    def sim_time(self) -> float:
        times = [r.final_status.time for r in self.robots.values() if r.final_status]
        return max(times, default=0.0)

    def live_points(self) -> float:
        return sum(r.final_status.total_task_points for r in self.robots.values() if r.final_status)

    def live_deaths(self) -> int:
        return sum(r.final_status.deaths for r in self.robots.values() if r.final_status)

    # ---- tables --------------------------------------------------------------------------

    def flush(self, lag_s: float = FLUSH_LAG_S) -> None:
        """Write the rows of every second at least ``lag_s`` older than the newest status."""
        newest = max((max(r.status) for r in self.robots.values() if r.status), default=-1)
        upto = newest - round(lag_s / self.dt)
        if upto > self._written_upto:
            self._emit(self._rows(upto, last=None))
            self._written_upto = upto

    def close(self) -> None:
        """Write what is left, the end of the world included, and close the file."""
        if self._closed:
            return
        self._closed = True
        self._emit(self._rows(None, last=self._last_tick()), header_only=True)
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    def rows(self) -> list[dict[str, Any]]:
        """Every row, in time then robot order: read back from the file, or kept."""
        if self.csv_path is None:
            return list(self._kept)
        with self.csv_path.open(newline="") as fh:
            return list(csv.DictReader(fh))

    def _emit(self, rows: list[tuple], header_only: bool = False) -> None:
        """Write rows of METRIC_COLUMNS' fields (or keep them, as dicts, without a file)."""
        if self.csv_path is None:
            self._kept += [dict(zip(METRIC_COLUMNS, row)) for row in rows]
            return
        if not rows and not header_only:
            return
        if self._csv is None:
            self._csv = self.csv_path.open("w", newline="")
            csv.writer(self._csv).writerow(METRIC_COLUMNS)
        line = self._lines.line
        self._csv.write("".join([line(row) for row in rows]))
        self._csv.flush()
        self.rows_written += len(rows)

    def _last_tick(self) -> int:
        per_second = round(1 / self.dt)
        ticks = [t for r in self.robots.values() for t in r.status if t % per_second == 0]
        return max(ticks, default=-1)

    def _rows(self, upto: int | None, last: int | None) -> list[tuple]:
        """The rows of the seconds up to tick ``upto`` (None: all), taken out of memory,
        each the fields of METRIC_COLUMNS in their order; ``last`` is the end of the
        world's tick, whose telemetry may be the agent's final sample."""
        per_second = round(1 / self.dt)
        ticks = sorted(
            {
                t
                for r in self.robots.values()
                for t in r.status
                if t % per_second == 0 and (upto is None or t <= upto)
            }
        )
        out = []
        for tick in ticks:
            for name in self.names:
                rec = self.robots[name]
                st = rec.status.get(tick)
                if st is None:
                    continue
                tel = rec.telemetry.get(tick)
                if tel is None and tick == last and rec.final_telemetry is not None:
                    # The agent's last word, stamped with the end of the world or, when the
                    # simulator's token went before its "ended" arrived, with its last frame.
                    tel = rec.final_telemetry if rec.final_telemetry.final else None
                out.append(
                    (  # METRIC_COLUMNS
                        round(st.time, 6),
                        name,
                        st.levels[0],
                        st.levels[1],
                        tel.thresholds[0] if tel else "",
                        tel.thresholds[1] if tel else "",
                        tel.state if tel else "",
                        tel.action if tel else "",
                        round(st.lifetime, 6),
                        round(st.task_points, 6),
                        round(st.total_task_points, 6),
                        st.deaths,
                        st.x,
                        st.y,
                        st.yaw,
                        tel.expert if tel else "",
                        tel.epsilon if tel else "",
                        tel.updates if tel else "",
                        tel.exchanges if tel else "",
                        int(st.commanded),
                    )
                )
        for rec in self.robots.values():  # what is written (or too late to be) goes
            for table in (rec.status, rec.telemetry):
                for t in [t for t in table if upto is None or t <= upto]:
                    del table[t]
        return out

    def robot_summary(self, name: str) -> dict[str, Any]:
        rec = self.robots[name]
        st = rec.final_status
        tel = rec.final_telemetry
        lives = list(rec.lives)
        if st is not None:
            lives.append(st.lifetime)  # the life still running at the end, censored
        return {
            "name": name,
            "task_points": round(st.total_task_points, 6) if st else 0.0,
            "deaths": st.deaths if st else 0,
            "mean_lifetime_s": round(sum(lives) / len(lives), 6) if lives else 0.0,
            "thresholds": list(tel.thresholds) if tel else None,
            "final_levels": list(st.levels) if st else None,
            "decisions": rec.decisions,
            "q_updates": tel.updates if tel else 0,
            "exchanges": {
                role: sum(1 for e in rec.exchanges if e.role == role and e.peers > 0)
                for role in ("asker", "peer", "death")
            },
            "exchange_answers_dropped": sum(e.dropped for e in rec.exchanges),
        }

    def exchange_rows(self) -> list[dict[str, Any]]:
        """One row per fusion (and per exchange whose answers were all dropped)."""
        rows = []
        for name in self.names:
            for e in self.robots[name].exchanges:
                rows.append(
                    {
                        "time": round(e.time, 6),
                        "robot": name,
                        "role": e.role,
                        "peers": e.peers,
                        "before_R": e.before[0],
                        "before_B": e.before[1],
                        "after_R": e.after[0],
                        "after_B": e.after[1],
                        "weights": " ".join(f"{w:.6g}" for w in e.weights),
                        "dropped": e.dropped,
                    }
                )
        rows.sort(key=lambda r: (r["time"], r["robot"], r["role"]))
        return rows


EXCHANGE_COLUMNS = (
    "time",
    "robot",
    "role",
    "peers",
    "before_R",
    "before_B",
    "after_R",
    "after_B",
    "weights",
    "dropped",
)


def write_metrics_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    _write_csv(path, rows, METRIC_COLUMNS)


def write_exchanges_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    _write_csv(path, rows, EXCHANGE_COLUMNS)


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        return value

    path.write_text(json.dumps(clean(summary), indent=2) + "\n")
