"""The arena as geometry: wall segments, fiducial markers, stations and the task area."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.config import WorldConfig


@dataclass(frozen=True)
class Marker:
    """A fiducial marker: what the fiducial finder reports (kind, id) and where it is."""

    kind: str  # "station_R", "station_B" or "task"
    id: int
    x: float
    y: float


@dataclass(frozen=True)
class Arena:
    walls: np.ndarray  # (S, 2, 2) segment end points
    markers: tuple[Marker, ...]
    marker_xy: np.ndarray  # (M, 2)

    @classmethod
    def from_config(cls, cfg: WorldConfig) -> Arena:
        w, h = cfg.width, cfg.height
        corners = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
        walls = np.array([[corners[i], corners[(i + 1) % 4]] for i in range(4)], dtype=float)
        markers = [
            Marker(f"station_{s.resource}", i + 1, s.x, s.y) for i, s in enumerate(cfg.stations)
        ]
        markers.append(Marker("task", len(markers) + 1, cfg.task_area.x, cfg.task_area.y))
        xy = np.array([[m.x, m.y] for m in markers], dtype=float)
        return cls(walls, tuple(markers), xy)
