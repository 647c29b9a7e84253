from __future__ import annotations

import pytest

from tests.procs import ProcessGroup


@pytest.fixture(scope="session", autouse=True)
def sensor_kernel_compiled():
    """Compile the simulator's and the agents' kernels once (or load them from numba's
    cache) before any test starts: in a fresh clone, processes started in parallel would
    otherwise each compile them at the same time, a few seconds of CPU each."""
    from agents.core import load_kernels as load_agent_kernels
    from simulator.engine import load_kernels

    load_kernels()
    load_agent_kernels()


@pytest.fixture
def procs(tmp_path):
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all()
