"""``swarm experiment``: statistics against scipy, fair world draws, resume, outputs."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
from scipy import stats

from swarm.experiment.figures import plot_experiment
from swarm.experiment.protocol import preset
from swarm.experiment.results import TIDY_COLUMNS, TidyError, load_tidy
from swarm.experiment.stats import compare, first_lasting_lead, mean_ci
from tests.procs import descendants, gone, gone_within


def test_mean_ci_on_known_data():
    ci = mean_ci([1, 2, 3, 4, 5])
    low, high = stats.t.interval(0.95, 4, loc=3, scale=stats.sem([1, 2, 3, 4, 5]))
    assert ci.mean == 3 and ci.n == 5
    assert ci.low == pytest.approx(low) and ci.high == pytest.approx(high)
    assert ci.high - ci.mean == pytest.approx(2.7764451 * math.sqrt(2.5) / math.sqrt(5))
    one = mean_ci([7.0])
    assert (one.mean, one.low, one.high) == (7.0, 7.0, 7.0)
    assert math.isnan(mean_ci([]).mean)


def test_tests_match_scipy_on_known_data():
    a, b = [5.1, 4.9, 6.2, 5.8, 6.0, 5.5], [4.1, 4.5, 3.9, 5.0, 4.4]
    c = compare("a", a, "b", b)
    t = stats.ttest_ind(a, b, equal_var=False)
    u = stats.mannwhitneyu(a, b, alternative="two-sided")
    assert (c.welch_t, c.welch_p) == pytest.approx((t.statistic, t.pvalue))
    assert (c.mannwhitney_u, c.mannwhitney_p) == pytest.approx((u.statistic, u.pvalue))
    assert c.welch_t > 3 and c.welch_p < 0.01
    assert math.isnan(compare("a", [1.0], "b", [2.0, 3.0]).welch_p)


def test_trials_with_one_value_are_compared_without_a_warning_on_the_terminal():
    # Every hybrid trial's robots lived 60 s: scipy warns of precision loss, which the
    # report's user would see amid the progress display.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = compare("hybrid", [60.0, 60.0], "rl", [58.0, 75.4])
    with pytest.warns(RuntimeWarning, match="Precision loss"):
        t = stats.ttest_ind([60.0, 60.0], [58.0, 75.4], equal_var=False)
    assert (c.welch_t, c.welch_p) == pytest.approx((t.statistic, t.pvalue))


def tidy_rows(modes: tuple[str, ...]) -> list[list[str]]:
    """trials.csv rows: two trials of each mode, one robot, at 0, 10 and 20 s."""
    rows = []
    for mode in modes:
        for k in range(2):
            for t in (0, 10, 20):
                rows.append(
                    [f"{mode}-00{k}", mode, str(1000 + k), f"{t}.0", "r0", f"{t}.0"]
                    + [f"{t * (k + 1) / 10}", f"{t * (k + 1) / 10}", "0", "0.4", "0.6"]
                )
    return rows


def swarm_plot(folder: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm", "plot", str(folder)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def write_tidy(folder: Path, rows: list[list[str]], extra: str = "") -> Path:
    path = folder / "trials.csv"
    lines = [",".join(TIDY_COLUMNS)] + [",".join(r) for r in rows]
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def test_malformed_rows_of_trials_csv_are_left_out_and_counted(tmp_path, caplog):
    rows = tidy_rows(("rl",))
    rows[1][5] = "nan"  # a NaN lifetime
    rows[2][3] = "late"  # a word for a time
    path = write_tidy(tmp_path, rows, extra="rl-000,rl,1000,30.0,r0\n")  # a cut line
    with caplog.at_level("WARNING", logger="swarm.experiment"):
        kept = load_tidy(path)
    assert len(kept) == len(rows) - 2
    assert "late" not in {r["time"] for r in kept}
    assert "left out 3 malformed rows (the first, line 3: lifetime is 'nan')" in caplog.text
    (tmp_path / "other.csv").write_text("trial,mode\nrl-000,rl\n")
    with pytest.raises(TidyError, match="not a trials.csv: no column seed"):
        load_tidy(tmp_path / "other.csv")


def test_figures_of_an_experiment_without_hybrid_trials_warn_of_nothing(tmp_path):
    write_tidy(tmp_path, tidy_rows(("random", "rl")))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's empty legend was one
        paths = plot_experiment(tmp_path)
    assert {p.name for p in paths} >= {"thresholds.png", "lifetime.png", "performance.png"}
    assert all(p.stat().st_size > 0 for p in paths)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("trial,mode\n", "is not a trials.csv"),
        (",".join(TIDY_COLUMNS) + "\n", "has no trial's rows to plot"),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "is not a trials.csv"),  # not text at all
    ],
)
def test_swarm_plot_of_a_trials_csv_with_nothing_to_plot_is_one_clear_line(
    tmp_path, text, expected
):
    data = text if isinstance(text, bytes) else text.encode()
    (tmp_path / "trials.csv").write_bytes(data)
    done = swarm_plot(tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("swarm: error:") and expected in done.stderr


def test_first_lasting_lead():
    times = [0, 1, 2, 3, 4]
    same = [1.0, 1.1, 0.9, 1.0]
    high = [5.0, 5.1, 4.9, 5.0]
    a = [same, high, same, high, high]  # ahead at 1, falls back at 2, ahead for good from 3
    b = [same, same, same, same, same]
    assert first_lasting_lead(times, a, b) == 3
    assert first_lasting_lead(times, b, a) is None


def test_trial_i_of_every_mode_gets_the_same_seed():
    p = preset("paper")
    assert p.trials == {"random": 10, "rl": 30, "hybrid": 30} and p.duration == 7200
    seeds = {}
    for t in p.all_trials():
        seeds.setdefault(t.index, set()).add(t.seed)
    assert all(len(s) == 1 for s in seeds.values())
    assert len({next(iter(s)) for s in seeds.values()}) == 30
    with pytest.raises(ValueError):
        preset("paper", modes=["greedy"])
    with pytest.raises(ValueError):
        preset("bogus")


def experiment(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "experiment",
            "quick",
            "--trials",
            "2",
            "--duration",
            "60",
            "--out",
            str(out),
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def test_an_interrupted_experiment_resumes_without_rerunning_anything(tmp_path):
    out = tmp_path / "exp"
    proc = experiment(out, "--jobs", "1")
    deadline = time.monotonic() + 180
    first = out / "trials" / "random-000" / "summary.json"
    while not first.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)  # waiting for an outcome, bounded by the deadline
    assert first.exists()
    os.kill(proc.pid, signal.SIGINT)
    proc.communicate(timeout=120)
    assert proc.returncode == 130
    # Trials that completed before the interruption (the interrupted one wrote a summary
    # too, marked not completed: that one is run again).
    done_before = {
        p: p.stat().st_mtime_ns
        for p in out.glob("trials/*/summary.json")
        if json.loads(p.read_text())["completed"]
    }
    assert first in done_before
    again = experiment(out, "--jobs", "2")
    text = again.communicate(timeout=300)[0]
    assert again.returncode == 0, text
    for path, mtime in done_before.items():
        assert path.stat().st_mtime_ns == mtime  # not rerun
    assert len(list(out.glob("trials/*/summary.json"))) == 6
    for name in ("trials.csv", "report.md", "report.html", "protocol.json"):
        assert (out / name).stat().st_size > 100
    for fig in ("thresholds", "lifetime", "performance", "final_performance"):
        assert (out / f"{fig}.png").stat().st_size > 5000
        assert (out / f"{fig}.svg").read_text().lstrip().startswith("<?xml")
    report = (out / "report.md").read_text()
    assert "hybrid vs rl" in report and "rl vs random" in report and "The paper beside" in report
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4
    # The same world in every mode: trial i starts the same robots at the same places with
    # the same thresholds.
    with (out / "trials.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["time"]) == 0.0]
    starts: dict[tuple[str, str], set] = {}
    for r in rows:
        index = r["trial"].split("-")[1]
        starts.setdefault((index, r["robot"]), set()).add((r["threshold_R"], r["threshold_B"]))
    assert all(len(s) == 1 for s in starts.values())
    positions: dict[tuple[str, str], set] = {}
    for folder in out.glob("trials/*"):
        index = folder.name.split("-")[1]
        with (folder / "metrics.csv").open() as fh:
            for r in csv.DictReader(fh):
                if float(r["time"]) == 0.0:
                    positions.setdefault((index, r["robot"]), set()).add((r["x"], r["y"]))
    assert all(len(s) == 1 for s in positions.values()) and len(positions) == 6
    # swarm plot redraws the figures from the CSV alone.
    for fig in out.glob("*.png"):
        fig.unlink()
    replot = swarm_plot(out)
    assert replot.returncode == 0, replot.stderr
    assert len(list(out.glob("*.png"))) == 4


def test_an_interrupted_experiment_in_process_stops_its_forked_trials(tmp_path):
    """Trials in process are forks of a warm server, each in a process group of its own:
    an interrupt still reaches every one, and each still writes its results."""
    out = tmp_path / "exp"
    proc = experiment(out, "--jobs", "2", "--transport", "inproc", "--duration", "7200")
    try:
        started = [out / "trials" / name / "metrics.csv" for name in ("random-000", "random-001")]
        deadline = time.monotonic() + 120
        while not all(p.exists() for p in started) and time.monotonic() < deadline:
            time.sleep(0.05)  # waiting for an outcome, bounded by the deadline
        assert all(p.exists() for p in started), proc.poll()
        tree = descendants(proc.pid)
        # the fork server (and multiprocessing's resource tracker), and the two trials,
        # each a session (and group) leader
        leaders = [p for p in tree if os.getsid(p) == p]
        assert len(leaders) == 2 and len(tree) >= 3, tree
        os.kill(proc.pid, signal.SIGINT)
        text = proc.communicate(timeout=120)[0]
        assert proc.returncode == 130, text
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # The fork server and multiprocessing's resource tracker leave when they see the
    # experiment end, a moment after it (under load, after the test looks).
    assert all(gone_within(p, 30) for p in tree), [p for p in tree if not gone(p)]
    for path in started:
        summary = json.loads((path.parent / "summary.json").read_text())
        assert summary["completed"] is False and 0 < summary["duration_s"] < 7200


def test_another_experiment_in_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "protocol.json").write_text('{"preset": "paper"}')
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "experiment", "quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "another experiment" in done.stderr


def test_an_experiment_in_process_gives_the_trials_an_experiment_over_zenoh_gives(tmp_path):
    outs = {}
    for transport in ("zenoh", "inproc"):
        out = tmp_path / transport
        cmd = [sys.executable, "-m", "swarm", "experiment", "quick", "--trials", "1"]
        cmd += ["--duration", "40", "--modes", "rl", "--modes", "hybrid", "--out", str(out)]
        cmd += ["--transport", transport]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
        assert json.loads((out / "protocol.json").read_text())["transport"] == transport
        outs[transport] = out
    assert "over the `inproc` transport" in (outs["inproc"] / "report.md").read_text()
    for trial in ("rl-000", "hybrid-000"):
        a, b = (outs[t] / "trials" / trial / "metrics.csv" for t in ("zenoh", "inproc"))
        assert a.read_text() == b.read_text(), trial


def test_an_unknown_transport_is_refused():
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "experiment", "quick", "--transport", "telepathy"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "unknown transport 'telepathy'" in done.stderr


_FORK_IMPORTS = """
import sys
import swarm.experiment.preload as preload
before = set(sys.modules)
try:
    preload.TRIAL_COMMAND(args=sys.argv[1:], prog_name="swarm")
except SystemExit as exc:
    print("exit", exc.code)
print("new modules:", sorted(set(sys.modules) - before))
"""


def test_a_trial_forked_from_the_warm_server_imports_nothing_more(tmp_path):
    """What the fork server preloads is all that an in-process trial uses: a fork that
    imported a module of its own would pay for it once per trial (typer's option
    conversion imported pydantic, about 0.1 s a trial, before the server parsed a
    trial's command line itself)."""
    args = ["run", "--mode", "hybrid", "--duration", "2", "--transport", "inproc"]
    args += ["--no-progress", "--no-plots", "--world-id", "warm", "--out", str(tmp_path)]
    done = subprocess.run(
        [sys.executable, "-c", _FORK_IMPORTS, *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = done.stdout.splitlines()
    assert "exit 0" in lines, done.stdout + done.stderr
    assert lines[-1] == "new modules: []"
    assert json.loads((tmp_path / "summary.json").read_text())["completed"]


def test_an_experiment_takes_its_worlds_robots(tmp_path):
    out = tmp_path / "x4"
    args = ["experiment", "quick", "--world", "paper-x4", "--trials", "1", "--duration", "2"]
    args += ["--modes", "rl", "--transport", "inproc", "--jobs", "1", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, "-m", "swarm", *args], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "protocol.json").read_text())["robots"] == 4
    with (out / "trials.csv").open() as fh:
        assert {r["robot"] for r in csv.DictReader(fh)} == {"r0", "r1", "r2", "r3"}
