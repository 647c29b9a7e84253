"""``swarm run`` end to end: real simulator and agent processes over Zenoh on loopback."""

from __future__ import annotations

import csv
import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.children import log_tail
from swarm.cli import print_summary
from swarm.cores import RELAY_ZENOH_RUNTIME, allowed_cores, pin, placement, relay_env
from tests.procs import children as children_of
from tests.procs import gone

RUN_TIMEOUT_S = 240


def swarm_run(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm", "run", "--no-progress", "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )


def numbers(summary: dict) -> dict:
    """A summary without what depends on the wall clock."""
    return {
        k: v for k, v in summary.items() if k not in ("wall_s", "wall_total_s", "real_time_factor")
    }


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    results = []
    for name in ("a", "b"):
        out = base / name
        done = swarm_run(out, "--duration", "90", "--seed", "7", "--mode", "rl")
        assert done.returncode == 0, done.stderr
        results.append((out, done.stdout))
    return results


def test_run_writes_summary_metrics_and_plots(two_runs):
    out, stdout = two_runs[0]
    assert stdout.rstrip().splitlines()[-1] == (
        f"results in {out}/ (summary.json, metrics.csv, levels.png, logs/, paths.png, "
        "performance.png, thresholds.png)"
    )
    summary = json.loads((out / "summary.json").read_text())
    for key in ("duration_s", "wall_s", "real_time_factor", "seed", "mode", "robots"):
        assert key in summary
    assert summary["duration_s"] == 90.0
    assert summary["completed"] is True
    assert summary["seed"] == 7 and summary["mode"] == "rl"
    assert [r["name"] for r in summary["robots"]] == ["r0", "r1", "r2"]
    for robot in summary["robots"]:
        assert set(robot) >= {"name", "task_points", "deaths", "mean_lifetime_s", "thresholds"}
        assert len(robot["thresholds"]) == 2
        assert all(0.1 <= t <= 0.9 for t in robot["thresholds"])
    with (out / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 91  # one row per robot per simulated second, 0..90
    assert {r["robot"] for r in rows} == {"r0", "r1", "r2"}
    assert all(r["action"] in ("refuel_R", "refuel_B", "work") for r in rows)
    final = {r["robot"]: r for r in rows if float(r["time"]) == 90.0}
    for robot in summary["robots"]:
        assert float(final[robot["name"]]["total_task_points"]) == pytest.approx(
            robot["task_points"]
        )
    for png in ("levels.png", "paths.png", "performance.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    # A run that goes as it should warns of nothing: not even the simulator's token,
    # which its end drops just before the agents hear that the world ended.
    logs = sorted((out / "logs").glob("*.log"))
    assert [p.name for p in logs] == ["r0.log", "r1.log", "r2.log", "sim.log"]
    for path in logs:
        warned = [line for line in path.read_text().splitlines() if " WARNING " in line]
        assert warned == [], (path.name, warned)
    assert "the logs hold" not in stdout


def test_the_parts_warnings_are_summed_up_before_the_last_line(tmp_path):
    # x1e6 real time: the simulator cannot keep the pace, and says so in its own log.
    out = tmp_path / "fast"
    done = swarm_run(out, "--robots", "1", "--rtf", "1e6", "--duration", "5", "--no-plots")
    assert done.returncode == 0, done.stderr
    said = done.stdout.rstrip().splitlines()[-2]
    total = sum(" WARNING " in line for line in (out / "logs" / "sim.log").read_text().splitlines())
    assert total >= 2  # the first reset, and the count at the end
    assert said.startswith(f"the logs hold {total} warnings (sim.log {total}); the first, in ")
    assert "; the first, in sim.log: swarm.sim: real time lags by " in said
    assert said.endswith("ms; resetting the schedule (1 so far)")


def test_the_last_line_names_a_folder_with_brackets_as_it_is(tmp_path, capsys):
    out = tmp_path / "[t1]"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    summary = {"mode": "rl", "seed": 1, "duration_s": 1.0, "wall_s": 1.0}
    summary |= {"real_time_factor": 1.0, "robots": [], "totals": {"task_points": 0, "deaths": 0}}
    print_summary(summary, out)
    assert capsys.readouterr().out.rstrip().splitlines()[-1] == f"results in {out}/ (summary.json)"


def test_same_seed_gives_the_same_numbers(two_runs):
    (out_a, _), (out_b, _) = two_runs
    a, b = (json.loads((out / "summary.json").read_text()) for out in (out_a, out_b))
    assert numbers(a) == numbers(b)
    assert (out_a / "metrics.csv").read_text() == (out_b / "metrics.csv").read_text()


def test_another_seed_gives_other_numbers(two_runs, tmp_path):
    done = swarm_run(tmp_path / "c", "--duration", "90", "--seed", "8", "--no-plots")
    assert done.returncode == 0, done.stderr
    # The last line names what the run wrote: no plots here.
    assert done.stdout.rstrip().splitlines()[-1].endswith("(summary.json, metrics.csv, logs/)")
    out_a = two_runs[0][0]
    a = json.loads((out_a / "summary.json").read_text())
    c = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert [r["thresholds"] for r in a["robots"]] != [r["thresholds"] for r in c["robots"]]
    # The world's draws differ too: spawn points, hence the first positions.
    first = lambda out: (out / "metrics.csv").read_text().splitlines()[1:4]  # noqa: E731
    assert [row.split(",")[12:14] for row in first(out_a)] != [
        row.split(",")[12:14] for row in first(tmp_path / "c")
    ]


def start_long_run(
    out: Path, until: str, *extra: str, env: dict[str, str] | None = None
) -> tuple[subprocess.Popen[str], list[int]]:
    """A 2-hour ``swarm run`` in the background, and its children's PIDs once its log says
    ``until``."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "run",
            "--no-progress",
            "--out",
            str(out),
            "--duration",
            "7200",
            "--log-level",
            "info",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        env=env,
    )
    assert proc.stdout is not None
    for line in proc.stdout:
        if until in line:
            return proc, children_of(proc.pid)
    proc.wait()
    raise AssertionError(f"the run ended before it said {until!r}")


def test_sigint_stops_everything_and_still_writes_results(tmp_path):
    out = tmp_path / "interrupted"
    proc, children = start_long_run(out, "simulated 100 s")
    try:
        assert len(children) == 4  # the simulator and three agents
        os.kill(proc.pid, signal.SIGINT)
        rest = proc.communicate(timeout=60)[0]
        assert proc.returncode == 130, rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for pid in children:
        assert gone(pid)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False
    assert 0 < summary["duration_s"] < 7200
    assert (out / "metrics.csv").read_text().count("\n") > 3


def test_bad_options_fail_with_one_line(tmp_path):
    for args, text in (
        (["--mode", "greedy"], "unknown mode"),
        (["--world", str(tmp_path / "missing.toml")], "no world file"),
        (["--rtf", "fast"], "--rtf"),
        (["--duration", "-5"], "--duration"),
    ):
        done = swarm_run(tmp_path / "x", *args)
        assert done.returncode == 2, (args, done.stderr)
        assert text in done.stderr
        assert "Traceback" not in done.stderr


def test_bad_world_file_is_a_clear_error(tmp_path):
    world = tmp_path / "bad.toml"
    world.write_text("[world]\nwidth = 'wide'\n")
    done = swarm_run(tmp_path / "x", "--world", str(world))
    assert done.returncode == 2
    assert "world.width" in done.stderr and "Traceback" not in done.stderr


def _logs(folder: Path) -> str:
    """Every log's last lines, for a failure's message."""
    return "\n".join(f"--- {p.name}\n{log_tail(p)}" for p in sorted(folder.glob("*.log")))


def test_children_die_with_a_killed_run(tmp_path):
    proc, children = start_long_run(tmp_path / "k", "world is running")
    try:
        assert len(children) == 4
        roles = {pid: _role(pid) for pid in children}
        watchers = {pid: os.pidfd_open(pid) for pid in children}  # readable once it exits
        proc.kill()  # SIGKILL: no chance to clean up; the children must notice by themselves
        proc.wait(timeout=30)
        for pid, fd in watchers.items():
            ready, _, _ = select.select([fd], [], [], 60)
            os.close(fd)
            assert ready, f"child {pid} ({roles[pid]}) outlived its killed parent\n" + _logs(
                tmp_path / "k" / "logs"
            )
    finally:
        for pid in children:
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_world_file_with_named_robots(tmp_path):
    world = tmp_path / "small.toml"
    world.write_text(
        "[world]\nname = 'small'\nwidth = 5.0\nheight = 4.0\nrobot_names = ['alpha', 'beta']\n"
        "robots = 2\n"
        "[[world.stations]]\nresource = 'R'\nx = 0.0\ny = 4.0\n"
        "[[world.stations]]\nresource = 'B'\nx = 5.0\ny = 0.0\n"
        "[world.task_area]\nx = 0.0\ny = 2.0\n"
    )
    out = tmp_path / "small"
    # No --robots: the world's own robots.
    done = swarm_run(out, "--world", str(world), "--duration", "40", "--mode", "random")
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["robots"]] == ["alpha", "beta"]
    assert summary["config"]["world"]["width"] == 5.0
    assert summary["mode"] == "random"
    with (out / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert all(0 <= float(r["x"]) <= 5.0 and 0 <= float(r["y"]) <= 4.0 for r in rows)


@pytest.mark.parametrize(
    ("robots", "cores", "expected"),
    [(1, 2, 1), (3, 2, 1), (10, 2, 1), (11, 2, 11), (30, 2, 30), (100, 2, 100)]
    + [(300, 2, 300), (301, 2, 151), (1000, 2, 500), (1000, 8, 250), (1000, 1, 1000)],
)
def test_many_robots_share_hosts_by_default(robots, cores, expected):
    """`swarm run --robots 100` does not start 100 interpreters on 2 cores."""
    from swarm.run import default_agents_per_process

    assert default_agents_per_process(robots, cores) == expected


def test_in_process_one_host_takes_every_robot_in_laid_out_batches():
    """In process a host is a pass of the tick, not a process: by default one host takes
    every robot, in batches that go as arrays (swarm.carried: the in-memory bus carries
    no bytes for them), which lets it answer a tick in one compiled call."""
    from swarm.cli import inproc_parts
    from swarm.config import load_config
    from swarm.run import default_agents_per_process, default_hosting

    assert default_hosting(30, "inproc") == 30
    assert default_hosting(30, "zenoh") == default_agents_per_process(30)
    parts = inproc_parts(load_config("paper"), "rl", 1, "hosting", 10.0, None)
    for robots in (("r0", "r1", "r2"), ("r0",)):
        host = parts.host(robots)
        assert host.options.robots == robots
        assert host.options.batch is True
        assert host.inbox.takes_carried("batch")


def _role(pid: int) -> str:
    words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return words[3].decode()  # python -m swarm ROLE ...


def _environ(pid: int) -> dict[str, str]:
    pairs = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(p.decode(errors="replace").split("=", 1) for p in pairs if b"=" in p)


def _thread_names(pid: int) -> list[str]:
    names = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            names.append((task / "comm").read_text().strip())
        except FileNotFoundError:
            continue  # a thread that has just ended
    return names


def _policies(pid: int) -> set[int]:
    """The scheduling policies of all of a process's threads (its Zenoh threads among
    them: the process's main thread alone would not show that they inherit it)."""
    tasks = list(Path(f"/proc/{pid}/task").iterdir())
    assert len(tasks) > 1
    found = set()
    for task in tasks:
        try:
            found.add(os.sched_getscheduler(int(task.name)))
        except ProcessLookupError:
            continue  # a thread that has just ended
    return found


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_the_simulator_and_each_agent_keep_to_cores_of_their_own(tmp_path, clock):
    """swarm.cores: the simulator on the first allowed core, the agents on the others in
    turn (then the simulator's); with a single core, nobody is pinned. In lockstep on
    pinned cores every thread of theirs runs under SCHED_BATCH, and Zenoh runs no
    accepting or linking threads of its own (RELAY_ZENOH_RUNTIME); in real time the
    defaults hold."""
    cores = allowed_cores()
    extra = ("--rtf", "20") if clock == "realtime" else ()
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    proc, children = start_long_run(tmp_path / "pinned", "world is running", *extra, env=env)
    try:
        placed = {pid: (_role(pid), os.sched_getaffinity(pid)) for pid in children}
        policies = {pid: _policies(pid) for pid in children}
        runtimes = {pid: _environ(pid).get("ZENOH_RUNTIME") for pid in children}
        threads = {pid: _thread_names(pid) for pid in children}
    finally:
        os.kill(proc.pid, signal.SIGINT)
        proc.communicate(timeout=60)
    relay = clock == "lockstep" and len(cores) >= 2
    expected = {os.SCHED_BATCH} if relay else {os.sched_getscheduler(0)}  # ours: inherited
    assert all(found == expected for found in policies.values()), policies
    assert set(runtimes.values()) == {RELAY_ZENOH_RUNTIME if relay else None}
    own = [any(t.startswith(("acc-", "net-")) for t in names) for names in threads.values()]
    assert own == [not relay] * len(children), threads
    sims = [given for role, given in placed.values() if role == "sim"]
    agents = sorted((min(given), len(given)) for role, given in placed.values() if role == "agent")
    assert len(sims) == 1 and len(agents) == 3
    if len(cores) >= 2:
        assert sims == [{cores[0]}]
        turn = cores[1:] + cores[:1]
        assert agents == sorted((turn[k % len(turn)], 1) for k in range(3))
    else:
        assert sims == [set(cores)] and agents == [(min(cores), len(cores))] * 3


@pytest.mark.parametrize(
    ("hosts", "cores", "sim", "agents"),
    [
        (3, [0, 1], {0}, [{1}, {0}, {1}]),
        (1, [2, 5, 7], {2}, [{2}]),  # a single host works in turn with the simulator
        (2, [2, 5, 7], {2}, [{5}, {7}]),
        (4, [0, 1, 2], {0}, [{1}, {2}, {0}, {1}]),
        (2, [3], None, [None, None]),
        (0, [0, 1], {0}, []),
    ],
)
def test_cores_placement(hosts, cores, sim, agents):
    assert placement(hosts, cores) == (sim, agents)


def test_a_relays_zenoh_runtime_gives_way_to_the_users():
    assert relay_env({"A": "1"}) == {"ZENOH_RUNTIME": RELAY_ZENOH_RUNTIME, "A": "1"}
    own = "(rx: (worker_threads: 4))"
    assert relay_env({"ZENOH_RUNTIME": own}) == {"ZENOH_RUNTIME": own}


def test_pin_sets_the_cores_and_the_batch_policy_and_only_logs_a_failure(caplog):
    core = allowed_cores()[0]
    live = subprocess.Popen(["sleep", "60"])
    try:
        pin(live.pid, {core}, batch=True)
        assert os.sched_getaffinity(live.pid) == {core}
        assert os.sched_getscheduler(live.pid) == os.SCHED_BATCH
    finally:
        live.kill()
        live.wait()
    gone_pid = live.pid  # reaped: there is no such process now
    with caplog.at_level("WARNING", logger="swarm.cores"):
        pin(gone_pid, {core}, batch=True)
    assert [r.getMessage().split(":")[0] for r in caplog.records] == [
        f"could not pin process {gone_pid} to cores [{core}]",
        f"could not run process {gone_pid} under SCHED_BATCH",
    ]


def test_the_monitor_of_a_zenoh_run_does_not_load_numba(tmp_path):
    """The compiled kernels are the simulator's and the agents': numba and LLVM cost a
    process about 100 MiB, which the monitor of ``swarm run`` over Zenoh does not need."""
    out = tmp_path / "run"
    script = (
        "import sys\n"
        "from swarm.cli import main\n"
        f"sys.argv = ['swarm', 'run', '--duration', '5', '--no-plots', '--no-progress',"
        f" '--out', {str(out)!r}]\n"
        "try:\n"
        "    main()\n"
        "finally:\n"
        "    print('numba loaded:', 'numba' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=RUN_TIMEOUT_S
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["completed"]
    assert done.stdout.strip().splitlines()[-1] == "numba loaded: False"
