"""Export speed: ``swarm export`` against rosbags' own writer fed pre-serialized messages.

Usage: python benchmarks/export_speed.py [--log FILE] [--duration 600]
Without --log it records a 3-robot session of --duration simulated seconds first. Both
writers write the same messages to rosbag2 MCAP in the same run; the ratio is what to
compare across machines.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores

from swarm.recording.export import export_log
from swarm.recording.rosconvert import typestore_for


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path)
    parser.add_argument("--duration", type=float, default=600.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        log = args.log
        if log is None:
            log = base / "session.zlog"
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "swarm",
                    "run",
                    "--duration",
                    str(args.duration),
                    "--out",
                    str(base / "run"),
                    "--no-progress",
                    "--no-plots",
                    "--record",
                    str(log),
                ],
                check=True,
                stdout=subprocess.DEVNULL,
            )
        started = time.perf_counter()
        result = export_log(log, base / "ours", "rosbag2", "mcap")
        ours = time.perf_counter() - started
        messages = sum(result.messages.values())

        with AnyReader([base / "ours"]) as reader:  # the same messages, already serialized
            conns = {c.id: (c.topic, c.msgtype) for c in reader.connections}
            raw = [(conns[c.id], stamp, bytes(data)) for c, stamp, data in reader.messages()]
        ts = typestore_for(Stores.ROS2_HUMBLE)
        started = time.perf_counter()
        with Writer(base / "plain", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            out = {}
            for (topic, msgtype), stamp, data in raw:
                if topic not in out:
                    out[topic] = writer.add_connection(topic, msgtype, typestore=ts)
                writer.write(out[topic], stamp, data)
        plain = time.perf_counter() - started

    print(f"{messages} messages from {result.samples} samples")
    print(f"swarm export (read log, decode, build, serialize, write): {messages / ours:9.0f} msg/s")
    print(f"rosbags Writer, pre-serialized messages:                 {messages / plain:9.0f} msg/s")
    print(f"ratio swarm export / plain writer: {plain / ours:.3f}")


if __name__ == "__main__":
    main()
