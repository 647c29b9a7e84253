"""Imported once by the fork server of in-process trials (:mod:`swarm.experiment.forked`):
every module a ``swarm run --transport inproc`` trial uses, and the engine's and the
agents' compiled kernels, so that each forked trial starts warm. Nothing here opens a
session, starts a thread or touches a file the trials write."""

from __future__ import annotations

import atexit
import gc
import io

from rich.console import Console
from rich.table import Table
from typer.main import get_command

import agents.host  # noqa: F401 - imported for the forks
import simulator.driver  # noqa: F401
import swarm.cli
import swarm.run  # noqa: F401
from agents.core import load_kernels as load_agent_kernels
from simulator.engine import load_kernels

load_kernels()
load_agent_kernels()


# The ``swarm`` command line as click runs it, built once: typer builds it from the
# functions' signatures at every call (about 25 ms), and each trial is one call.
TRIAL_COMMAND = get_command(swarm.cli.app)


def _parse_a_trial_command() -> None:
    """What a trial's first steps import lazily, imported here once: typer converts the
    options of a command through modules it imports on first use (pydantic's, about 0.1 s
    a fork), and rich renders the summary's table through some of its own. Parsing a
    ``run`` command line converts every option and runs nothing."""
    group = TRIAL_COMMAND
    run = group.get_command(group.make_context("swarm", ["run"]), "run")
    assert run is not None
    run.make_context("run", ["--transport", "inproc", "--no-progress", "--no-plots"])
    table = Table(title="warm-up")
    table.add_column("robot", justify="right")
    table.add_row("r0")
    Console(file=io.StringIO()).print(table)


_parse_a_trial_command()
# Everything loaded so far lives as long as the server: out of the collector's sight, a
# trial's full collections do not walk (and, in a fork, copy) the server's 130 000
# objects. A 7200 s trial's collections took 197 ms, 124 ms with this.
gc.freeze()
atexit.register(gc.unfreeze)  # the server's own exit, or it takes a second (trials _exit)
