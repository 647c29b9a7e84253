"""Every robot's sensor readings in one compiled pass (numba): what :mod:`simulator.sensors`
computes with numpy, read for read, without numpy's temporaries and per-call overhead.

:mod:`simulator.sensors` stays the reference: the tests hold this kernel to it. The
arithmetic is the reference's, term for term and in the same order, with the C library's
cos, sin, hypot and atan2: where numpy calls the same (as it does for the first three on
this project's machine) sonar, marker ranges and poses agree bit for bit. Bearings may
differ in the last bits: numpy's ``arctan2`` is a SIMD routine of its own on CPUs with
AVX-512.

Robots see each other only within a reach (sonar or fiducial finder, whichever is longer):
candidates come from a uniform grid of cells that size, so the cost per robot stays flat
as the count grows. Every cut made on top of it is exact, as in the reference: it removes
only pairs and boxes that could change no reading.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.jit import compiled

# The grid has at most about this many cells per robot, however far apart the robots are
# (a robot flung far away must not make the grid huge): cells then grow beyond the reach,
# which costs time, not correctness.
_CELLS_PER_ROBOT = 4


@compiled
def _wrap_bearing(bearing: float) -> float:
    """An angle in (-pi, pi], exactly as :func:`simulator.sensors.range_bearing` wraps it.

    ``x % w`` is ``x`` itself for 0 <= x < w: that common case skips the slow fmod.
    """
    x = math.pi - bearing
    if 0.0 <= x < 2 * math.pi:
        return math.pi - x
    return math.pi - x % (2 * math.pi)


@compiled
def _box_corners(pos: np.ndarray, yaw: np.ndarray, length: float, width: float) -> np.ndarray:
    """(N, 4, 2) body box corners, in the order and arithmetic of ``box_segments``."""
    n = pos.shape[0]
    hl, hw = length / 2, width / 2
    lx = (hl, -hl, -hl, hl)
    ly = (hw, hw, -hw, -hw)
    corners = np.empty((n, 4, 2))
    for i in range(n):
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        for k in range(4):
            corners[i, k, 0] = pos[i, 0] + c * lx[k] - s * ly[k]
            corners[i, k, 1] = pos[i, 1] + s * lx[k] + c * ly[k]
    return corners


@compiled
def _hit(
    ox: float, oy: float, dx: float, dy: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """Distance along the ray to the segment a-b, or inf: ``cast_rays``' arithmetic."""
    ex, ey = bx - ax, by - ay
    aox, aoy = ax - ox, ay - oy
    den = dx * ey - dy * ex
    if abs(den) > 1e-12:
        t = (aox * ey - aoy * ex) / den
        u = (aox * dy - aoy * dx) / den
        if t >= 0.0 and u >= 0.0 and u <= 1.0:
            return t
    return math.inf


@compiled
def _grid(pos: np.ndarray, cell: float) -> tuple:
    """A uniform grid over the robots: each robot's cell (cx, cy), the grid's size (nx,
    ny) and, by a counting sort, each cell's robots in increasing index:
    ``members[first[c]:first[c + 1]]`` for cell c = cy * nx + cx."""
    n = pos.shape[0]
    xmin, ymin = pos[:, 0].min(), pos[:, 1].min()
    span_x, span_y = pos[:, 0].max() - xmin, pos[:, 1].max() - ymin
    nx, ny = 1, 1
    if math.isfinite(span_x) and math.isfinite(span_y) and math.isfinite(cell) and cell > 0:
        cap = _CELLS_PER_ROBOT * n + 16
        while (span_x / cell + 1) * (span_y / cell + 1) > cap:
            cell *= 2
        nx, ny = int(span_x / cell) + 1, int(span_y / cell) + 1
    else:  # no reach, or robots at infinity: one cell holds them all
        cell = math.inf
    cx = np.zeros(n, dtype=np.int64)
    cy = np.zeros(n, dtype=np.int64)
    first = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        fx, fy = (pos[i, 0] - xmin) / cell, (pos[i, 1] - ymin) / cell
        if math.isfinite(fx) and math.isfinite(fy):
            cx[i] = min(max(int(fx), 0), nx - 1)
            cy[i] = min(max(int(fy), 0), ny - 1)
        first[cy[i] * nx + cx[i] + 1] += 1
    for c in range(nx * ny):
        first[c + 1] += first[c]
    fill = first[:-1].copy()
    members = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cy[i] * nx + cx[i]
        members[fill[c]] = i
        fill[c] += 1
    return cx, cy, nx, ny, first, members


@compiled
def neighbours(pos: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """For each robot i, the robots j != i that may be within ``reach`` of it, in
    increasing j, as CSR: ``j[start[i]:start[i + 1]]``.

    A superset (squared distance, with a margin far above its rounding): the callers
    decide with ``hypot``, as the reference does.
    """
    n = pos.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    if n < 2:
        return start, np.zeros(0, dtype=np.int64)
    cx, cy, nx, ny, first, members = _grid(pos, reach)
    # Room for every candidate of the 3 x 3 cells around each robot: no growing.
    bound = 0
    for i in range(n):
        for gy in range(max(cy[i] - 1, 0), min(cy[i] + 2, ny)):
            row = gy * nx
            bound += first[row + min(cx[i] + 2, nx)] - first[row + max(cx[i] - 1, 0)]
    js = np.empty(bound, dtype=np.int64)
    reach2 = reach * reach * (1 + 1e-9)
    count = 0
    for i in range(n):
        run = count
        xi, yi = pos[i, 0], pos[i, 1]
        for gy in range(max(cy[i] - 1, 0), min(cy[i] + 2, ny)):
            # a row of up to 3 cells is one run of members
            row = gy * nx
            for m in range(first[row + max(cx[i] - 1, 0)], first[row + min(cx[i] + 2, nx)]):
                j = members[m]
                dx, dy = pos[j, 0] - xi, pos[j, 1] - yi
                js[count] = j
                # branch-free: about a third of the candidates pass, unpredictably
                count += (dx * dx + dy * dy <= reach2) & (j != i)
        for a in range(run + 1, count):  # insertion sort of robot i's few
            v = js[a]
            q = a
            while q > run and js[q - 1] > v:
                js[q] = js[q - 1]
                q -= 1
            js[q] = v
        start[i + 1] = count
    return start, js[:count].copy()


@compiled
def _sonar(
    pos: np.ndarray,
    yaw: np.ndarray,
    sonar_pose: np.ndarray,
    spread: np.ndarray,
    walls: np.ndarray,
    corners: np.ndarray,
    start: np.ndarray,
    nbr: np.ndarray,
    sonar_min: float,
    sonar_max: float,
    sonar_reach: float,
    half_diagonal: float,
) -> np.ndarray:
    """(N, K) sonar ranges, as :func:`simulator.sensors.sonar_ranges` reads them."""
    n, k_count = pos.shape[0], sonar_pose.shape[0]
    rays = max(spread.shape[0], 1)
    # The robots whose bodies robot i's sonars may reach (a superset: the cuts below are
    # exact, and a box out of reach is hit beyond sonar_max, if at all).
    close = np.empty(max(nbr.shape[0], 1), dtype=np.int64)
    reach2 = sonar_reach * sonar_reach * (1 + 1e-9)
    sonar = np.empty((n, k_count))
    for i in range(n):
        n_close = 0
        for q in range(start[i], start[i + 1]):
            j = nbr[q]
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            close[n_close] = j
            n_close += dx * dx + dy * dy <= reach2
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        for k in range(k_count):
            px, py, pa = sonar_pose[k, 0], sonar_pose[k, 1], sonar_pose[k, 2]
            ox = pos[i, 0] + c * px - s * py
            oy = pos[i, 1] + s * px + c * py
            nearest = math.inf
            for r in range(rays):
                ang = yaw[i] + pa
                if spread.shape[0] > 0:
                    ang = ang + spread[r]
                dx, dy = math.cos(ang), math.sin(ang)
                best = sonar_max
                for w in range(walls.shape[0]):
                    ax, ay, bx, by = walls[w, 0, 0], walls[w, 0, 1], walls[w, 1, 0], walls[w, 1, 1]
                    best = min(best, _hit(ox, oy, dx, dy, ax, ay, bx, by))
                for q in range(n_close):
                    j = close[q]
                    # the ray passes within the half diagonal of the box's centre, ahead
                    cx, cy = pos[j, 0] - ox, pos[j, 1] - oy
                    if abs(cx * dy - cy * dx) > half_diagonal + 1e-9:
                        continue
                    if cx * dx + cy * dy < -half_diagonal:
                        continue
                    for e in range(4):
                        f = (e + 1) % 4
                        ax, ay, bx, by = (
                            corners[j, e, 0],
                            corners[j, e, 1],
                            corners[j, f, 0],
                            corners[j, f, 1],
                        )
                        best = min(best, _hit(ox, oy, dx, dy, ax, ay, bx, by))
                nearest = min(nearest, best)
            sonar[i, k] = min(max(nearest, sonar_min), sonar_max)
    return sonar


@compiled
def _robots_seen(
    pos: np.ndarray,
    yaw: np.ndarray,
    start: np.ndarray,
    nbr: np.ndarray,
    fiducial_range: float,
    half_fov: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, range, bearing) of each robot that robot i's fiducial finder sees, sorted by i
    then by the robot seen, as ``Engine._robot_detections`` picks them."""
    pairs = nbr.shape[0]
    seen_i = np.empty(pairs, dtype=np.int64)
    seen_r = np.empty(pairs)
    seen_b = np.empty(pairs)
    seen = 0
    for i in range(pos.shape[0]):
        for q in range(start[i], start[i + 1]):
            j = nbr[q]
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            d = math.hypot(dx, dy)
            if not d <= fiducial_range:
                continue
            b = _wrap_bearing(math.atan2(dy, dx) - yaw[i])
            if b >= -half_fov and b <= half_fov:
                seen_i[seen] = i
                seen_r[seen] = d
                seen_b[seen] = b
                seen += 1
    return seen_i[:seen].copy(), seen_r[:seen].copy(), seen_b[:seen].copy()


@compiled
def sense(
    pos: np.ndarray,
    yaw: np.ndarray,
    sonar_pose: np.ndarray,
    spread: np.ndarray,
    walls: np.ndarray,
    markers: np.ndarray,
    length: float,
    width: float,
    sonar_min: float,
    sonar_max: float,
    sonar_reach: float,
    fiducial_range: float,
    half_fov: float,
) -> tuple:
    """All robots' readings: sonar (N, K), marker range and bearing (N, M), the robots seen
    (i, range, bearing; sorted by i then by the robot seen) and pose (N, 3).

    ``sonar_pose`` (K, 3) is each sonar's (x, y, yaw) on the body; ``spread`` the ray
    angles across a cone, empty for one ray along its axis. ``walls`` (S, 2, 2) are tested
    against every ray; a robot's body box (``length`` x ``width``) only against the rays
    of the robots within ``sonar_reach`` of it, and only where the ray passes within the
    box's half diagonal of its centre, ahead of the sonar: exact cuts, as in the reference.
    """
    n, m_count = pos.shape[0], markers.shape[0]
    corners = _box_corners(pos, yaw, length, width)
    half_diagonal = math.hypot(length, width) / 2
    start, nbr = neighbours(pos, max(sonar_reach, fiducial_range))
    sonar = _sonar(
        pos,
        yaw,
        sonar_pose,
        spread,
        walls,
        corners,
        start,
        nbr,
        sonar_min,
        sonar_max,
        sonar_reach,
        half_diagonal,
    )
    rng = np.empty((n, m_count))
    bearing = np.empty((n, m_count))
    for i in range(n):
        for m in range(m_count):
            dx, dy = markers[m, 0] - pos[i, 0], markers[m, 1] - pos[i, 1]
            rng[i, m] = math.hypot(dx, dy)
            bearing[i, m] = _wrap_bearing(math.atan2(dy, dx) - yaw[i])
    seen_i, seen_r, seen_b = _robots_seen(pos, yaw, start, nbr, fiducial_range, half_fov)
    pose = np.empty((n, 3))
    for i in range(n):
        pose[i, 0] = pos[i, 0]
        pose[i, 1] = pos[i, 1]
        pose[i, 2] = (yaw[i] + math.pi) % (2 * math.pi) - math.pi
    return sonar, rng, bearing, seen_i, seen_r, seen_b, pose


_warm = False


def warm_up() -> None:
    """Compile the kernel (or load it from numba's cache) now, once per process, so that
    a world's first tick is not the one that pays for it."""
    global _warm
    if _warm:
        return
    pos = np.array([[1.0, 1.0], [1.5, 1.2], [40.0, 30.0]])
    yaw = np.array([0.0, 1.0, -2.0])
    poses = np.array([[0.22, 0.0, 0.0], [0.0, 0.19, math.pi / 2]])
    walls = np.array([[[0.0, 0.0], [50.0, 0.0]], [[50.0, 0.0], [50.0, 40.0]]])
    markers = np.array([[0.0, 3.0]])
    sense(pos, yaw, poses, np.zeros(0), walls, markers, 0.44, 0.38, 0.0, 5.0, 5.5, 8.0, 3.2)
    _warm = True
