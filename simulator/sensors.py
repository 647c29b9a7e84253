"""Sonar by ray casting and the fiducial finder, for all robots at once with numpy.

Robots see each other only within a reach (the sonar's maximum range plus the bodies,
or the fiducial finder's range): :func:`neighbour_pairs` finds the pairs within it with
a k-d tree, so that the cost per robot stays flat as the count grows. Every sum is done
as the all-pairs version would do it, so culling changes no reading.
"""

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
    # Components as contiguous (R, 1) and (S,) arrays: the same arithmetic as with
    # (R, S, 2) views, with far fewer temporaries.
    ax, ay = segments[:, 0, 0], segments[:, 0, 1]  # (S,)
    ex, ey = segments[:, 1, 0] - ax, segments[:, 1, 1] - ay
    dx, dy = dirs[:, 0:1], dirs[:, 1:2]  # (R, 1)
    aox = ax - origins[:, 0:1]  # (R, S)
    aoy = ay - origins[:, 1:2]
    den = dx * ey - dy * ex  # cross(D, E)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (aox * ey - aoy * ex) / den
        u = (aox * dy - aoy * dx) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    hit &= ray_owner[:, None] != seg_owner[None, :]
    t = np.where(hit, t, max_range)
    return np.minimum(t.min(axis=1), max_range)


def neighbour_pairs(pos: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair (i, j), i != j, of robots at most ``reach`` apart, sorted by
    (i, j): the only pairs that can see each other."""
    if len(pos) < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    # imported here: only the numpy reference uses it, and it costs a process 0.2 s
    from scipy.spatial import cKDTree

    pairs = cKDTree(pos).query_pairs(reach, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.argsort(i * len(pos) + j)
    return i[order], j[order]


def _cast_pairs(
    origins: np.ndarray, dirs: np.ndarray, boxes: np.ndarray, ray_idx: np.ndarray, box: np.ndarray
) -> np.ndarray:
    """For each (ray, box) pair, the distance to the nearest of the box's 4 edges, or inf;
    the same arithmetic as :func:`cast_rays`."""
    segs = boxes[box]  # (P, 4, 2, 2)
    a = segs[:, :, 0, :]
    e = segs[:, :, 1, :] - a
    o = origins[ray_idx][:, None, :]
    d = dirs[ray_idx][:, None, :]
    ao = a - o
    den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[..., 0] * e[..., 1] - ao[..., 1] * e[..., 0]) / den
        u = (ao[..., 0] * d[..., 1] - ao[..., 1] * d[..., 0]) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf).min(axis=1)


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
    boxes: np.ndarray | None = None,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """(N, K) sonar ranges: for each sonar, the nearest echo within its cone.

    ``poses`` is (K, 3) of sonar (x, y, yaw) on the body. A cone is sampled with
    ``rays_per_cone`` rays over its opening (1, along its axis, is Stage's default); a
    sonar reports the nearest echo, measured from the sonar itself. ``segments`` are
    tested against every ray; ``boxes`` (N, 4, 2, 2), the robots' bodies, only for the
    ``pairs`` (i, j) of :func:`neighbour_pairs`: robot i's rays against robot j's body.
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
    if boxes is not None and pairs is not None and len(pairs[0]):
        kr = k * rays
        ray_idx = (pairs[0][:, None] * kr + np.arange(kr)).ravel()
        box = np.repeat(pairs[1], kr)
        # A ray can hit a box only if it passes within the box's half diagonal of its
        # centre, ahead of the sonar: an exact cut, done on all pairs at once.
        half_diagonal = float(np.hypot(*(boxes[0, 0, 0] - boxes[0, 2, 0])) / 2) if n else 0.0
        cx = pos[box, 0] - origins[ray_idx, 0]
        cy = pos[box, 1] - origins[ray_idx, 1]
        dx, dy = dirs[ray_idx, 0], dirs[ray_idx, 1]
        near = np.abs(cx * dy - cy * dx) <= half_diagonal + 1e-9
        near &= cx * dx + cy * dy >= -half_diagonal
        ray_idx, box = ray_idx[near], box[near]
        if len(ray_idx):
            np.minimum.at(ranges, ray_idx, _cast_pairs(origins, dirs, boxes, ray_idx, box))
    if rays > 1:
        ranges = ranges.reshape(n, k, rays).min(axis=2)
    return np.clip(ranges.reshape(n, k), min_range, max_range)


def pair_range_bearing(
    pos: np.ndarray, yaw: np.ndarray, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Range and bearing from robot i to robot j for each pair, as :func:`range_bearing`."""
    dx = pos[j, 0] - pos[i, 0]
    dy = pos[j, 1] - pos[i, 1]
    rng = np.hypot(dx, dy)
    bearing = np.arctan2(dy, dx) - yaw[i]
    bearing = math.pi - (math.pi - bearing) % (2 * math.pi)
    return rng, bearing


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
