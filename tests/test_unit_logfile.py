"""The session log: what is written reads back; damage is found, reported and skipped."""

from __future__ import annotations

import random

import pytest

from swarm.recording.logfile import MAGIC, LogError, LogReader, LogWriter, Sample


def write(path, n=50):
    samples = [
        Sample(
            f"swarm/w/robot/r{i % 3}/odom", i * 0.1, 1000.0 + i, "put", bytes([i % 256]) * (i + 1)
        )
        for i in range(n)
    ]
    with LogWriter(path, {"world_id": "w", "seed": 7}) as w:
        for s in samples:
            w.write_sample(s)
    return samples


def test_round_trip(tmp_path):
    path = tmp_path / "a.zlog"
    samples = write(path)
    reader = LogReader.open(path)
    assert reader.header["world_id"] == "w" and reader.header["seed"] == 7
    assert list(reader.samples()) == samples
    assert reader.issues == []


def test_never_overwrites(tmp_path):
    path = tmp_path / "a.zlog"
    write(path)
    with pytest.raises(LogError, match="exists"):
        LogWriter(path, {})


def test_a_torn_last_frame_is_reported_and_the_rest_read(tmp_path):
    path = tmp_path / "a.zlog"
    samples = write(path)
    data = path.read_bytes()
    path.write_bytes(data[:-7])  # the recorder died in the middle of its last frame
    reader = LogReader.open(path)
    assert list(reader.samples()) == samples[:-1]
    assert [i.what for i in reader.issues] == ["torn last frame"]


def test_random_bytes_appended_are_reported(tmp_path):
    path = tmp_path / "a.zlog"
    samples = write(path)
    rng = random.Random(3)
    path.write_bytes(path.read_bytes() + bytes(rng.randrange(256) for _ in range(500)))
    reader = LogReader.open(path)
    assert list(reader.samples()) == samples
    assert len(reader.issues) == 1 and reader.issues[0].skipped_bytes == 500


def test_a_frame_corrupted_in_the_middle_is_skipped_and_the_rest_read(tmp_path):
    path = tmp_path / "a.zlog"
    samples = write(path)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4] = b"\xff\xff\xff\xff"
    path.write_bytes(bytes(data))
    reader = LogReader.open(path)
    got = list(reader.samples())
    assert [i.what for i in reader.issues] == ["corrupted frame"]
    assert len(got) == len(samples) - 1  # exactly the damaged frame is lost
    assert got == [s for s in samples if s in got] and got[-1] == samples[-1]


@pytest.mark.parametrize("content", [b"", b"not a log at all", MAGIC])
def test_what_is_not_a_log_is_a_clear_error(tmp_path, content):
    path = tmp_path / "x.zlog"
    path.write_bytes(content)
    with pytest.raises(LogError):
        LogReader.open(path)


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(LogError, match="no log file"):
        LogReader.open(tmp_path / "missing.zlog")
