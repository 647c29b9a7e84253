"""Checkpoints of an agent's learning state, so that a restarted agent loses nothing.

What is kept: the Q-table, the visit counts, the update counter, the thresholds, the
expert state, the exchange count and the random streams' states. Not kept: the running
action (a restarted agent starts a new one) and anything the robot itself knows (its
levels, lives and deaths come with the next sense frame).

A checkpoint is a small JSON file, written atomically: to a temporary file in the same
folder, flushed and fsynced, then renamed over the old one (and the folder fsynced), so
that a crash at any moment leaves the old checkpoint or the new one, never half of one.
A file that does not validate is moved aside (``.bad``) and the agent starts afresh,
with a warning: a bad file never stops an agent.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.learning import ACTIONS, N_STATES
from swarm.files import write_atomic

if TYPE_CHECKING:
    from agents.core import AgentCore

log = logging.getLogger("swarm.agent")

SCHEMA = 1


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used."""


def checkpoint_path(folder: Path, world_id: str, robot: str) -> Path:
    return Path(folder) / f"{world_id}-{robot}.checkpoint.json"


def _rng_state(rng: Any) -> list:
    version, internal, gauss = rng.getstate()
    return [version, list(internal), gauss]


def _set_rng_state(rng: Any, state: Any) -> None:
    try:
        version, internal, gauss = state
        rng.setstate((version, tuple(internal), gauss))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"bad random state: {exc}") from None


def snapshot(core: AgentCore, robot: str, world_id: str, time: float) -> dict[str, Any]:
    """The learning state of ``core`` as plain data."""
    state: dict[str, Any] = {
        "schema": SCHEMA,
        "world_id": world_id,
        "robot": robot,
        "mode": core.mode,
        "time": time,
        "q": [list(row) for row in core.learner.q],
        "visits": [list(row) for row in core.learner.visits],
        "updates": core.learner.updates,
        "thresholds": list(core.thresholds),
        "expert": core.expert.value,
        "exchanges": core.exchanges,
        "rng_actions": _rng_state(core.learner.rng),
    }
    exchange_rng = getattr(core.exchange, "rng", None)
    if exchange_rng is not None:
        state["rng_exchange"] = _rng_state(exchange_rng)
    return state


def save(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (temp file, fsync, rename, fsync folder)."""
    write_atomic(path, json.dumps(state).encode())


def _table(value: Any, name: str, kind: type) -> list[list]:
    if (
        type(value) is not list
        or len(value) != N_STATES
        or any(type(row) is not list or len(row) != len(ACTIONS) for row in value)
    ):
        raise CheckpointError(f"{name}: expected {N_STATES} x {len(ACTIONS)} values")
    for row in value:
        for x in row:
            if kind is float and (type(x) not in (int, float) or not math.isfinite(x)):
                raise CheckpointError(f"{name}: not a finite number: {x!r}")
            if kind is int and (type(x) is not int or x < 0):
                raise CheckpointError(f"{name}: not a count: {x!r}")
    return [[kind(x) for x in row] for row in value]


def load(path: Path, robot: str, world_id: str, mode: str) -> dict[str, Any]:
    """Read and validate a checkpoint; raise CheckpointError with the reason."""
    try:
        state = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"cannot read {path}: {exc}") from None
    if type(state) is not dict or state.get("schema") != SCHEMA:
        raise CheckpointError(f"{path}: not a checkpoint of schema {SCHEMA}")
    for key, want in (("robot", robot), ("world_id", world_id), ("mode", mode)):
        if state.get(key) != want:
            raise CheckpointError(f"{path}: {key} is {state.get(key)!r}, expected {want!r}")
    state["q"] = _table(state.get("q"), "q", float)
    state["visits"] = _table(state.get("visits"), "visits", int)
    thresholds = state.get("thresholds")
    if (
        type(thresholds) is not list
        or len(thresholds) != 2
        or not all(type(t) in (int, float) and 0.0 <= t <= 1.0 for t in thresholds)
    ):
        raise CheckpointError(f"{path}: thresholds must be two numbers in [0, 1]")
    for key in ("updates", "exchanges"):
        if type(state.get(key)) is not int or state[key] < 0:
            raise CheckpointError(f"{path}: {key} must be a count")
    expert = state.get("expert")
    if type(expert) not in (int, float) or not (math.isfinite(expert) and expert >= 0):
        raise CheckpointError(f"{path}: expert state must be a finite number >= 0")
    for key in ("rng_actions", "rng_exchange"):
        if key in state or key == "rng_actions":
            _set_rng_state(random.Random(), state.get(key))  # it must load, before any change
    return state


def restore(core: AgentCore, state: dict[str, Any]) -> None:
    """Put a validated checkpoint's learning state into ``core``."""
    core.learner.q = [list(row) for row in state["q"]]
    core.learner.visits = [list(row) for row in state["visits"]]
    core.learner.updates = state["updates"]
    core.thresholds = [float(t) for t in state["thresholds"]]
    core.expert.value = float(state["expert"])
    core.exchanges = state["exchanges"]
    _set_rng_state(core.learner.rng, state.get("rng_actions"))
    exchange_rng = getattr(core.exchange, "rng", None)
    if exchange_rng is not None and "rng_exchange" in state:
        _set_rng_state(exchange_rng, state["rng_exchange"])


def resume(core: AgentCore, path: Path, robot: str, world_id: str) -> bool:
    """Load ``path`` into ``core`` if it exists; a bad file is moved aside. True if
    resumed."""
    if not Path(path).exists():
        return False
    try:
        restore(core, load(path, robot, world_id, core.mode))
    except CheckpointError as exc:
        bad = Path(path).with_name(Path(path).name + ".bad")
        os.replace(path, bad)
        log.warning("%s; moved it to %s and starting afresh", exc, bad)
        return False
    log.info(
        "agent for %s resumed from %s (%d updates, thresholds %.3f, %.3f)",
        robot,
        path,
        core.learner.updates,
        *core.thresholds,
    )
    return True
