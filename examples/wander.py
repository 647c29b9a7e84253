"""A minimal controller that speaks only a robot's key space: the shape of any agent.

It answers each sense frame with a velocity command: forward, turning away from the
nearest sonar echo. Nothing here knows whether a simulator or a real robot answers.

    swarm sim --robots 1 --duration 60 --listen tcp/127.0.0.1:7447 &
    python examples/wander.py --robot r0 --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse

from swarm.inbox import Inbox
from swarm.keys import WorldKeys
from swarm.messages import MessageError, SenseFrame, VelocityCommand, WorldState, decode
from swarm.transport import Endpoints, open_session


def steer(frame: SenseFrame) -> VelocityCommand:
    ranges = frame.sonar.ranges
    nearest = min(range(len(ranges)), key=ranges.__getitem__)
    if ranges[nearest] > 0.8:
        return VelocityCommand(frame.tick, 0.4, 0.0)
    turn = -1.0 if nearest >= len(ranges) // 2 else 1.0  # echo on the left: turn right
    return VelocityCommand(frame.tick, 0.05, turn)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="r0")
    parser.add_argument("--world-id", default="default")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    args = parser.parse_args()

    keys = WorldKeys(args.world_id)
    robot = keys.robot(args.robot)
    session = open_session(Endpoints(connect=(args.connect,)))
    inbox = Inbox()
    entities = [
        session.declare_subscriber(robot.sense, inbox.callback("sense")),
        session.declare_subscriber(keys.world_state, inbox.callback("world")),
    ]
    cmd_vel = session.declare_publisher(robot.cmd_vel)
    # The lockstep simulator waits for a live agent token before it steps this robot.
    entities += [cmd_vel, session.liveliness().declare_token(robot.alive_agent)]
    answered = 0
    try:
        while (item := inbox.get()) is not None:
            try:
                if item.tag == "world" and decode(WorldState, item.payload).state == "ended":
                    break
                if item.tag == "sense":
                    cmd_vel.put(steer(decode(SenseFrame, item.payload)).encode())
                    answered += 1
            except MessageError as exc:
                print(f"dropped a bad sample on {item.key}: {exc}")
    finally:
        for entity in reversed(entities):
            entity.undeclare()
        session.close()
    print(f"answered {answered} sense frames")


if __name__ == "__main__":
    main()
