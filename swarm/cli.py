"""The ``swarm`` command line: the only module that knows both the simulator and the agents.

Exit codes: 0 success, 1 failure, 2 bad usage or configuration; errors are one line.
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import math
import os
import signal
import sys
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from swarm import __version__
from swarm.config import ConfigError, SwarmConfig, load_config
from swarm.keys import check_name
from swarm.signals import on_stop_signal
from swarm.transport import Endpoints, TransportError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="zenoh-swarm: cooperatively learning robots (Richert et al. 2006) over Eclipse Zenoh.",
)

WorldOpt = Annotated[
    str,
    typer.Option(
        "--world",
        help="Built-in world (paper; paper-xN: its arena scaled to N robots) or a TOML file.",
    ),
]
RobotsOpt = Annotated[
    int | None, typer.Option("--robots", min=0, help="Number of robots (default: the world's).")
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Run seed: world draws and agent streams.")]
WorldIdOpt = Annotated[
    str, typer.Option("--world-id", help="Key prefix swarm/<id>: worlds with other ids never mix.")
]
ListenOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--listen", help="Zenoh endpoint to listen on (repeatable). Default tcp/127.0.0.1:0."
    ),
]
ConnectOpt = Annotated[
    list[str] | None, typer.Option("--connect", help="Zenoh endpoint to connect to (repeatable).")
]
ZenohConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--zenoh-config", help="A Zenoh json5 configuration file (replaces the defaults)."
    ),
]
LogLevelOpt = Annotated[str, typer.Option("--log-level", help="debug, info, warning or error.")]
LowLatencyOpt = Annotated[
    bool,
    typer.Option(
        help="Zenoh's low-latency transport on links to parts that ask for it too, while "
        "this part's samples cannot be larger than it takes (swarm run asks for it)."
    ),
]


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"swarm: error: {message}", err=True)
    raise typer.Exit(code)


def setup_logging(level: str, role: str) -> None:
    numeric = logging.getLevelName(level.upper())
    if not isinstance(numeric, int):
        fail(f"unknown log level {level!r}")
    logging.basicConfig(
        level=numeric,
        stream=sys.stderr,
        format=f"%(asctime)s {role} %(levelname)s %(name)s: %(message)s",
    )


def die_with_parent() -> None:
    """A child started by ``swarm run`` gets SIGTERM when its parent dies (Linux)."""
    if os.environ.get("SWARM_DIE_WITH_PARENT") != "1" or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:
        sys.exit(1)


def parse_rtf(value: str, option: str = "--rtf") -> float | None:
    if value.strip().lower() in ("max", "lockstep", ""):
        return None
    try:
        rtf = float(value)
    except ValueError:
        rtf = math.nan
    if not (rtf > 0 and math.isfinite(rtf)):
        fail(f"{option} must be 'max' or a positive number, not {value!r}")
    return rtf


def world_id_ok(world_id: str) -> str:
    try:
        return check_name("--world-id", world_id)
    except ValueError as exc:
        fail(str(exc))
        raise  # unreachable


def get_config(world: str, robots: int | None) -> SwarmConfig:
    try:
        return load_config(world, robots)
    except ConfigError as exc:
        fail(str(exc))
        raise  # unreachable


def endpoints(
    listen: list[str] | None,
    connect: list[str] | None,
    zenoh_config: Path | None,
    mode: str = "peer",
    low_latency: bool = False,
) -> Endpoints:
    return Endpoints.from_options(listen, connect, mode, zenoh_config, low_latency)


@app.command()
def sim(
    world: WorldOpt = "paper",
    robots: RobotsOpt = None,
    seed: SeedOpt = 1,
    duration: Annotated[
        float | None, typer.Option(help="Stop after this many simulated seconds (default: never).")
    ] = None,
    rtf: Annotated[
        str, typer.Option(help="'max': lockstep, as fast as the agents answer; X: real time x X.")
    ] = "max",
    world_id: WorldIdOpt = "default",
    wait_for_agents: Annotated[
        bool, typer.Option(help="Lockstep: start stepping only when every robot has an agent.")
    ] = True,
    observer: Annotated[
        list[str] | None,
        typer.Option(help="Also wait for this observer's liveliness token before the first step."),
    ] = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="Save the world to this file, and resume it from there at start."),
    ] = None,
    checkpoint_every: Annotated[
        float, typer.Option(help="Simulated seconds between world checkpoints.")
    ] = 60.0,
    fresh: Annotated[
        bool, typer.Option(help="Start a new world even if the checkpoint exists.")
    ] = False,
    low_latency: LowLatencyOpt = False,
    log_level: LogLevelOpt = "info",
) -> None:
    """Run the simulator: pymunk physics behind each robot's Pioneer 2DX key space."""
    die_with_parent()
    setup_logging(log_level, "sim")
    cfg = get_config(world, robots)
    world_id_ok(world_id)
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        fail("--duration must be a positive number of simulated seconds")
    from simulator.driver import SimOptions, run_simulator

    options = SimOptions(
        world_id=world_id,
        seed=seed,
        duration=duration,
        rtf=parse_rtf(rtf),
        wait_for_agents=wait_for_agents,
        observers=tuple(observer or ()),
        endpoints=endpoints(listen, connect, zenoh_config, low_latency=low_latency),
        checkpoint=checkpoint,
        checkpoint_every_s=checkpoint_every,
        fresh=fresh,
    )
    if not (checkpoint_every > 0 and math.isfinite(checkpoint_every)):
        fail("--checkpoint-every must be a positive number of simulated seconds")
    try:
        raise typer.Exit(run_simulator(cfg, options))
    except (TransportError, ValueError) as exc:
        fail(str(exc))


@app.command()
def agent(
    robot: Annotated[
        list[str],
        typer.Option("--robot", help="A robot to drive (repeat to host several agents)."),
    ],
    mode: Annotated[str, typer.Option(help="random, rl or hybrid.")] = "rl",
    world: WorldOpt = "paper",
    robots: RobotsOpt = None,
    seed: SeedOpt = 1,
    world_id: WorldIdOpt = "default",
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    batch: Annotated[
        bool | None,
        typer.Option(
            help="One batched sample per tick for all hosted robots "
            "(default: when hosting more than one)."
        ),
    ] = None,
    checkpoint_dir: Annotated[
        Path | None,
        typer.Option(help="Save the learning state here, and resume from it at start."),
    ] = None,
    checkpoint_every: Annotated[
        float, typer.Option(help="Simulated seconds between checkpoints (also at exit).")
    ] = 60.0,
    low_latency: LowLatencyOpt = False,
    log_level: LogLevelOpt = "info",
) -> None:
    """Run agents: behaviours, Q-learning and (hybrid) the knowledge exchange.

    Each --robot gets its own agent, with its own state and random streams, in this
    process."""
    die_with_parent()
    setup_logging(log_level, f"agent-{robot[0]}" if len(robot) == 1 else f"agents-{robot[0]}")
    cfg = get_config(world, robots)
    world_id_ok(world_id)
    from agents.host import AgentOptions, run_agents
    from agents.learning import MODES

    if mode not in MODES:
        fail(f"unknown mode {mode!r}: one of {', '.join(MODES)}")
    if not (checkpoint_every > 0 and math.isfinite(checkpoint_every)):
        fail("--checkpoint-every must be a positive number of simulated seconds")
    names = cfg.world.names()
    unknown = [r for r in robot if r not in names]
    if unknown:
        fail(
            f"no robot {unknown[0]!r} in world {cfg.world.name} ({', '.join(names)}); "
            "give the agent the simulator's --world and --robots"
        )
    try:
        options = AgentOptions(
            tuple(robot),
            mode,
            seed,
            world_id,
            endpoints(listen, connect, zenoh_config, low_latency=low_latency),
            batch=batch,
            checkpoint_dir=checkpoint_dir,
            checkpoint_every_s=checkpoint_every,
        )
        raise typer.Exit(run_agents(cfg, options))
    except (TransportError, ValueError) as exc:
        fail(str(exc))


@app.command()
def run(
    robots: RobotsOpt = None,
    mode: Annotated[
        str, typer.Option(help="random, rl, or hybrid (with the knowledge exchange).")
    ] = "rl",
    duration: Annotated[float, typer.Option(help="Simulated seconds.")] = 7200.0,
    seed: SeedOpt = 1,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default: runs/<date>-<mode>-s<seed>).")
    ] = None,
    rtf: Annotated[
        str, typer.Option(help="'max': lockstep, as fast as possible; X: real time x X.")
    ] = "max",
    world: WorldOpt = "paper",
    world_id: WorldIdOpt = "run",
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    plots: Annotated[bool, typer.Option(help="Draw the PNG plots.")] = True,
    record_to: Annotated[
        Path | None, typer.Option("--record", help="Also record the session into this log.")
    ] = None,
    transport: Annotated[
        str,
        typer.Option(
            help="zenoh: separate processes over Zenoh; inproc: the same parts in this "
            "process on an in-memory bus, the agents' ticks in the simulator's thread (the "
            "same code and, in lockstep, the same results)."
        ),
    ] = "zenoh",
    agents_per_process: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Agents hosted by each agent process (default: one process per agent up "
            "to 10 robots, else one host per 300 robots, at most one per core; in "
            "process, one host for all).",
        ),
    ] = None,
    pin_cores: Annotated[
        bool,
        typer.Option(
            help="Keep the simulator and each agent process on cores of their own (over "
            "Zenoh, with two cores or more): a lockstep tick is a relay, and each part then "
            "finds its caches as it left them. In lockstep they also run under SCHED_BATCH, "
            "with Zenoh's receiving tasks on one thread (swarm/cores.py)."
        ),
    ] = True,
    log_level: LogLevelOpt = "warning",
) -> None:
    """Start a simulator and agent processes on loopback, and write their results.

    --out gets summary.json, metrics.csv and the plots."""
    die_with_parent()
    setup_logging(log_level, "run")
    cfg = get_config(world, robots)
    if not cfg.world.names():
        fail("swarm run needs at least one robot (--robots, or the world file's)")
    world_id_ok(world_id)
    from agents.learning import MODES

    if mode not in MODES:
        fail(f"unknown mode {mode!r}: one of {', '.join(MODES)}")
    if not (duration > 0 and math.isfinite(duration)):
        fail("--duration must be a positive number of simulated seconds")
    from swarm.files import make_folder
    from swarm.run import TRANSPORTS, RunError, RunOptions, SwarmRun, default_hosting

    if transport not in TRANSPORTS:
        fail(f"unknown transport {transport!r}: {' or '.join(TRANSPORTS)}")
    if transport == "inproc" and record_to is not None:
        fail("--record needs --transport zenoh: the recorder is a process of its own")

    if out is None:
        out = Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-{mode}-s{seed}"
    options = RunOptions(
        robots=len(cfg.world.names()),
        mode=mode,
        duration=duration,
        seed=seed,
        out=out,
        rtf=parse_rtf(rtf),
        world=world,
        world_id=world_id,
        progress=progress,
        plots=plots,
        record=record_to,
        transport=transport,
        agents_per_process=agents_per_process or default_hosting(len(cfg.world.names()), transport),
        pin_cores=pin_cores,
        # Only in process: making the parts imports the simulator (and numba).
        inproc=(
            inproc_parts(cfg, mode, seed, world_id, duration, parse_rtf(rtf))
            if transport == "inproc"
            else None
        ),
    )
    if record_to is not None and record_to.exists():
        fail(f"{record_to} exists; the recorder never overwrites a log")
    # The folders last, once every option is known good, and before any process starts
    # (SwarmRun.run checks them again, for its other users).
    try:
        make_folder(out, RunError, "the run's results")
        if record_to is not None:
            make_folder(record_to.parent, RunError, "the recording")
    except RunError as exc:
        fail(str(exc))
    swarm_run = SwarmRun(cfg, options)
    on_stop_signal(swarm_run.request_stop)
    try:
        summary = swarm_run.run()
    except RunError as exc:
        fail(str(exc), code=1)
    except TransportError as exc:
        fail(str(exc), code=1)
    print_summary(summary, out)
    if not summary["completed"]:
        raise typer.Exit(1 if not swarm_run.stop_requested else 130)


# In process every host takes the sense batch with its frames laid out (swarm.carried's
# LaidOutBatch: no bytes made or read) and answers with a command batch, which lets it
# answer a tick in one compiled call (AgentHost's batched ticks). Measured (`swarm run
# --transport inproc --robots 3 --duration 3000 --no-progress`, wall_s): 3.45, 3.53, 3.31 s
# against 4.53, 4.01, 3.94 s for each agent taking its robot's frame with its layout.


def inproc_parts(
    cfg: SwarmConfig, mode: str, seed: int, world_id: str, duration: float, rtf: float | None
) -> Any:
    """How ``swarm run --transport inproc`` makes its simulator and agent hosts."""
    from agents.host import AgentHost, AgentOptions
    from agents.scheduler import HostScheduler
    from simulator.driver import SimDriver, SimOptions
    from swarm.run import InprocParts

    scheduler = HostScheduler()  # the hosts' ticks run in the simulator's thread

    def sim(observers: tuple[str, ...]) -> SimDriver:
        options = SimOptions(world_id, seed, duration, rtf, observers=observers)
        driver = SimDriver(cfg, options)
        driver.inbox.on_idle = scheduler.pump
        return driver

    def host(robots: tuple[str, ...]) -> AgentHost:
        options = AgentOptions(robots, mode, seed, world_id, batch=True)
        return AgentHost(cfg, options, scheduler)

    return InprocParts(sim, host)


def print_summary(summary: dict, out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    from swarm.children import log_warnings

    table = Table(
        title=f"{summary['mode']} run, seed {summary['seed']}: "
        f"{summary['duration_s']:.0f} s simulated in {summary['wall_s']:.1f} s "
        f"(x{summary['real_time_factor']})"
    )
    for column in ("robot", "task points", "deaths", "mean lifetime (s)", "thresholds R, B"):
        table.add_column(column, justify="right")
    for r in summary["robots"]:
        th = r["thresholds"]
        table.add_row(
            r["name"],
            f"{r['task_points']:.1f}",
            str(r["deaths"]),
            f"{r['mean_lifetime_s']:.1f}",
            f"{th[0]:.3f}, {th[1]:.3f}" if th else "-",
        )
    totals = summary["totals"]
    table.add_row("all", f"{totals['task_points']:.1f}", str(totals["deaths"]), "", "")
    console = Console()
    console.print(table)
    warned = log_warnings(out / "logs")
    if warned:
        total = sum(len(lines) for lines in warned.values())
        where = ", ".join(f"{name} {len(lines)}" for name, lines in warned.items())
        name, lines = next(iter(warned.items()))
        console.print(
            f"the logs hold {total} warning{'s' if total > 1 else ''} ({where}); the first, "
            f"in {name}: {lines[0]}",
            soft_wrap=True,
            markup=False,
            highlight=False,
        )
    # Not folded at the terminal's width: scripts read this line.
    line = f"results in {out}/ ({', '.join(written_files(out))})"
    console.print(line, soft_wrap=True, markup=False, highlight=False)


def written_files(out: Path) -> list[str]:
    """What ``out`` holds after a run, for its last line: the tables first, then the rest
    (a folder used again holds the files of the runs before too)."""
    first = ("summary.json", "metrics.csv", "exchanges.csv")
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir())
    return [n for n in first if n in names] + [n for n in names if n not in first]


@app.command()
def record(
    out: Annotated[Path, typer.Option("--out", help="The log file to write (must not exist).")],
    world_id: WorldIdOpt = "default",
    world: Annotated[
        str | None, typer.Option(help="World (name or TOML) to note in the header, if known.")
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Seed to note in the header, if known.")] = None,
    robots: RobotsOpt = None,
    stop_at_end: Annotated[bool, typer.Option(help="Stop when the world says it ended.")] = True,
    wait_for_agents: Annotated[
        bool,
        typer.Option(
            help="With --world: declare the observer token only once every robot's agent is "
            "seen, so that no agent sample is missed."
        ),
    ] = False,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    one_way_gossip: Annotated[
        bool,
        typer.Option(
            help="Open a link to a peer learnt by gossip only if this peer's id is the "
            "greater, as parts with --low-latency do (swarm run asks for it beside them)."
        ),
    ] = False,
    log_level: LogLevelOpt = "info",
) -> None:
    """Record every sample of a world into a crash-safe, append-only log."""
    die_with_parent()
    setup_logging(log_level, "record")
    world_id_ok(world_id)
    from swarm.config import config_to_dict
    from swarm.recording.logfile import LogError
    from swarm.recording.recorder import RecordOptions, run_recorder

    header: dict = {"seed": seed}
    agents: tuple[str, ...] = ()
    if world is not None:
        cfg = get_config(world, robots)
        header["config"] = config_to_dict(cfg)
        agents = cfg.world.names() if wait_for_agents else ()
    elif wait_for_agents:
        fail("--wait-for-agents needs --world: the recorder must know the robots")
    options = RecordOptions(
        world_id=world_id,
        out=out,
        endpoints=dataclasses.replace(
            endpoints(listen, connect, zenoh_config), one_way_gossip=one_way_gossip
        ),
        header=header,
        stop_at_end=stop_at_end,
        agents=agents,
    )
    try:
        raise typer.Exit(run_recorder(options))
    except (LogError, TransportError) as exc:
        fail(str(exc))


@app.command()
def info(
    file: Annotated[Path, typer.Argument(help="A session log written by swarm record.")],
) -> None:
    """Describe a session log: duration, keys, message counts, frequencies, damage."""
    from swarm.recording.info import format_info, log_info
    from swarm.recording.logfile import LogError

    try:
        typer.echo(format_info(log_info(file)))
    except LogError as exc:
        fail(str(exc))


@app.command()
def export(
    file: Annotated[Path, typer.Argument(help="A session log written by swarm record.")],
    out: Annotated[Path, typer.Option("--out", help="The bag to write (must not exist).")],
    fmt: Annotated[str, typer.Option("--format", help="rosbag2 or rosbag1.")] = "rosbag2",
    storage: Annotated[str, typer.Option(help="rosbag2 storage: mcap or sqlite3.")] = "mcap",
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
) -> None:
    """Export a session log to a ROS bag, with timestamps in simulation time."""
    from rich.progress import Progress

    from swarm.recording.export import ExportError, export_log
    from swarm.recording.logfile import LogError

    # The bar starts with the export's first progress, once the log is open: a bar that
    # goes leaves an empty line behind, which would come before an error's one line.
    bar = Progress(disable=not progress, transient=True)
    tasks: list[Any] = []

    def show(done: int, total: int) -> None:
        if not tasks:
            bar.start()
            tasks.append(bar.add_task("export", total=total))
        bar.update(tasks[0], completed=done, total=total)

    try:
        result = export_log(file, out, fmt, storage, progress=show)
    except (LogError, ExportError) as exc:
        fail(str(exc))
    finally:
        if tasks:
            bar.stop()
    for issue in result.issues:
        typer.echo(
            f"warning: {issue.what} at byte {issue.offset}: {issue.skipped_bytes} bytes skipped",
            err=True,
        )
    total = sum(result.messages.values())
    typer.echo(
        f"wrote {total} messages on {len(result.messages)} topics to {out} "
        f"from {result.samples} samples"
    )
    for reason, n in sorted(result.skipped.items()):
        typer.echo(f"  skipped {n}: {reason}")


@app.command()
def replay(
    file: Annotated[Path, typer.Argument(help="A session log written by swarm record.")],
    rate: Annotated[
        str, typer.Option(help="Speed against the recording: 1 as recorded, 10 ten times, max.")
    ] = "1",
    world_id: Annotated[
        str | None, typer.Option("--world", help="Publish under this world id instead.")
    ] = None,
    observer: Annotated[
        list[str] | None, typer.Option(help="Wait for this observer's token first (repeatable).")
    ] = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    log_level: LogLevelOpt = "info",
) -> None:
    """Publish a session log back onto Zenoh with its original timing scaled by --rate."""
    die_with_parent()
    setup_logging(log_level, "replay")
    from swarm.recording.logfile import LogError
    from swarm.recording.replay import ReplayOptions, run_replay

    if world_id is not None:
        world_id_ok(world_id)
    options = ReplayOptions(
        log=file,
        rate=parse_rtf(rate, "--rate"),
        world_id=world_id,
        endpoints=endpoints(listen, connect, zenoh_config),
        observers=tuple(observer or ()),
    )
    try:
        raise typer.Exit(run_replay(options))
    except (LogError, TransportError) as exc:
        fail(str(exc))


@app.command()
def experiment(
    name: Annotated[str, typer.Argument(help="paper (the whole protocol) or quick (a small one).")],
    out: Annotated[Path, typer.Option(help="Results folder; run again to resume it.")] = Path(
        "runs/experiment"
    ),
    trials: Annotated[
        int | None, typer.Option(help="Trials per mode (default: the preset's).")
    ] = None,
    duration: Annotated[float | None, typer.Option(help="Simulated s per trial.")] = None,
    modes: Annotated[list[str] | None, typer.Option(help="Modes to run (repeatable).")] = None,
    robots: Annotated[
        int | None, typer.Option(min=1, help="Robots per trial (default: the world's).")
    ] = None,
    world: WorldOpt = "paper",
    seed: SeedOpt = 1,
    jobs: Annotated[
        int | None, typer.Option(help="Trials at once (default: the number of cores).")
    ] = None,
    transport: Annotated[
        str,
        typer.Option(help="Each trial over zenoh (separate processes) or inproc (one process)."),
    ] = "zenoh",
    log_level: LogLevelOpt = "warning",
) -> None:
    """Run the paper's experiment (or a quick one): trials, tidy CSV, figures and a report."""
    setup_logging(log_level, "experiment")
    robots = len(get_config(world, robots).world.names())
    if not robots:
        fail("swarm experiment needs at least one robot (--robots, or the world file's)")
    if transport == "inproc":
        from swarm.experiment.forked import start_server

        start_server()  # its imports beside this process's next ones
    from swarm.experiment.main import ExperimentError, run_experiment
    from swarm.experiment.protocol import preset

    try:
        protocol = preset(name, trials, duration, modes, robots, world, seed, transport)
    except ValueError as exc:
        fail(str(exc))
    workers = jobs if jobs is not None else max(1, os.cpu_count() or 1)
    try:
        code = run_experiment(protocol, out, workers)
    except ExperimentError as exc:
        fail(str(exc))
    raise typer.Exit(code)


@app.command()
def plot(
    folder: Annotated[Path, typer.Argument(help="An experiment folder with trials.csv.")],
) -> None:
    """Redraw an experiment's figures from its trials.csv, without rerunning anything."""
    from swarm.experiment.figures import plot_experiment
    from swarm.experiment.results import TidyError

    if not (folder / "trials.csv").is_file():
        fail(f"no trials.csv in {folder}")
    try:
        paths = plot_experiment(folder)
    except TidyError as exc:
        fail(str(exc))
    if not paths:
        fail(f"{folder / 'trials.csv'} has no trial's rows to plot")
    for path in paths:
        typer.echo(str(path))


@app.command()
def router(
    config: Annotated[
        Path | None,
        typer.Option("--config", help="A Zenoh json5 router configuration (deploy/router.json5)."),
    ] = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    log_level: LogLevelOpt = "info",
) -> None:
    """Run a Zenoh router (router mode, from the Python package: no zenohd needed)."""
    setup_logging(log_level, "router")
    # Closing a dead client's TCP link can block a receiving thread for the 10 s TCP
    # linger time; with Zenoh's default two threads, two lost hosts stall the router
    # (deploy/router.json5). Set before the first session, which starts the runtime.
    os.environ.setdefault("ZENOH_RUNTIME", "(rx: (worker_threads: 8))")
    import threading

    from swarm.transport import open_session

    listen = listen or ([] if config is not None else ["tcp/127.0.0.1:7447"])
    stop = threading.Event()
    on_stop_signal(stop.set)
    try:
        session = open_session(endpoints(listen, connect, config, mode="router"))
    except TransportError as exc:
        fail(str(exc))
    logging.getLogger("swarm.router").info(
        "Zenoh router %s listening on %s", session.zid(), ", ".join(listen) or "its config"
    )
    try:
        stop.wait()
    finally:
        session.close()


@app.command()
def certs(
    out: Annotated[Path, typer.Argument(help="Folder for the credentials and configurations.")],
    robot: Annotated[
        list[str] | None,
        typer.Option("--robot", help="A robot of the deployment (repeatable; default r0 r1 r2)."),
    ] = None,
    auth: Annotated[
        str, typer.Option(help="tls: mutual certificates; usrpwd: user names and passwords.")
    ] = "tls",
    router_listen: Annotated[
        str | None,
        typer.Option(
            help="The router's endpoint (default tls/127.0.0.1:7447, tcp/... for usrpwd)."
        ),
    ] = None,
    bridges: Annotated[
        bool, typer.Option(help="Also a bridge-<robot> identity per robot.")
    ] = False,
    san: Annotated[
        list[str] | None,
        typer.Option("--san", help="Another name of the router, e.g. DNS:base or IP:10.0.0.1."),
    ] = None,
    days: Annotated[int, typer.Option(min=1, help="Validity of the certificates.")] = 825,
) -> None:
    """Make the certificates (or passwords) and Zenoh configurations of a secure deployment.

    A CA, a certificate per process, the router's configuration with its access-control
    list, and each process's client configuration (docs/security.md)."""
    from swarm.certs import CertError, write_deployment

    robots = robot or ["r0", "r1", "r2"]
    try:
        paths = write_deployment(out, robots, auth, router_listen, bridges, tuple(san or ()), days)
    except (CertError, ValueError) as exc:
        fail(str(exc))
    for path in paths:
        typer.echo(str(path))


@app.command()
def launch(
    manifest: Annotated[Path, typer.Argument(help="A deployment manifest (TOML), see deploy/.")],
    host: Annotated[str, typer.Option("--host", help="Which host of the manifest this is.")],
    logs: Annotated[Path, typer.Option(help="Folder for the processes' logs.")] = Path("logs"),
) -> None:
    """Start the processes of one host of a deployment and restart them when they crash."""
    setup_logging("info", "launch")
    from swarm.launch import run_launch

    try:
        raise typer.Exit(run_launch(manifest, host, logs))
    except ConfigError as exc:
        fail(str(exc))


bridge_app = typer.Typer(
    no_args_is_help=True, help="Bridges that put real robots where the simulator stands."
)
app.add_typer(bridge_app, name="bridge")


def parse_pose(value: str | None, option: str) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        x, y, yaw = (float(v) for v in value.split(","))
    except ValueError:
        x = y = yaw = math.nan
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        fail(f"{option} must be X,Y,YAW (m, m, rad), not {value!r}")
    return x, y, yaw


@bridge_app.command("ros2")
def bridge_ros2(
    robot: Annotated[str, typer.Option("--robot", help="The robot name in the key space.")],
    ros_namespace: Annotated[
        str,
        typer.Option("--ros-namespace", help="The driver's topics are NS/cmd_vel, NS/pose, ..."),
    ],
    driver: Annotated[str, typer.Option(help="rosaria or p2os.")] = "rosaria",
    world: WorldOpt = "paper",
    seed: SeedOpt = 1,
    world_id: WorldIdOpt = "default",
    start_pose: Annotated[
        str | None,
        typer.Option(
            "--start-pose",
            help="X,Y,YAW (m, m, rad): where the driver's odom origin is in the arena "
            "(default: the arena's centre, facing +x).",
        ),
    ] = None,
    own_world: Annotated[
        bool,
        typer.Option(help="Also be the world: simulator token, world state and clock."),
    ] = False,
    duration: Annotated[
        float | None, typer.Option(help="Stop after this many wall-clock seconds.")
    ] = None,
    enable_motors: Annotated[
        bool, typer.Option(help="Call the driver's enable_motors service at start (RosAria).")
    ] = True,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    log_level: LogLevelOpt = "info",
) -> None:
    """Drive a real robot's ROS 2 driver (via zenoh-bridge-ros2dds) from an unchanged agent."""
    die_with_parent()
    setup_logging(log_level, f"bridge-{robot}")
    cfg = get_config(world, None)
    world_id_ok(world_id)
    from swarm.bridge import BridgeError
    from swarm.bridge.ros2 import BridgeOptions, run_bridge

    try:
        check_name("robot name", robot)
        options = BridgeOptions(
            robot=robot,
            namespace=ros_namespace,
            driver=driver,
            world_id=world_id,
            seed=seed,
            origin=parse_pose(start_pose, "--start-pose"),
            own_world=own_world,
            duration=duration,
            enable_motors=enable_motors,
            endpoints=endpoints(listen, connect, zenoh_config),
        )
        raise typer.Exit(run_bridge(cfg, options))
    except (BridgeError, TransportError, ValueError) as exc:
        fail(str(exc))


@app.command()
def bench(
    repeats: Annotated[int, typer.Option(min=1, help="Runs of each figure (min/median/max).")] = 3,
    quick: Annotated[
        bool, typer.Option(help="One repeat, shorter runs, up to 30 robots: a smoke test.")
    ] = False,
) -> None:
    """Measure the speed of every layout in one run and print it against the targets."""
    setup_logging("warning", "bench")
    from swarm.bench.main import BenchPlan, print_targets, run_bench

    plan = BenchPlan(repeats=repeats)
    if quick:
        plan = BenchPlan(1, 500, 500, (3, 30), 3, (3, 30, 300))
    print_targets(run_bench(plan))


@app.command()
def version() -> None:
    """Print the version."""
    typer.echo(__version__)


def main() -> None:
    app()
