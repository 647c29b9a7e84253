"""Sonar by ray casting and the fiducial finder, for all robots at once with numpy."""

from __future__ import annotations

import math

import numpy as np


def box_segments(pos: np.ndarray, yaw: np.ndarray, length: float, width: float) -> np.ndarray:
    """The four edges of every robot's body box: (4N, 2, 2)."""
    hl, hw = length / 2, width / 2
    lx = np.array([hl, -hl, -hl, hl])
    ly = np.array([hw, hw, -hw, -hw])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    corners = np.empty((len(pos), 5, 2))
    corners[:, :4, 0] = pos[:, 0:1] + c * lx - s * ly
    corners[:, :4, 1] = pos[:, 1:2] + s * lx + c * ly
    corners[:, 4] = corners[:, 0]
    segs = np.empty((len(pos), 4, 2, 2))
    segs[:, :, 0] = corners[:, :4]
    segs[:, :, 1] = corners[:, 1:]
    return segs.reshape(-1, 2, 2)


def cast_rays(
    origins: np.ndarray,
    dirs: np.ndarray,
    segments: np.ndarray,
    ray_owner: np.ndarray,
    seg_owner: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance along each ray to the first segment it hits, or ``max_range``.

    A ray never hits a segment of its own owner (a sonar does not see its own body);
    owner -1 marks walls.
    """
    if len(segments) == 0 or len(origins) == 0:
        return np.full(len(origins), max_range)
    a = segments[:, 0, :]  # (S, 2)
    e = segments[:, 1, :] - a  # (S, 2)
    d = dirs[:, None, :]  # (R, 1, 2)
    ao = a[None, :, :] - origins[:, None, :]  # (R, S, 2)
    den = d[..., 0] * e[None, :, 1] - d[..., 1] * e[None, :, 0]  # cross(D, E)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[..., 0] * e[None, :, 1] - ao[..., 1] * e[None, :, 0]) / den
        u = (ao[..., 0] * d[..., 1] - ao[..., 1] * d[..., 0]) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    hit &= ray_owner[:, None] != seg_owner[None, :]
    t = np.where(hit, t, max_range)
    return np.minimum(t.min(axis=1), max_range)


def sonar_ranges(
    pos: np.ndarray,
    yaw: np.ndarray,
    poses: np.ndarray,
    cone: float,
    rays_per_cone: int,
    segments: np.ndarray,
    seg_owner: np.ndarray,
    min_range: float,
    max_range: float,
) -> np.ndarray:
    """(N, K) sonar ranges: for each sonar, the nearest echo within its cone.

    ``poses`` is (K, 3) of sonar (x, y, yaw) on the body. A cone is sampled with
    ``rays_per_cone`` rays over its opening (1, along its axis, is Stage's default); a
    sonar reports the nearest echo, measured from the sonar itself.
    """
    n, k = len(pos), len(poses)
    spread = np.linspace(-cone / 2, cone / 2, rays_per_cone) if rays_per_cone > 1 else None
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    ox = pos[:, 0:1] + c * poses[:, 0] - s * poses[:, 1]  # (N, K)
    oy = pos[:, 1:2] + s * poses[:, 0] + c * poses[:, 1]
    ang = yaw[:, None] + poses[:, 2]  # (N, K)
    rays = 1
    if spread is not None:
        rays = len(spread)
        ang = (ang[:, :, None] + spread).reshape(n, -1)
        ox, oy = np.repeat(ox, rays, 1), np.repeat(oy, rays, 1)
    origins = np.stack([ox.ravel(), oy.ravel()], -1)
    dirs = np.stack([np.cos(ang).ravel(), np.sin(ang).ravel()], -1)
    owner = np.repeat(np.arange(n), k * rays)
    ranges = cast_rays(origins, dirs, segments, owner, seg_owner, max_range)
    if rays > 1:
        ranges = ranges.reshape(n, k, rays).min(axis=2)
    return np.clip(ranges.reshape(n, k), min_range, max_range)


def range_bearing(
    pos: np.ndarray, yaw: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N, T) range and bearing (robot frame, in (-pi, pi]) from each robot to each target."""
    dx = targets[None, :, 0] - pos[:, None, 0]
    dy = targets[None, :, 1] - pos[:, None, 1]
    rng = np.hypot(dx, dy)
    bearing = np.arctan2(dy, dx) - yaw[:, None]
    bearing = math.pi - (math.pi - bearing) % (2 * math.pi)
    return rng, bearing
