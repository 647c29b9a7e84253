"""An agent's tick in one compiled call: its state, its reward's counts, whether its
action has finished, and the running action's commands (:func:`agent_tick`).

An agent answers every frame, and most frames only add a step to the running action's
counts and steer it on. Done in Python, that is a dozen calls and attribute lookups an
agent a tick, several times what the compiled behaviour costs. Here the numbers the tick
reads and writes (the agent's *hot state*) live in one float64 array, laid out below,
that :class:`agents.core.AgentCore` keeps and the kernel updates in place; the decisions
(a new action, its reward, the Q update), which come every few seconds, stay in Python.

The arithmetic is :mod:`agents.core`'s of before, term for term (comparisons and counts
only; the counts are exact in float64 far beyond any run), so a seeded run gives the same
numbers as it did.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from agents import behavior_kernels
from agents.behavior_kernels import WORK, behave
from swarm import frame_layout
from swarm.frame_layout import DEATHS as FRAME_DEATHS
from swarm.frame_layout import LEVELS, REFILLING, SONARS, TICK, TIME, WORKING, X, Y
from swarm.jit import compiled

# The hot state's layout. A flag is 0.0 or 1.0; an action is its code, or -1.0 for none.
THRESHOLDS = 0  # two: the resources' thresholds, in RESOURCE_TYPES order
TURNAROUND = 2  # two: the resource has been below its threshold since its last refuel
WORKED = 4  # steps of the running action spent working (c_w)
BELOW = 5  # steps of it with a level below its threshold (c_b)
REFUELLED = 6  # flag: a refuel turned a resource around during it (c_t)
ACTION = 7
ACTION_STATE = 8  # the state the running action started in
ACTION_START = 9  # the simulated time it started at
ACTUATOR = 10  # the task actuator as last commanded: 0.0 off, 1.0 on, -1.0 unknown
DEATHS = 11  # the robot's deaths as of the last frame
LAST_TICK = 12  # the last frame's tick; NaN before the first frame (or beyond 2**53)
HOT_SIZE = 13

# What agent_tick found.
RUNNING = 0  # the action goes on: its commands are the kernel's
UNDECIDED = 1  # no action yet: nothing counted, decide now
FINISHED = 2  # the action has finished: this step counted, decide now

NO_ACTION = -1.0
UNKNOWN = -1.0  # the actuator's state, at the start and after a new world
NO_TASK = -1  # a command batch's task code where the actuator does not change

# behave's module compiles into this kernel: its cache goes when either source changes.
_kernel = partial(compiled, depends_on=(frame_layout, behavior_kernels))


@_kernel
def agent_tick(
    frame: np.ndarray,
    hot: np.ndarray,
    sonar_cos: np.ndarray,
    sonar_sin: np.ndarray,
    gains: np.ndarray,
    full_level: float,
    timeout: float,
) -> tuple[int, int, float, float, bool]:
    """(status, state, v, w, task actuator) for a frame's view (``frame.data``).

    ``state`` is the frame's state index (agents.learning.state_index). With a running
    action the step is counted for its reward; the action has finished when the state
    changed, its refuel reached ``full_level`` or it ran for ``timeout``. (v, w, actuator)
    are the running action's behaviour when the status is RUNNING, zeros otherwise."""
    r = frame[LEVELS]
    b = frame[LEVELS + 1]
    s_r = 2 if r >= full_level else (0 if r < hot[THRESHOLDS] else 1)
    s_b = 2 if b >= full_level else (0 if b < hot[THRESHOLDS + 1] else 1)
    state = s_r * 3 + s_b
    action = int(hot[ACTION])
    if action < 0:
        return UNDECIDED, state, 0.0, 0.0, False
    # The step's counts. A refuel completes (c_t) when it turned a resource around: the
    # level had fallen below its threshold and a refill brought it back to full_level.
    below = False
    for k in range(2):
        level = frame[LEVELS + k]
        if level < hot[THRESHOLDS + k]:
            below = True
            hot[TURNAROUND + k] = 1.0
        elif level >= full_level and hot[TURNAROUND + k] != 0.0 and frame[REFILLING + k] != 0.0:
            hot[TURNAROUND + k] = 0.0
            hot[REFUELLED] = 1.0
    if frame[WORKING] != 0.0:
        hot[WORKED] += 1.0
    if below:
        hot[BELOW] += 1.0
    if state != int(hot[ACTION_STATE]) or frame[TIME] - hot[ACTION_START] >= timeout:
        return FINISHED, state, 0.0, 0.0, False
    if action != WORK and frame[LEVELS + action] >= full_level:
        return FINISHED, state, 0.0, 0.0, False
    v, w, actuator = behave(frame, action, sonar_cos, sonar_sin, gains)
    return RUNNING, state, v, w, actuator


@_kernel
def hosted_tick(
    out: np.ndarray,
    matches: np.ndarray,
    table: np.ndarray,
    sonar_cos: np.ndarray,
    sonar_sin: np.ndarray,
    sonar_counts: np.ndarray,
    gains: np.ndarray,
    full_level: float,
    timeout: float,
    ask_period: int,
    ask_phases: np.ndarray,
    answer: np.ndarray,
    commands: np.ndarray,
    tasks: np.ndarray,
    frames: np.ndarray,
    deciders: np.ndarray,
) -> tuple[float, int]:
    """:func:`agent_tick` for all of a host's agents, on the frames that a batch reader
    wrote into ``out`` (agents.frames.BatchReader.read_all): ``matches`` has a row per
    frame, its agent's index, its start in ``out`` and its size. Agent ``i`` keeps its
    hot state in ``table[i]``, its sonars' directions in the first ``sonar_counts[i]`` of
    ``sonar_cos[i]`` and ``sonar_sin[i]``; its answer goes to ``answer[i]`` (status,
    state, and the frame's x and y, which the exchange shares), ``commands[i]`` (v, w)
    and ``tasks[i]`` (the task code of a command batch: NO_TASK, 0 or 1). A status other
    than RUNNING leaves the rest to the agent's Python (its decision), the actuator too:
    its index goes to ``deciders``, in the agents' order. Each agent's frame's start and
    size in ``out`` go to ``frames[i]``.

    With the knowledge exchange (``ask_period`` > 0), a tick at which an agent asks its
    peers (the tick modulo ``ask_period`` is one of ``ask_phases``) is not answered here:
    the exchange's hooks run agent by agent.

    Only a plain tick is answered here: a frame for every agent, of the same tick, after
    the agent's last, with the sonars of its geometry and no death. Otherwise nothing is
    changed and the tick is -1.0: each agent answers its frame as it would alone. At a
    whole simulated second every agent reports as well, which is the host's Python's
    (AgentCore.report). Returns (the tick, how many agents decide)."""
    n = table.shape[0]
    if n == 0 or matches.shape[0] != n:
        return -1.0, 0
    starts = np.full(n, -1, dtype=np.int64)
    for r in range(n):
        i = matches[r, 0]
        if i < 0 or i >= n or starts[i] >= 0:
            return -1.0, 0
        starts[i] = r
    tick = out[matches[0, 1] + TICK]
    if tick < 0.0:
        return -1.0, 0
    if ask_period > 0:
        phase = tick % ask_period
        for k in range(ask_phases.shape[0]):
            if phase == ask_phases[k]:
                return -1.0, 0
    for r in range(n):
        i, start = matches[r, 0], matches[r, 1]
        if out[start + TICK] != tick or not tick > table[i, LAST_TICK]:
            return -1.0, 0
        if out[start + SONARS] != sonar_counts[i] or out[start + FRAME_DEATHS] != table[i, DEATHS]:
            return -1.0, 0
    deciding = 0
    for i in range(n):
        r = starts[i]
        start, size = matches[r, 1], matches[r, 2]
        hot = table[i]
        sonars = sonar_counts[i]
        status, state, v, w, actuator = agent_tick(
            out[start : start + size],
            hot,
            sonar_cos[i, :sonars],
            sonar_sin[i, :sonars],
            gains,
            full_level,
            timeout,
        )
        hot[LAST_TICK] = tick
        answer[i, 0] = status
        answer[i, 1] = state
        answer[i, 2] = out[start + X]
        answer[i, 3] = out[start + Y]
        commands[i, 0] = v
        commands[i, 1] = w
        tasks[i] = NO_TASK
        frames[i, 0] = start
        frames[i, 1] = size
        if status == RUNNING:
            on = 1.0 if actuator else 0.0
            if on != hot[ACTUATOR]:
                hot[ACTUATOR] = on
                tasks[i] = 1 if actuator else 0
        else:
            deciders[deciding] = i
            deciding += 1
    return tick, deciding
