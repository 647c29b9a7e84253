"""The code base stays ruff clean (lint and format), as the project's standards ask, and
the CLI's help reads cleanly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from swarm.cli import app, bridge_app

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_is_clean():
    done = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_ruff_format_is_clean():
    done = subprocess.run(
        [sys.executable, "-m", "ruff", "format", "--check", "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_every_commands_summary_is_one_line_in_the_help():
    # typer keeps a docstring's line breaks: a summary folded in the source shows up
    # broken in `swarm --help`. The summary is the docstring's first paragraph.
    for group in (app, bridge_app):
        for command in group.registered_commands:
            doc = command.callback.__doc__ or ""
            summary = doc.strip().split("\n\n")[0]
            assert summary and "\n" not in summary, command.callback.__name__
