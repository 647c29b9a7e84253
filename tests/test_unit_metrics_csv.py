"""swarm.metrics makes metrics.csv's rows by formatting their fields: the same bytes as the
csv module's writer, for any row a run can make and any strings a sample can bring."""

from __future__ import annotations

import csv
import io

from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.messages import RobotStatus, Telemetry
from swarm.metrics import METRIC_COLUMNS, Metrics, _CsvLines

FIELD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=12),
    st.sampled_from(["", "r0", "work", "refuel_B", "a,b", 'say "hi"', "two\nlines", "cr\r"]),
)


def by_the_csv_module(rows: list[tuple]) -> str:
    out = io.StringIO()
    csv.writer(out).writerows(rows)
    return out.getvalue()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(*([FIELD] * len(METRIC_COLUMNS))), max_size=5))
def test_a_row_is_what_the_csv_module_writes(rows):
    lines = _CsvLines()
    assert "".join(lines.line(row) for row in rows) == by_the_csv_module(rows)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(st.one_of(FIELD, st.none()), min_size=1, max_size=3), max_size=5))
def test_a_short_row_or_one_with_none_is_what_the_csv_module_writes(rows):
    lines = _CsvLines()
    rows = [tuple(row) for row in rows]
    assert "".join(lines.line(row) for row in rows) == by_the_csv_module(rows)


def test_a_runs_file_is_what_the_csv_module_writes(tmp_path):
    metrics = Metrics(("r0", "r1"), 0.1, tmp_path / "metrics.csv")
    for second in range(5):
        for name, action in (("r0", "work"), ("r1", 'odd, "quoted"\naction')):
            status = RobotStatus(
                float(second), True, 1.5 * second, 0.1, 0, 0.2, 1.0, -0.0, 3.14, (0.5, 0.25), True
            )
            metrics.add_status(name, status)
            telemetry = Telemetry(
                second * 10,
                float(second),
                "rl",
                4,
                action,
                True,
                0.25,
                (0.3, 0.45),
                1.5,
                0.29,
                7,
                tuple(float(k) for k in range(27)),
                1,
                False,
                0,
            )
            metrics.add_telemetry(name, telemetry)
    metrics.close()
    rows = [tuple(row.values()) for row in metrics.rows()]
    assert len(rows) == 10 and any("\n" in value for row in rows for value in row)
    written = (tmp_path / "metrics.csv").read_bytes()
    assert written == by_the_csv_module([METRIC_COLUMNS, *rows]).encode()
