from __future__ import annotations

import pytest

from tests.procs import ProcessGroup


@pytest.fixture
def procs(tmp_path):
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all()
