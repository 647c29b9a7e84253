"""A single agent's sense frame read and answered in one compiled call.

An agent that runs alone (``swarm run``'s default: one process per agent) took its
frame's bytes through ``read_frame`` (a compiled read and a view of it), its host's
checks and the agent's ``on_view`` (``agent_tick``, then ``conclude``, which makes the
command's and the output's objects), some twenty Python calls a tick. In a lockstep relay
each costs several times its warm cost (docs/performance.md). :func:`answer_frame` reads
the frame and, if it is plain (the sonars of the agent's geometry, a tick after its
last, no death), runs ``agent_tick`` on it in the same call; the host then sends the
velocity command's bytes, unless the agent decides, reports or switches its actuator in
this tick, which go on in Python (``conclude``) with the same numbers.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from agents import behavior_kernels, frame_kernels, tick_kernel
from agents.frame_kernels import read_sense_frame
from agents.tick_kernel import DEATHS, LAST_TICK, agent_tick
from swarm import frame_layout
from swarm import msgpack_kernels as mk
from swarm.frame_layout import DEATHS as FRAME_DEATHS
from swarm.frame_layout import SONARS, TICK
from swarm.jit import compiled

NOT_READ = -2  # the compiled read did not read it: read_frame (decode) does
NOT_PLAIN = -1  # read, but the host's checks and on_view take it from here

# The kernels it calls compile into it, theirs too: its cache goes when one of their
# sources changes.
_kernel = partial(
    compiled, depends_on=(frame_kernels, tick_kernel, behavior_kernels, frame_layout, mk)
)


@_kernel
def answer_frame(
    payload: bytes,
    data: np.ndarray,
    schema_version: int,
    hot: np.ndarray,
    sonar_cos: np.ndarray,
    sonar_sin: np.ndarray,
    gains: np.ndarray,
    full_level: float,
    timeout: float,
) -> tuple[int, float, int, float, float, bool]:
    """(status, tick, state, v, w, actuator): the frame read into ``data`` (as
    ``read_frame`` reads it) and, when it is plain, :func:`agent_tick`'s answer with its
    status (RUNNING, UNDECIDED or FINISHED), the agent's last tick set to it. NOT_READ
    where the compiled read gives up; NOT_PLAIN for a frame of other sonars, not after
    the last one (the first, a repeat, an older one), or showing a death."""
    if read_sense_frame(payload, data, schema_version) != frame_kernels.READ:
        return NOT_READ, -1.0, 0, 0.0, 0.0, False
    tick = data[TICK]
    if tick < 0.0 or not tick > hot[LAST_TICK] or data[FRAME_DEATHS] != hot[DEATHS]:
        return NOT_PLAIN, tick, 0, 0.0, 0.0, False
    if data[SONARS] != sonar_cos.shape[0]:
        return NOT_PLAIN, tick, 0, 0.0, 0.0, False
    status, state, v, w, actuator = agent_tick(
        data, hot, sonar_cos, sonar_sin, gains, full_level, timeout
    )
    hot[LAST_TICK] = tick
    return status, tick, state, v, w, actuator
