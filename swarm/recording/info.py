"""``swarm info``: what a session log holds, like ``ros2 bag info``."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm.messages import MessageError, WorldState, decode
from swarm.recording.logfile import LogIssue, LogReader


@dataclass
class LogInfo:
    path: Path
    header: dict[str, Any]
    samples: int = 0
    counts: Counter[str] = field(default_factory=Counter)
    sim_start: float | None = None
    sim_end: float | None = None
    wall_start: float | None = None
    wall_end: float | None = None
    issues: list[LogIssue] = field(default_factory=list)
    config_source: str = "header"  # or "world/state sample", or "none"

    @property
    def sim_duration(self) -> float:
        if self.sim_start is None or self.sim_end is None:
            return 0.0
        return self.sim_end - self.sim_start

    def frequency(self, key: str) -> float:
        """Samples per simulated second."""
        d = self.sim_duration
        return self.counts[key] / d if d > 0 else 0.0


def log_info(path: str | Path) -> LogInfo:
    reader = LogReader.open(path)
    info = LogInfo(reader.path, dict(reader.header))
    if not info.header.get("config"):
        info.config_source = "none"
    world_state = f"swarm/{info.header.get('world_id', '')}/world/state"
    for s in reader.samples():
        if info.config_source == "none" and s.key == world_state:
            _config_from_world_state(info, s.payload)
        info.samples += 1
        info.counts[s.key] += 1
        if s.sim_time is not None:
            info.sim_start = (
                s.sim_time if info.sim_start is None else min(info.sim_start, s.sim_time)
            )
            info.sim_end = s.sim_time if info.sim_end is None else max(info.sim_end, s.sim_time)
        info.wall_start = s.wall if info.wall_start is None else info.wall_start
        info.wall_end = s.wall
    info.issues = list(reader.issues)
    return info


def _config_from_world_state(info: LogInfo, payload: bytes) -> None:
    """A recorder started without --world learns the configuration from the world itself."""
    try:
        state = decode(WorldState, payload)
    except MessageError:
        return
    world = state.info.get("world") if isinstance(state.info, dict) else None
    if isinstance(world, dict):
        info.header["config"] = {"world": world}
        info.header.setdefault("seed", state.seed)
        if info.header.get("seed") is None:
            info.header["seed"] = state.seed
        info.config_source = "world/state sample"


def format_info(info: LogInfo) -> str:
    h = info.header
    lines = [
        f"file:       {info.path}",
        f"software:   {h.get('software', '?')}",
        f"world:      {h.get('world_id', '?')}   seed: {h.get('seed', '-')}   "
        f"configuration: {info.config_source}",
        f"samples:    {info.samples}",
        f"sim time:   {info.sim_start if info.sim_start is not None else '-'} .. "
        f"{info.sim_end if info.sim_end is not None else '-'} s ({info.sim_duration:.1f} s)",
    ]
    if info.wall_start is not None and info.wall_end is not None:
        lines.append(f"wall time:  {info.wall_end - info.wall_start:.2f} s")
    lines.append(f"keys:       {len(info.counts)}")
    width = max((len(k) for k in info.counts), default=10)
    for key, n in sorted(info.counts.items()):
        lines.append(f"  {key:<{width}}  {n:>9} msgs  {info.frequency(key):8.2f} Hz (sim)")
    for issue in info.issues:
        lines.append(
            f"warning: {issue.what} at byte {issue.offset}: {issue.skipped_bytes} bytes skipped"
        )
    return "\n".join(lines)
