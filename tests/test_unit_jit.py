"""swarm.jit: a cached kernel that calls kernels of another file is compiled again when
that file changes (numba's own cache would keep running the callee as it was)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

CALLEE = """
from swarm.jit import compiled

@compiled
def step(x):
    return x + {add}
"""

CALLER = """
from functools import partial

import callee
from swarm.jit import compiled

@partial(compiled, depends_on=(callee,))
def twice(x):
    return callee.step(callee.step(x))
"""


def _twice(folder: Path, add: int) -> int:
    (folder / "callee.py").write_text(textwrap.dedent(CALLEE.format(add=add)))
    done = subprocess.run(
        [sys.executable, "-c", "import caller; print(caller.twice(1))"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return int(done.stdout.split()[-1])


def test_a_callers_cache_follows_its_callees_source(tmp_path):
    (tmp_path / "caller.py").write_text(textwrap.dedent(CALLER))
    assert _twice(tmp_path, 1) == 3
    assert list(tmp_path.glob("__pycache__/caller.twice-*.nbi"))  # it did cache
    assert _twice(tmp_path, 1) == 3  # from the cache
    assert _twice(tmp_path, 5) == 11  # the callee changed: compiled again, not 3
    assert _twice(tmp_path, 1) == 3
