"""Checkpoints of the simulated world, so that a restarted simulator resumes it.

The whole engine is kept: the pymunk space (bodies, joints, velocities), the motors and
commands, the resource levels, the lives, the tick and the random generator. A resumed
world steps on exactly as the original would have from that tick.

A checkpoint is a pickle, written atomically (temporary file, fsync, rename), behind a
small JSON header line that says what it is, for which world configuration and which
tick. Pickles run code when loaded: keep checkpoints in a folder only the simulator's
user can write, as any state directory of a service.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

from simulator.engine import Engine
from swarm.config import WorldConfig, config_to_dict
from swarm.files import write_atomic

MAGIC = "zenoh-swarm world checkpoint"
SCHEMA = 1


class CheckpointError(ValueError):
    """A world checkpoint that cannot be used."""


def save_engine(engine: Engine, path: Path, seed: int) -> None:
    header = {
        "magic": MAGIC,
        "schema": SCHEMA,
        "seed": seed,
        "tick": engine.tick,
        "world": config_to_dict(engine.cfg),
    }
    body = pickle.dumps(engine.state(), protocol=pickle.HIGHEST_PROTOCOL)
    write_atomic(path, json.dumps(header).encode() + b"\n" + body)


def load_engine(path: Path, cfg: WorldConfig, seed: int) -> Engine:
    """The engine saved in ``path``; raise CheckpointError if it is not one of this world
    and seed."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read {path}: {exc}") from None
    line, _, body = data.partition(b"\n")
    try:
        header: Any = json.loads(line)
    except ValueError:
        raise CheckpointError(f"{path}: not a world checkpoint") from None
    if type(header) is not dict or header.get("magic") != MAGIC:
        raise CheckpointError(f"{path}: not a world checkpoint")
    if header.get("schema") != SCHEMA:
        raise CheckpointError(f"{path}: checkpoint schema {header.get('schema')!r}")
    if header.get("world") != json.loads(json.dumps(config_to_dict(cfg))):
        raise CheckpointError(f"{path}: a checkpoint of another world configuration")
    if header.get("seed") != seed:
        raise CheckpointError(f"{path}: a checkpoint of seed {header.get('seed')}, not {seed}")
    try:
        state = pickle.loads(body)  # noqa: S301 - our own file, see the module docstring
        return Engine.from_state(state)
    except Exception as exc:
        raise CheckpointError(f"{path}: damaged checkpoint: {type(exc).__name__}") from None
