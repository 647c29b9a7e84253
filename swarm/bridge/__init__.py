"""Bridges from real robot drivers to the robot key space.

``swarm bridge ros2`` stands where the simulator stands for one robot: it speaks the
robot key space of ``docs/protocol.md`` to an unchanged agent, and a ROS 2 Pioneer
driver's topics (RosAria or p2os) as zenoh-bridge-ros2dds puts them on Zenoh. What the
real robot cannot sense (the method's resource levels, its stations and task area) comes
from an emulator. ``docs/bridge.md`` documents the mapping.

Modules, one job each: :mod:`~swarm.bridge.cdr` (CDR bytes to values and back),
:mod:`~swarm.bridge.geometry` (sonar poses, frames, sonar points to ranges),
:mod:`~swarm.bridge.topics` (driver profiles and their Zenoh keys),
:mod:`~swarm.bridge.emulator` (resources, task, fiducials, lives: no I/O) and
:mod:`~swarm.bridge.ros2` (the process).
"""

from __future__ import annotations


class BridgeError(RuntimeError):
    """A bridge cannot start: a bad option or namespace; the message says what to fix."""
