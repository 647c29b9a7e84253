from __future__ import annotations

import pytest

from tests.procs import ProcessGroup


@pytest.fixture(scope="session", autouse=True)
def sensor_kernel_compiled():
    """Compile the simulator's sensor kernel once (or load it from numba's cache) before
    any test starts: in a fresh clone, simulator processes started in parallel would
    otherwise each compile it at the same time, a few seconds of CPU each."""
    from simulator import kernels

    kernels.warm_up()


@pytest.fixture
def procs(tmp_path):
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all()
