"""A hybrid world across three hosts made of network namespaces, and one host's cable pulled.

``base`` runs the router (deploy/router.json5) and the simulator, ``hostA`` and ``hostB``
run two agents each, every process a client of the router (deploy/client.json5) over a
veth LAN that the test makes (tests/netns.py). The test's observer is a relay process in
``base``; the root namespace gets no address. Needs root; CI runs as root.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from agents.exchange import OFFER_MAX_AGE_TICKS
from swarm.config import load_config
from tests.netns import HostProcesses, Lan, RelayObserver, cannot_make_namespaces
from tests.procs import Observer, ProcessGroup, new_endpoint

ROOT = Path(__file__).resolve().parents[1]
CLIENT = str(ROOT / "deploy" / "client.json5")
ROUTER = str(ROOT / "deploy" / "router.json5")
PORT = 7447
# Enough receiving threads that closing two dead links does not stall the router (see
# deploy/router.json5).
ROUTER_ENV = {"ZENOH_RUNTIME": "(rx: (worker_threads: 8))"}
HOSTS = {"hostA": ("r0", "r1"), "hostB": ("r2", "r3")}
# Each robot starts 1 m from a robot of the other host, far from its own host's other one:
# the first exchanges can only be between hosts.
SPAWN = {"r0": (1.0, 1.0), "r1": (7.0, 5.0), "r2": (2.0, 1.0), "r3": (6.0, 5.0)}
SLACK_M = 0.2  # a peer may answer from a snapshot a few ticks older than the query's


@pytest.fixture
def lan() -> Iterator[Lan]:
    reason = cannot_make_namespaces()
    if reason:
        pytest.skip(reason)
    net = Lan(list(HOSTS))
    try:
        net.create()
    except RuntimeError as exc:
        pytest.skip(f"cannot make the test hosts: {exc}")
    try:
        yield net
    finally:
        net.destroy()


@pytest.fixture
def hosts(lan: Lan, tmp_path: Path) -> Iterator[HostProcesses]:
    group = HostProcesses(tmp_path / "logs", lan)
    try:
        yield group
    finally:
        group.stop_all()


def world_file(tmp_path: Path) -> Path:
    names = sorted(SPAWN)
    text = (
        f"[world]\nrobots = {len(names)}\n"
        f"spawn_points = {[list(SPAWN[n]) for n in names]}\n"
        "[exchange]\nperiod_s = 2.0\n"
    )
    path = tmp_path / "world.toml"
    path.write_text(text)
    return path


Poses = dict[str, dict[int, tuple[float, float]]]


def poses_by_tick(obs: RelayObserver, dt: float) -> Poses:
    """Every robot's odometry position, by tick."""
    return {r: {round(o.time / dt): (o.x, o.y) for o in od} for r, od in obs.odom.items()}


def in_range(poses: Poses, robot: str, tick: int, radius: float) -> set[str] | None:
    """The other robots within ``radius`` of ``robot`` at ``tick``; None if unknown."""
    me = poses.get(robot, {}).get(tick)
    if me is None:
        return None
    return {
        other
        for other, track in poses.items()
        if other != robot and tick in track and math.dist(me, track[tick]) <= radius
    }


def odometry_gaps(poses: Poses) -> dict[str, list[tuple[int, int]]]:
    """Each robot's runs of ticks with no odometry sample, between its first and last
    (first and last tick of each run)."""
    gaps: dict[str, list[tuple[int, int]]] = {}
    for robot, track in poses.items():
        ticks = sorted(track)
        gaps[robot] = [(a + 1, b - 1) for a, b in zip(ticks, ticks[1:]) if b - a > 1]
    return gaps


def halted(obs: RelayObserver, robot: str) -> bool:
    """Uncommanded in its last status, and standing still in its last odometry."""
    st, od = obs.status.get(robot), obs.odom.get(robot)
    return bool(st and od) and not st[-1].commanded and od[-1].v == 0.0 and od[-1].w == 0.0


def commanded_since(obs: RelayObserver, robot: str, t: float) -> bool:
    return any(s.commanded and s.time > t for s in obs.status.get(robot, []))


def test_a_hybrid_world_across_three_hosts_survives_a_pulled_cable(
    lan: Lan, hosts: HostProcesses, tmp_path: Path
) -> None:
    world, wid = world_file(tmp_path), "multihost"
    cfg = load_config(world)
    dt, radius = cfg.world.dt, cfg.exchange.radius
    router = f"tcp/{lan.address('base')}:{PORT}"
    local = f"tcp/127.0.0.1:{PORT}"
    hosts.start_in(
        "base", "router", "router", "--config", ROUTER, "--listen", router, "--listen", local,
        env=ROUTER_ENV,
    )  # fmt: skip
    common = ["--zenoh-config", CLIENT, "--world-id", wid, "--world", str(world)]
    hosts.start_in("base", "sim", "sim", *common, "--connect", local, "--observer", "test")
    obs = RelayObserver(hosts, "base", local, wid)
    timings: dict[str, float | int] = {}
    try:
        for host, robots in HOSTS.items():
            for r in robots:
                hosts.start_in(host, r, "agent", "--robot", r, "--mode", "hybrid", *common,
                               "--connect", router)  # fmt: skip
        obs.wait_ready()
        everyone = set(SPAWN)
        obs.wait_for(lambda: obs.agents == everyone, "all four agents, from two hosts", 60)
        obs.wait_for(lambda: obs.sim_time("r0") >= 10.0, "10 simulated seconds", 60)
        start = time.monotonic()
        obs.wait_for(lambda: obs.sim_time("r0") >= 60.0, "60 simulated seconds", 60)
        timings["world rate, all hosts up (sim s per wall s)"] = 50 / (time.monotonic() - start)
        # (1) every agent commands its robot across the LAN, and the world advances.
        assert all(commanded_since(obs, r, 0.0) for r in everyone)

        # (3) Pull hostA's cable: its agents' tokens go after their 2 s lease, the world
        # stops waiting for them, their robots brake to a halt, hostB's carry on.
        a_robots, b_robots = set(HOSTS["hostA"]), set(HOSTS["hostB"])
        cut = time.monotonic()
        lan.set_link("hostA", up=False)
        obs.wait_for(lambda: obs.agents == b_robots, "hostA's agents to go", 30)
        timings["tokens gone after cut (wall s)"] = time.monotonic() - cut
        cut_sim = max(obs.sim_time(r) for r in b_robots)
        obs.wait_for(
            lambda: (
                all(halted(obs, r) for r in a_robots)
                and min(obs.sim_time(r) for r in b_robots) >= cut_sim + 5
            ),
            "hostA's robots halted by the watchdog",
            30,
        )
        timings["hostA robots halted after cut (wall s)"] = time.monotonic() - cut
        halt = time.monotonic()
        obs.wait_for(lambda: obs.sim_time("r2") >= cut_sim + 60, "60 s more, hostA cut off", 60)
        timings["world rate with hostA cut (sim s per wall s)"] = 55 / (time.monotonic() - halt)
        for r in a_robots:
            late = [o for o in obs.odom[r] if o.time > cut_sim + 5]
            assert late and all(o.v == 0.0 and o.w == 0.0 for o in late), r
            # It stays put, but for a death's restart at a spawn point.
            deaths = [s.deaths for s in obs.status[r] if s.time > cut_sim + 5]
            spots = {(round(o.x, 6), round(o.y, 6)) for o in late}
            assert len(spots) <= 1 + deaths[-1] - deaths[0], (r, spots)
            assert not any(s.commanded for s in obs.status[r] if s.time > cut_sim + 1), r
            last_cmd = max(s.time for s in obs.status[r] if s.commanded)
            stop = min(o.time for o in obs.odom[r] if o.time > last_cmd and o.v == 0.0)
            timings[f"{r} braked to 0 after its last command (sim s, <=)"] = stop - last_cmd
        for r in b_robots:
            assert commanded_since(obs, r, cut_sim + 5), r
            assert any(o.v != 0.0 for o in obs.odom[r] if o.time > cut_sim + 5), r
        back_sim_floor = max(obs.sim_time(r) for r in b_robots)

        # (4) Plug it back in: hostA's clients reconnect, its agents are waited for again
        # and command their robots again.
        plug = time.monotonic()
        lan.set_link("hostA", up=True)
        obs.wait_for(lambda: obs.agents == everyone, "hostA's agents back", 30)
        timings["tokens back after plug (wall s)"] = time.monotonic() - plug
        obs.wait_for(
            lambda: all(commanded_since(obs, r, back_sim_floor) for r in a_robots),
            "hostA's robots commanded again",
            30,
        )
        timings["hostA robots commanded again after plug (wall s)"] = time.monotonic() - plug
        resumed = max(obs.sim_time(r) for r in everyone)
        obs.wait_for(lambda: obs.sim_time("r0") >= resumed + 30, "30 s more, all four", 60)
        for r in everyone:
            assert all(s.commanded for s in obs.status[r] if s.time > resumed + 1), r

        hosts.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world", 30)
        for name in ("sim", *sorted(everyone)):
            assert hosts.wait(name, timeout=30) == 0, hosts.log(name)
        for r in a_robots:
            log = hosts.log(r)
            assert "waits for it to come back" in log and "a simulator is back" in log, log
    finally:
        obs.close()

    # (2) The range gate across hosts: a fusion (as asker or as peer) takes in no more
    # offers than there were robots within the radius at that tick, whichever host they
    # were on, so none at all with nobody near; and exchanges did cross between hosts
    # (askers whose only robots in range were on the other host).
    host_of = {r: h for h, robots in HOSTS.items() for r in robots}
    poses = poses_by_tick(obs, dt)
    crossed, unplaced = 0, []
    for robot, events in obs.exchanges.items():
        for e in events:
            if e.role not in ("asker", "peer"):
                continue  # a death's exchange asks everyone (D = A), by design
            near = in_range(poses, robot, e.tick, radius + SLACK_M)
            if near is None:
                unplaced.append((robot, e.tick))
                continue
            if e.role == "peer":
                # A peer fuses at its next tick boundaries what was asked a tick or two
                # before, when the asker stood where it asked from (it may have died and
                # restarted elsewhere since): the range held at one of those ticks.
                for back in range(1, OFFER_MAX_AGE_TICKS + 2):
                    near |= in_range(poses, robot, e.tick - back, radius + SLACK_M) or set()
            assert e.peers <= len(near), (robot, e, near)
            tight = in_range(poses, robot, e.tick, radius - SLACK_M) or set()
            if e.role == "asker" and tight and all(host_of[n] != host_of[robot] for n in near):
                crossed += 1
    assert crossed >= 2, {r: [(e.tick, e.peers) for e in ev] for r, ev in obs.exchanges.items()}
    fusions = [e for ev in obs.exchanges.values() for e in ev if e.role in ("asker", "peer")]
    # Once in CI (1 run in about 20) the observer had no odometry of a robot at the tick
    # of one of its fusions; the cause is not known (see odometry_gaps). A fusion whose
    # robot cannot be placed is left out, and a few of them at most.
    assert len(unplaced) <= max(2, len(fusions) // 100), (unplaced, odometry_gaps(poses))
    timings["fusions whose robot the observer could not place at their tick"] = len(unplaced)
    if unplaced:
        timings["... those, and the observer's odometry gaps"] = str(
            (unplaced, odometry_gaps(poses))
        )
    timings["fusions (asker or peer) checked against the range gate"] = len(fusions)
    timings["... askers whose only robots in range were on the other host"] = crossed
    print("\nmultihost timings:", file=sys.stderr)
    for what, value in timings.items():
        print(f"  {what}: {value:.2f}" if isinstance(value, float) else f"  {what}: {value}",
              file=sys.stderr)  # fmt: skip


def test_agents_behind_a_router_outlive_a_dead_simulator_and_carry_on_with_the_next(
    procs: ProcessGroup,
) -> None:
    """Loopback, no namespaces: with every process a client of a router, a SIGKILLed
    simulator leaves its agents waiting (they keep what they learnt), and a new simulator
    of the world gets them back."""
    ep, wid = new_endpoint(), "simdies"
    procs.start("router", "router", "--config", ROUTER, "--listen", ep)
    client = ["--zenoh-config", CLIENT, "--connect", ep, "--world-id", wid, "--robots", "1"]
    procs.start("sim", "sim", *client)
    obs = Observer(ep, wid, mode="client")
    try:
        procs.start("r0", "agent", "--robot", "r0", *client)
        obs.wait_for(lambda: obs.sim_time("r0") >= 5.0, "the agent driving its robot")
        procs.procs["sim"].send_signal(signal.SIGKILL)
        procs.wait("sim")
        obs.wait_for(lambda: not obs.sim_alive, "the simulator's token to go")
        assert procs.procs["r0"].poll() is None  # still there
        # It says it waits once the simulator has been gone a while (SIM_GONE_GRACE_S); a
        # new simulator started before that would come back before it could say so.
        obs.wait_for(lambda: "waits for it to come back" in procs.log("r0"), "the agent's word")
        obs.status.clear()
        procs.start("sim-again", "sim", *client, "--duration", "20")
        obs.wait_for(obs.ended, "the new simulator's world to end")
        assert any(s.commanded for s in obs.status["r0"])
        assert procs.wait("r0", timeout=30) == 0 and procs.wait("sim-again") == 0
    finally:
        obs.close()
