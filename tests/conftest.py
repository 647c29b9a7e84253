from __future__ import annotations

import pytest

from tests.procs import ProcessGroup


@pytest.fixture(scope="session", autouse=True)
def sensor_kernel_compiled():
    """Compile the simulator's kernels once (or load them from numba's cache) before any
    test starts: in a fresh clone, simulator processes started in parallel would
    otherwise each compile them at the same time, a few seconds of CPU each."""
    from simulator.engine import load_kernels

    load_kernels()


@pytest.fixture
def procs(tmp_path):
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all()
