"""The simulator and agents as separate processes: lockstep with agents dying and coming
back, bad input on the wire, the geometry request and the real-time clock."""

from __future__ import annotations

import math
import signal
import time

import msgpack

from swarm.messages import SCHEMA_VERSION, SonarGeometry, VelocityCommand, decode
from tests.procs import Observer, new_endpoint

V = SCHEMA_VERSION  # of the hand-made payloads below


def start_sim(procs, endpoint, world_id, *extra):
    return procs.start(
        "sim", "sim", "--world-id", world_id, "--listen", endpoint, "--observer", "test", *extra
    )


def start_agent(procs, name, endpoint, world_id, robot, *extra):
    return procs.start(
        name, "agent", "--robot", robot, "--world-id", world_id, "--connect", endpoint, *extra
    )


def test_world_carries_on_when_an_agent_is_killed_and_waits_again_when_it_returns(procs):
    ep, wid = new_endpoint(), "kill"
    start_sim(procs, ep, wid)  # runs until stopped
    obs = Observer(ep, wid)
    obs.watch_odometry("r1")
    try:
        for r in ("r0", "r1", "r2"):
            start_agent(procs, r, ep, wid, r)
        obs.wait_for(lambda: obs.agents == {"r0", "r1", "r2"}, "three agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r1") >= 20.0, "20 simulated seconds")
        procs.procs["r1"].send_signal(signal.SIGKILL)
        procs.wait("r1")
        obs.wait_for(lambda: "r1" not in obs.agents, "r1's token to go")
        # The world keeps stepping without r1; its robot stops by the watchdog.
        seen_at = obs.sim_time("r0")
        obs.wait_for(lambda: obs.sim_time("r0") >= seen_at + 10.0, "10 s without r1")
        unattended = [s.time for s in obs.status["r1"] if not s.commanded and s.time > 1.0]
        assert unattended, "r1's status must say it gets no commands"
        # The last command came at most 1.5 s before the first uncommanded status; 0.6 s of
        # watchdog and at most 1.7 s of braking later the wheels stand still.
        stop_by = unattended[0] + 2.0
        assert all(not s.commanded for s in obs.status["r1"] if s.time >= unattended[0])
        stopped = [o for o in obs.odom["r1"] if o.time >= stop_by]
        assert stopped and all(o.v == 0.0 and o.w == 0.0 for o in stopped)
        assert any(o.v != 0.0 or o.w != 0.0 for o in obs.odom["r1"] if o.time < unattended[0])
        # An agent for r1 comes back: the world waits for it again and it drives again.
        start_agent(procs, "r1-again", ep, wid, "r1")
        obs.wait_for(lambda: "r1" in obs.agents, "r1 back")
        back_at = obs.sim_time("r0")
        obs.wait_for(
            lambda: any(s.commanded for s in obs.status["r1"] if s.time > back_at),
            "commands for r1 again",
        )
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world")
        for name in ("sim", "r0", "r2", "r1-again"):
            assert procs.wait(name) == 0, procs.log(name)
    finally:
        obs.close()


def test_bad_samples_are_dropped_and_counted_never_fatal(procs):
    ep, wid = new_endpoint(), "bad"
    start_sim(procs, ep, wid, "--duration", "60", "--robots", "1")
    obs = Observer(ep, wid)
    rk = obs.keys.robot("r0")
    try:
        start_agent(procs, "r0", ep, wid, "r0", "--robots", "1")
        obs.wait_for(lambda: obs.agents == {"r0"}, "the agent")
        good_command = VelocityCommand(-1, 0.1, 0.0).encode()
        garbage = [
            b"",
            b"\xc1\xc1\xc1",
            msgpack.packb([1, 2, 3]),
            good_command + b"trailing",
            msgpack.packb({"_v": V, "_t": "cmd_vel", "tick": 0, "v": float("nan"), "w": 0.0}),
            msgpack.packb({"_v": V, "_t": "cmd_vel", "tick": 0, "v": "fast", "w": 0.0}),
            msgpack.packb({"_v": 99, "_t": "cmd_vel", "tick": 0, "v": 0.1, "w": 0.0}),
        ]
        # Publish to the agent's sense key only once Zenoh knows its subscription.
        sense = obs.session.declare_publisher(rk.sense)
        obs.entities.append(sense)
        obs.entities.append(sense.declare_matching_listener(lambda _: obs.inbox.wake()))
        obs.wait_for(lambda: sense.matching_status.matching, "the agent's subscription")
        for payload in garbage:
            obs.session.put(rk.cmd_vel, payload)
            obs.session.put(rk.cmd_task, payload)
            sense.put(payload)  # the agent must drop these too
        obs.session.put(f"{obs.keys.prefix}/robot/ghost/cmd/vel", good_command)
        obs.declare_observer_token()
        obs.wait_for(obs.ended, "the end of the world")
        dropped = obs.world_states[-1].info["dropped"]
        assert dropped.get("invalid", 0) >= 2 * len(garbage)
        # The ghost's one command, once; or twice when it came as the simulator chose its
        # inbox's channel before the first tick, when the new subscription and the old one
        # both deliver for a moment (SimDriver._choose_channel).
        assert dropped.get("unknown robot", 0) in (1, 2)
        assert procs.wait("sim") == 0
        assert procs.wait("r0") == 0
        assert "dropped sample on" in procs.log("r0")
        assert obs.world_states[-1].time == 60.0
    finally:
        obs.close()


def test_sonar_geometry_is_answered_on_request(procs):
    ep, wid = new_endpoint(), "geo"
    start_sim(procs, ep, wid, "--robots", "2")
    obs = Observer(ep, wid)
    try:
        obs.wait_for(lambda: obs.sim_alive, "the simulator")
        replies = list(obs.session.get(obs.keys.robot("r1").sonar_geometry, timeout=10))
        good = [r.ok for r in replies if r.ok is not None]
        assert len(good) == 1
        geometry = decode(SonarGeometry, good[0].payload.to_bytes())
        degrees = [round(math.degrees(p.yaw)) for p in geometry.poses]
        assert degrees == [-90, -50, -30, -10, 10, 30, 50, 90]
        assert geometry.max_range == 5.0
        assert math.isclose(math.degrees(geometry.cone), 15.0)
        for p in geometry.poses:  # on the edge of the 0.44 x 0.38 body
            assert math.isclose(max(abs(p.x) / 0.22, abs(p.y) / 0.19), 1.0, rel_tol=1e-9)
        procs.procs["sim"].send_signal(signal.SIGTERM)
        assert procs.wait("sim") == 0
    finally:
        obs.close()


def test_real_time_clock_is_paced_by_the_wall_clock(procs):
    ep, wid = new_endpoint(), "rt"
    start_sim(procs, ep, wid, "--robots", "1", "--rtf", "20", "--duration", "10")
    obs = Observer(ep, wid)
    try:
        obs.wait_for(lambda: obs.sim_alive, "the simulator")
        start_agent(procs, "r0", ep, wid, "r0", "--robots", "1")
        obs.wait_for(lambda: obs.agents == {"r0"}, "the agent")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.world_states, "the start")
        started = time.monotonic()
        obs.wait_for(obs.ended, "the end")
        elapsed = time.monotonic() - started
        assert elapsed >= 0.9 * 10 / 20  # 10 simulated s at x20 cannot take less than 0.5 s
        assert elapsed < 5.0  # and at x1 it would take 10 s
        assert obs.world_states[0].clock == "realtime"
        assert procs.wait("sim") == 0
        assert procs.wait("r0") == 0
        assert any(s.commanded for s in obs.status["r0"])
    finally:
        obs.close()


def test_liveliness_tokens_of_simulator_robots_and_agents(procs):
    ep, wid = new_endpoint(), "tokens"
    start_sim(procs, ep, wid, "--robots", "2")
    session_cfg = Observer(ep, wid)
    try:
        session_cfg.wait_for(lambda: session_cfg.sim_alive, "the simulator")
        start_agent(procs, "r0", ep, wid, "r0", "--robots", "2")
        session_cfg.wait_for(lambda: session_cfg.agents == {"r0"}, "the agent token")
        replies = session_cfg.session.liveliness().get(f"{session_cfg.keys.prefix}/alive/**")
        keys = sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)
        prefix = session_cfg.keys.prefix
        assert keys == sorted(
            [
                f"{prefix}/alive/sim",
                f"{prefix}/alive/robot/r0",
                f"{prefix}/alive/robot/r1",
                f"{prefix}/alive/agent/r0",
            ]
        )
        procs.procs["sim"].send_signal(signal.SIGTERM)
        assert procs.wait("sim") == 0
        assert procs.wait("r0") == 0  # the agent leaves when its world ends
    finally:
        session_cfg.close()


def test_two_worlds_share_a_network_without_crosstalk(procs):
    ep = new_endpoint()
    procs.start(
        "sim-a",
        "sim",
        "--world-id",
        "a",
        "--listen",
        ep,
        "--robots",
        "1",
        "--duration",
        "30",
        "--observer",
        "test",
        "--seed",
        "1",
    )
    procs.start(
        "sim-b",
        "sim",
        "--world-id",
        "b",
        "--connect",
        ep,
        "--robots",
        "1",
        "--duration",
        "30",
        "--observer",
        "test",
        "--seed",
        "2",
    )
    a, b = Observer(ep, "a"), Observer(ep, "b")
    try:
        procs.start(
            "agent-a", "agent", "--robot", "r0", "--world-id", "a", "--connect", ep, "--robots", "1"
        )
        procs.start(
            "agent-b", "agent", "--robot", "r0", "--world-id", "b", "--connect", ep, "--robots", "1"
        )
        a.wait_for(lambda: a.agents == {"r0"}, "agent a")
        b.wait_for(lambda: b.agents == {"r0"}, "agent b")
        a.declare_observer_token()
        b.declare_observer_token()
        a.wait_for(lambda: a.ended() and len(a.status.get("r0", [])) >= 31, "world a to end")
        b.wait_for(lambda: b.ended() and len(b.status.get("r0", [])) >= 31, "world b to end")
        assert len(a.world_states) == 2 and len(b.world_states) == 2
        assert a.world_states[0].seed == 1 and b.world_states[0].seed == 2
        assert len(a.status["r0"]) == len(b.status["r0"]) == 31
        for name in ("sim-a", "sim-b", "agent-a", "agent-b"):
            assert procs.wait(name) == 0, procs.log(name)
    finally:
        a.close()
        b.close()


def test_driver_streams_and_clock_match_the_sense_frames(procs):
    """Subscribing to the driver-style keys makes the simulator publish them, with the
    same readings as the sense frame of the same tick."""
    from swarm.inbox import Inbox
    from swarm.messages import (
        Clock,
        Fiducials,
        Odometry,
        Power,
        SenseFrame,
        SonarScan,
        TaskState,
    )

    ep, wid = new_endpoint(), "streams"
    start_sim(procs, ep, wid, "--robots", "2", "--duration", "20")
    obs = Observer(ep, wid)
    rk = obs.keys.robot("r1")
    inbox = Inbox()
    kinds = {
        rk.sense: SenseFrame,
        rk.odom: Odometry,
        rk.sonar: SonarScan,
        rk.fiducials: Fiducials,
        rk.power: Power,
        rk.task_state: TaskState,
        obs.keys.clock: Clock,
    }
    subs = [obs.session.declare_subscriber(key, inbox.callback(key)) for key in kinds]
    try:
        start_agent(procs, "r0", ep, wid, "r0", "--robots", "2")
        start_agent(procs, "r1", ep, wid, "r1", "--robots", "2")
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "two agents")
        obs.declare_observer_token()
        obs.wait_for(obs.ended, "the end")
        got: dict[str, list] = {key: [] for key in kinds}
        while any(len(v) < 200 for v in got.values()):
            item = inbox.get(timeout=30)
            assert item is not None, {k: len(v) for k, v in got.items()}
            got[item.tag].append(item.payload)
        frames = {f.tick: f for f in (decode(SenseFrame, p) for p in got[rk.sense])}
        assert sorted(frames) == list(range(200))
        clock = [decode(Clock, p) for p in got[obs.keys.clock]]
        assert [c.tick for c in clock] == list(range(200))
        assert all(abs(c.time - c.tick * 0.1) < 1e-9 for c in clock)
        for key, cls in kinds.items():
            if cls in (SenseFrame, Clock):
                continue
            fields = {Odometry: "odom", SonarScan: "sonar", Fiducials: "fiducials"}
            field = {**fields, Power: "power", TaskState: "task"}[cls]
            msgs = [decode(cls, p) for p in got[key]]
            assert len(msgs) == 200, key  # every step while subscribed
            for msg in msgs:
                assert getattr(frames[round(msg.time / 0.1)], field) == msg, key
    finally:
        for sub in subs:
            sub.undeclare()
        obs.close()


def test_a_pace_the_world_cannot_keep_is_said_once_and_counted_at_the_end(procs):
    # x1e6 of 0.1 s ticks is a tick every 0.1 us: every tick ends too late.
    ep, wid = new_endpoint(), "too-fast"
    args = ("--world-id", wid, "--listen", ep, "--robots", "1", "--rtf", "1e6")
    procs.start("sim", "sim", *args, "--duration", "20", "--no-wait-for-agents")
    assert procs.wait("sim") == 0
    lines = procs.log("sim").splitlines()
    said = [line for line in lines if "resetting the schedule" in line]
    end = [line for line in lines if "ticks ended too late to catch up" in line]
    assert len(said) == 1 and "(1 so far)" in said[0], said[:3]
    assert len(end) == 1
    resets = int(end[0].split("real time: ")[1].split()[0])
    assert 100 <= resets <= 200  # most of the 200 ticks, each counted once
