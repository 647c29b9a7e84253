"""The largest sample the simulator can publish in its world, known before it opens its
session: whether it may ask for Zenoh's low-latency transport (swarm.transport), which
does not split a sample, and closes a link on one larger than that link's batch."""

from __future__ import annotations

from simulator.engine import Engine
from swarm.config import RESOURCE_TYPES
from swarm.messages import Fiducial, Fiducials, RobotStatus, StatusBatch

# The longest integer msgpack writes (a uint64 after its type byte): a tick, an id, a count.
_LONGEST_INT = (1 << 64) - 1

# The drops' counts by reason ride in the world's "ended" state: a few reasons, each a
# short name and a count. The room left for them beside the state as it starts.
DROPS_ROOM = 2048


def largest_sample(engine: Engine, world_state: bytes) -> int:
    """At most how many bytes one sample of the simulator takes in ``engine``'s world:
    the largest of :func:`sample_bounds`."""
    return max(sample_bounds(engine, world_state).values())


def sample_bounds(engine: Engine, world_state: bytes) -> dict[str, int]:
    """At most how many bytes each of the simulator's samples that grow with its world
    takes: the sense batch (every robot sees every marker and every other robot), a
    robot's fiducials, the status batch, the answer to a query of the sonars' geometry,
    and the world's state (``world_state`` as it starts, with room for the counts of
    drops). The others (odometry, power, the clock, events, health) are of a fixed size."""
    n = len(engine.names)
    kinds = [marker.kind for marker in engine.arena.markers] + ["robot"]
    longest = max(kinds, key=len)
    detection = Fiducial(longest, _LONGEST_INT, 0.0, 0.0)
    fiducials = Fiducials(0.0, (detection,) * (len(kinds) - 1 + n - 1)).encode()
    status = RobotStatus(
        0.0, True, 0.0, 0.0, _LONGEST_INT, 0.0, 0.0, 0.0, 0.0, (0.0,) * len(RESOURCE_TYPES), True
    ).encode()
    statuses = StatusBatch(_LONGEST_INT, 0.0, engine.names, (status,) * n).encode()
    return {
        "sense batch": engine.sense_batch_bound(),
        "fiducials": len(fiducials),
        "status batch": len(statuses),
        "sonar geometry": len(engine.sonar_geometry().encode()),
        "world state": len(world_state) + DROPS_ROOM,
    }
